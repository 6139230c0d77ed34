"""Judge configs: which ones ship, how a judge name becomes an annotator config AlpacaEval runs.

A judge is an AlpacaEval annotator config (``configs.yaml``: one top-level key, the annotator's name,
holding ``prompt_template``, ``fn_completions``, ``completions_kwargs``, ``fn_completion_parser``,
``completion_parser_kwargs``, ``completion_key``, ``batch_size``, ...). ``--judge`` takes

- a config shipped here: ``eval/judges/<name>/configs.yaml`` (``local_hf``, ``vllm_llama31_70b``,
  ``vllm_local_llama31_70b``);
- a config shipped with alpaca_eval, by name (``weighted_alpaca_eval_gpt4_turbo``,
  ``alpaca_eval_gpt4_turbo_fn``, ``weighted_alpaca_eval_gpt-4o-mini-2024-07-18``, ...: the OpenAI judges);
- a path to a ``configs.yaml`` (or a folder holding one).

Three extensions over AlpacaEval's format, resolved here before AlpacaEval sees the config:

- ``fn_completions: "package.module:function"`` names a Python function (AlpacaEval only knows its own
  decoders by name); it is imported and handed to ``alpaca_eval.evaluate(fn_completions=...)``.
- ``fn_true_reward: "package.module:function"`` (a judge whose truth is computable, such as
  ``synthetic_task``) scores a list of ``{instruction, output}`` rows and returns ``{mean,
  standard_error, n, ...}``; ``mpo eval alpaca`` stores it in the summary as ``true_reward``. It also
  receives those ``completions_kwargs`` whose names it takes as keyword arguments.
- ``prompt_template`` must name a file that exists: relative paths are looked up beside the config,
  in ``eval/judges/`` and in alpaca_eval's ``evaluators_configs/``. (AlpacaEval itself silently uses a
  path it cannot find as the prompt text.)

The resolved config, with the prompt copied beside it, is written to ``<out>/judge/<name>/`` so the
judging can be traced and repeated; its digest names the annotation cache, so changing the judge model
or any setting never reuses annotations of another judge.
"""

from __future__ import annotations

import copy
import importlib
import importlib.util
import inspect
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import yaml

from mpo.inputs import child_path, path_name, read_text
from mpo.errors import ConfigError, FileFormatError, nearest

HERE = Path(__file__).resolve().parent
SHIPPED = tuple(sorted(p.parent.name for p in HERE.glob("*/configs.yaml")))

# SinglePairwiseAnnotator's keyword arguments in alpaca_eval 0.6.6 (an unknown key is a TypeError deep inside)
ANNOTATOR_KEYS = ("prompt_template", "fn_completion_parser", "completion_parser_kwargs", "fn_completions",
                  "completions_kwargs", "is_shuffle", "seed", "batch_size", "completion_key", "processors_to_kwargs",
                  "is_add_default_processors", "packages_for_which_to_show_version", "prfx_to_completion_cols",
                  "pretty_name", "link", "random_seed_column", "is_randomize_output_order", "annotation_column",
                  "completion_column")


def alpaca_configs_dir() -> Path | None:
    """alpaca_eval's ``evaluators_configs`` folder, found without importing alpaca_eval."""
    spec = importlib.util.find_spec("alpaca_eval")
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(list(spec.submodule_search_locations)[0]) / "evaluators_configs"


def available() -> dict[str, list[str]]:
    ae = alpaca_configs_dir()
    builtin = sorted(p.parent.name for p in ae.glob("*/configs.yaml")) if ae and ae.is_dir() else []
    return {"shipped": list(SHIPPED), "alpaca_eval": builtin}


@dataclass
class Judge:
    name: str                           # the annotator's name (top-level key)
    origin: str                         # "shipped", "alpaca_eval" or "file"
    source: str                         # the config it came from
    config: dict                        # the resolved annotator config as written for AlpacaEval
    config_path: Path | None            # <out>/judge/<name>/configs.yaml once written
    fn_completions: Callable | None     # our function, or None when AlpacaEval resolves it by name
    fn_completions_name: str
    prompt_sha256: str
    digest: str
    weighted: bool
    notes: list[str] = field(default_factory=list)
    prompt: str = ""
    prompt_name: str = "prompt.txt"
    fn_true_reward: Callable | None = None   # scores outputs without the judge (fn_true_reward key)
    fn_true_reward_name: str | None = None

    def true_reward(self, rows) -> dict:
        """``fn_true_reward(rows, **kwargs)``, with those of the judge's ``completions_kwargs`` that the
        function takes (a judge that needs data, such as the IFEval judge's prompts file, names it once)."""
        params = inspect.signature(self.fn_true_reward).parameters
        kwargs = {k: v for k, v in (self.config.get("completions_kwargs") or {}).items() if k in params}
        return self.fn_true_reward(rows, **kwargs)

    def write(self, out_dir) -> Path:
        """Write the config (prompt copied beside it) to ``out_dir/judge/<name>/`` for AlpacaEval to load."""
        from ..records import write_text_atomic

        out = child_path(Path(out_dir) / "judge", self.name, f"judge name (in {self.source})",
                         "rename the judge config's top-level key")
        copied = write_text_atomic(out / self.prompt_name, self.prompt)
        cfg = {**self.config, "prompt_template": str(copied.resolve())}
        header = (f"# Resolved by `mpo eval alpaca` from {self.source} ({self.origin})\n"
                  + (f"# fn_completions: {self.fn_completions_name} (passed to alpaca_eval.evaluate as a function)\n"
                     if self.fn_completions is not None else ""))
        self.config_path = write_text_atomic(out / "configs.yaml",
                                             header + yaml.safe_dump({self.name: cfg}, sort_keys=False))
        return self.config_path

    def describe(self) -> dict:
        ck = self.config.get("completions_kwargs", {}) or {}
        return {"name": self.name, "origin": self.origin, "source": self.source, "config": str(self.config_path),
                "fn_completions": self.fn_completions_name, "model": ck.get("model_name"),
                "parser": self.config.get("fn_completion_parser"), "weighted": self.weighted,
                "prompt_sha256": self.prompt_sha256, "digest": self.digest, "true_reward": self.fn_true_reward_name,
                "completions_kwargs": _redact(ck)}


def _redact(d):
    if isinstance(d, dict):
        return {k: ("***" if "key" in k.lower() or "token" == k.lower() else _redact(v)) for k, v in d.items()}
    return d


def _find_config(judge: str, option: str = "--judge") -> tuple[Path, str]:
    p = Path(judge)
    if p.suffix in (".yaml", ".yml") or p.is_dir() or "/" in judge or p.exists():
        if p.is_dir():
            p = p / "configs.yaml"
        if not p.is_file():
            raise ConfigError(f"{option} {judge}: no such judge config file")
        return p, "file"
    if judge in SHIPPED:
        return HERE / judge / "configs.yaml", "shipped"
    ae = alpaca_configs_dir()
    if ae is not None and (ae / judge / "configs.yaml").is_file():
        return ae / judge / "configs.yaml", "alpaca_eval"
    names = available()
    raise ConfigError(f"{option} {judge!r}: unknown judge.{nearest(judge, names['shipped'] + names['alpaca_eval'])} "
                      f"Shipped here: {', '.join(names['shipped'])}; alpaca_eval's: "
                      f"{', '.join(names['alpaca_eval'][:12])}, ...; or a path to a configs.yaml")


def _find_prompt(template: str, config_path: Path) -> Path | None:
    p = Path(template)
    if p.is_absolute():
        return p if p.is_file() else None
    ae = alpaca_configs_dir()
    for base in (config_path.parent, config_path.parent.parent, HERE, ae):
        if base is not None and (base / p).is_file():
            return (base / p).resolve()
    return None


def import_function(name: str, where: str) -> Callable:
    module, _, attr = name.partition(":")
    try:
        fn = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as e:
        raise ConfigError(f"{where}: {name!r} cannot be imported ({e}); write it as "
                          f"'package.module:function' with the module importable") from None
    if not callable(fn):
        raise ConfigError(f"{where}: {name!r} is not callable")
    return fn


def _check_kwargs(fn: Callable, kwargs: dict, where: str) -> None:
    params = inspect.signature(fn).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values()):
        return
    for k in kwargs:
        if k not in params:
            raise ConfigError(f"{where}: completions_kwargs.{k}: not an argument of {fn.__module__}.{fn.__name__}."
                              f"{nearest(k, [p for p in params if p != 'prompts'])}")


def load_judge(judge: str, model: str | None = None, base_url: str | None = None,
               overrides: list[str] = (), fn_completions: Callable | None = None, option: str = "--judge") -> Judge:
    """Read, complete and check the judge's annotator config (``Judge.write(out)`` writes it for AlpacaEval).
    ``option``: how errors name where the judge was given (the command's option, or a recipe's file and key)."""
    from mpo.recipe import apply_overrides

    from ..records import sha256_text

    path, origin = _find_config(judge, option)
    try:
        doc = yaml.safe_load(read_text(path, option))
    except yaml.YAMLError as e:
        raise FileFormatError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(doc, dict) or len(doc) != 1 or not isinstance(next(iter(doc.values())), dict):
        raise FileFormatError(f"{path}: a judge config holds exactly one annotator: {{name: {{prompt_template: ..., "
                              f"fn_completions: ..., ...}}}} (pools of annotators are not supported here)")
    name, cfg = next(iter(doc.items()))
    path_name(name, f"{path}: the judge's name (its top-level key)",
              "it names the folders <out>/judge/<name>/ and alpaca_eval/<name>/; rename the key")
    cfg = copy.deepcopy(cfg)
    where = f"{path}: {name}"
    if model is not None:
        cfg.setdefault("completions_kwargs", {})["model_name"] = model
    if base_url is not None:
        cfg.setdefault("completions_kwargs", {}).setdefault("client_kwargs", {})["base_url"] = base_url
    if overrides:
        cfg = apply_overrides(cfg, list(overrides), source="--judge-set")
    true_name = cfg.pop("fn_true_reward", None)
    fn_true = import_function(str(true_name), f"{where}.fn_true_reward") if true_name is not None else None
    for k in cfg:
        if k not in ANNOTATOR_KEYS:
            raise ConfigError(f"{where}.{k}: not an AlpacaEval annotator key.{nearest(k, ANNOTATOR_KEYS)}")
    if "prompt_template" not in cfg:
        raise ConfigError(f"{where}: prompt_template is missing")

    template = str(cfg["prompt_template"])
    prompt_path = _find_prompt(template, path)
    if prompt_path is None:
        raise ConfigError(f"{where}.prompt_template: {template!r} is not a file beside the config, in "
                          f"{HERE} or in alpaca_eval's evaluators_configs; give an existing path")
    prompt = read_text(prompt_path, f"{where}.prompt_template")
    for key in ("{instruction}", "{output_1}", "{output_2}"):
        if key not in prompt:
            raise ConfigError(f"{prompt_path}: the judge prompt lacks the placeholder {key}")

    fn_name = cfg.get("fn_completions", "openai_completions")
    fn = fn_completions
    if fn is not None:
        fn_name = f"{getattr(fn, '__module__', '?')}:{getattr(fn, '__qualname__', repr(fn))}"
    elif isinstance(fn_name, str) and ":" in fn_name:
        fn = import_function(fn_name, f"{where}.fn_completions")
    if fn is not None:
        _check_kwargs(fn, cfg.get("completions_kwargs", {}) or {}, where)
        cfg.pop("fn_completions", None)   # handed to evaluate() as a callable instead

    digest = sha256_text(json.dumps({"config": {**cfg, "prompt_template": None}, "fn": fn_name, "true": true_name,
                                     "prompt": sha256_text(prompt)}, sort_keys=True, default=str))
    parser = cfg.get("fn_completion_parser")
    weighted = parser == "logprob_parser" and not (cfg.get("completion_parser_kwargs") or {}).get("is_binarize", True)
    notes = []
    if fn is None and isinstance(fn_name, str) and fn_name == "openai_completions":
        notes.append("queries an OpenAI-compatible API: needs OPENAI_API_KEY (or OPENAI_CLIENT_CONFIG_PATH) and network")
    return Judge(name=name, origin=origin, source=str(path), config=cfg, config_path=None, fn_completions=fn,
                 fn_completions_name=str(fn_name), prompt_sha256=sha256_text(prompt), digest=digest,
                 weighted=weighted, notes=notes, prompt=prompt, prompt_name=prompt_path.name, fn_true_reward=fn_true,
                 fn_true_reward_name=None if true_name is None else str(true_name))
