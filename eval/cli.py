"""``mpo eval``: generate outputs, judge them with AlpacaEval, tabulate runs. See docs/eval.md.

    mpo eval generate (--run RUN_DIR | --model NAME_OR_PATH [--adapter PATH]) [--instructions official|FILE] ...
    mpo eval alpaca   RUN_DIR|EVAL_DIR|OUTPUTS.json [--reference official|FILE] [--judge NAME|CONFIG] ...
    mpo eval report   RUN... [--judge NAME] [--label RUN:key=value] [--out DIR]

Only argparse and pathlib are imported here; torch, transformers and alpaca_eval load inside the
commands, so ``mpo objectives`` stays fast.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def _eval_dir_of(target: str) -> Path:
    p = Path(target)
    if (p / "run.json").is_file():
        return p / "eval"
    return p


def _outputs_of(target: str) -> tuple[Path, str | None]:
    """(model_outputs.json, training run folder or None) of a run folder, an eval folder or a file."""
    from mpo.errors import InputError

    p = Path(target)
    run_dir = str(p) if (p / "run.json").is_file() else None
    if p.is_file():
        gen = p.parent / "generation.json"
        if gen.is_file():
            import json

            try:
                run_dir = json.loads(gen.read_text()).get("model", {}).get("run_dir")
            except ValueError:
                pass
        return p, run_dir
    f = _eval_dir_of(target) / "model_outputs.json"
    if not f.is_file():
        raise InputError(f"{target}: no model outputs ({f} does not exist); run `mpo eval generate "
                         f"{'--run ' if run_dir else '--out '}{target}` first, or pass the outputs file")
    if run_dir is None:
        gen = f.parent / "generation.json"
        if gen.is_file():
            import json

            try:
                run_dir = json.loads(gen.read_text()).get("model", {}).get("run_dir")
            except ValueError:
                pass
    return f, run_dir


def _labels(items) -> dict:
    from mpo.errors import ConfigError

    out = {}
    for item in items or ():
        k, sep, v = item.partition("=")
        if not sep or k.strip() not in ("objective", "model", "dataset"):
            raise ConfigError(f"--label {item!r}: expected objective=..., model=... or dataset=...")
        out[k.strip()] = v.strip()
    return out


# -- mpo eval generate -----------------------------------------------------------------------------


def cmd_generate(args) -> int:
    from mpo.errors import ConfigError

    from . import generate as g
    from . import official
    from .records import load_instructions, sha256_file

    if bool(args.run) == bool(args.model):
        raise ConfigError("mpo eval generate: pass exactly one of --run RUN_DIR or --model NAME_OR_PATH")
    from mpo.inputs import read_text

    template = None
    if args.chat_template:
        template = read_text(args.chat_template, "--chat-template")
    if args.run:
        if args.adapter or args.revision or args.tokenizer:
            raise ConfigError("--adapter, --revision and --tokenizer come from the run folder with --run; "
                              "use --model to set them yourself")
        spec = g.spec_from_run(args.run, trust_remote_code=args.trust_remote_code, dtype=args.dtype,
                               chat_template=template)
        out = Path(args.out) if args.out else Path(args.run) / "eval"
        name = args.name or g.read_run_json(args.run).get("name") or Path(args.run).resolve().name
    else:
        if not args.out:
            raise ConfigError("--out DIR is required with --model (with --run the outputs go to RUN_DIR/eval)")
        spec = g.ModelSource(name_or_path=args.model, revision=args.revision, trust_remote_code=args.trust_remote_code,
                           dtype=args.dtype or "auto", adapter=args.adapter, tokenizer=args.tokenizer,
                           chat_template=template)
        out = Path(args.out)
        name = args.name or (Path(args.model).name + (f"+{Path(args.adapter).name}" if args.adapter else ""))

    if args.instructions == official.OFFICIAL:
        rows, info = official.eval_set()
        instructions = [{"instruction": r["instruction"], "dataset": r.get("dataset", "alpaca_eval")} for r in rows]
        dataset = "alpaca_eval"
        info = {**info, "official": True}
    else:
        instructions = load_instructions(args.instructions)
        path = Path(args.instructions)
        info = {"source": "local", "path": str(path), "sha256": sha256_file(path), "n": len(instructions),
                "official": False}
        dataset = args.dataset_name or path.stem
    if args.limit is not None:
        if args.limit < 1:
            raise ConfigError(f"--limit must be at least 1, got {args.limit}")
        instructions = instructions[: args.limit]
        info["limit"] = args.limit
    settings = g.GenerationSettings(
        max_new_tokens=args.max_new_tokens, do_sample=args.sample, temperature=args.temperature, top_p=args.top_p,
        top_k=args.top_k, seed=args.seed, batch_size=args.batch_size, system_prompt=args.system_prompt,
        merge_adapter=not args.no_merge)
    meta = g.generate_outputs(spec, instructions, out, settings, name=name, dataset=dataset, instructions_info=info,
                              device=args.device, overwrite=args.overwrite, restart=args.restart)
    print(f"wrote {meta['output']} ({meta['n']} outputs of {name}; {meta['generated_now']} generated now, "
          f"{meta['resumed_with']} resumed) and {out / g.META_FILE}")
    return 0


# -- mpo eval alpaca -------------------------------------------------------------------------------


def cmd_alpaca(args) -> int:
    from .alpaca import format_summary, judge_outputs

    if isinstance(args.seed, int) and not 0 <= args.seed < 2**32:
        from mpo.errors import ConfigError

        raise ConfigError(f"--seed must be an integer in [0, 2**32), got {args.seed}")
    for opt in ("reference", "official_set"):
        v = getattr(args, opt)
        if v and v != "official" and Path(v).is_dir():
            from mpo.errors import InputError

            raise InputError(f"--{opt.replace('_', '-')} {v} is a folder, expected a file")
    outputs, run_dir = _outputs_of(args.target)
    summary = judge_outputs(
        outputs, reference=args.reference, judge=args.judge, out_dir=args.out, judge_model=args.judge_model,
        judge_base_url=args.judge_base_url, judge_overrides=args.judge_set or (),
        length_controlled=args.length_controlled, official_set=args.official_set, lc_files=args.lc_files,
        name=args.name, labels=_labels(args.label), allow_failed=args.allow_failed, seed=args.seed, run_dir=run_dir)
    print(format_summary(summary))
    print(f"wrote {Path(summary['files']['leaderboard']).parent}/"
          f"{{leaderboard.csv, annotations.json, summary.json}}")
    return 0


# -- mpo eval report -------------------------------------------------------------------------------


def cmd_report(args) -> int:
    from mpo.errors import ConfigError

    from .report import write_report

    if not 0 <= args.digits <= 10:
        raise ConfigError(f"--digits must be an integer in [0, 10], got {args.digits}")
    res = write_report(args.runs, args.out, judge=args.judge, label_args=args.label or (), digits=args.digits,
                       title=args.title, allow_mixed=args.allow_mixed)
    print(res["markdown"])
    print("wrote " + ", ".join(str(p) for p in res["files"].values()))
    return 0


# -- registration ----------------------------------------------------------------------------------


class _Fmt(argparse.HelpFormatter):
    """Shows a default only where there is one worth showing (not None/False, not already in the text)."""

    def _get_help_string(self, action):
        text = action.help or ""
        d = action.default
        if d is not None and d is not False and d != argparse.SUPPRESS and "default" not in text and action.option_strings:
            text += " (default: %(default)s)"
        return text


def register(sub) -> None:
    p = sub.add_parser("eval", help="AlpacaEval: generate outputs, judge them, tabulate runs (docs/eval.md)",
                       description="AlpacaEval evaluation of fine-tuned LLMs (see docs/eval.md)")
    ev = p.add_subparsers(dest="eval_command", required=True, metavar="{generate,alpaca,report}")

    s = ev.add_parser("generate", help="outputs of a model (+ LoRA adapter) for an instruction set, AlpacaEval format",
                      formatter_class=_Fmt)
    src = s.add_argument_group("model (one of --run or --model)")
    src.add_argument("--run", metavar="RUN_DIR", help="a training run folder (run.json, adapter/, tokenizer/)")
    src.add_argument("--model", metavar="NAME_OR_PATH", help="a base model (Hub name or local folder)")
    src.add_argument("--adapter", metavar="PATH", help="a PEFT adapter folder to apply on --model")
    src.add_argument("--revision", help="revision of --model")
    src.add_argument("--tokenizer", metavar="NAME_OR_PATH", help="tokenizer (default: the model's)")
    src.add_argument("--chat-template", metavar="FILE", help="a Jinja chat template replacing the tokenizer's")
    src.add_argument("--trust-remote-code", action="store_true", help="allow code from the model repository")
    src.add_argument("--dtype", choices=("auto", "bfloat16", "float16", "float32"), default=None,
                     help="weights dtype (default: run.json's model.dtype, else auto)")
    s.add_argument("--instructions", default="official", metavar="official|FILE",
                   help="the official 805 AlpacaEval instructions (Hub or HF cache) or a local file "
                        "(.json/.jsonl/.csv/.parquet with an 'instruction' column)")
    s.add_argument("--limit", type=int, default=None, help="only the first N instructions (smoke tests)")
    s.add_argument("--dataset-name", default=None, help="'dataset' field of the outputs (default: the file's stem; official: its own)")
    s.add_argument("--out", metavar="DIR", help="output folder (default with --run: RUN_DIR/eval)")
    s.add_argument("--name", help="the 'generator' name (default: run.json's name or the folder's; with --model: "
                                  "the model's folder name [+adapter's])")
    gs = s.add_argument_group("generation settings (recorded in generation.json)")
    gs.add_argument("--max-new-tokens", type=int, default=2048, help="most tokens generated per instruction")
    gs.add_argument("--sample", action="store_true", help="sample instead of greedy decoding")
    gs.add_argument("--temperature", type=float, default=0.7, help="with --sample")
    gs.add_argument("--top-p", type=float, default=1.0, help="with --sample")
    gs.add_argument("--top-k", type=int, default=0, help="with --sample; 0 = off")
    gs.add_argument("--seed", type=int, default=0, help="with --sample; batch b uses seed + b")
    gs.add_argument("--batch-size", type=int, default=8, help="instructions per generate() call")
    gs.add_argument("--system-prompt", default=None, help="a system message before each instruction")
    gs.add_argument("--no-merge", action="store_true", help="keep the LoRA adapter unmerged")
    s.add_argument("--device", default="auto", help="auto, cpu, cuda, cuda:N")
    s.add_argument("--overwrite", action="store_true", help="regenerate even if complete outputs exist")
    s.add_argument("--restart", action="store_true", help="discard an interrupted generation with other settings")
    s.set_defaults(fn=cmd_generate)

    s = ev.add_parser("alpaca", help="judge model outputs against reference outputs with alpaca_eval.evaluate",
                      formatter_class=_Fmt)
    s.add_argument("target", metavar="RUN_DIR|EVAL_DIR|OUTPUTS",
                   help="a training run folder (uses RUN_DIR/eval/model_outputs.json), an eval folder, or an outputs file")
    s.add_argument("--reference", default="official", metavar="official|FILE",
                   help="reference outputs: the official GPT-4 Turbo outputs (Hub or HF cache) or a local file")
    s.add_argument("--judge", default="local_hf", metavar="NAME|CONFIG",
                   help="local_hf, vllm_llama31_70b, vllm_local_llama31_70b, an alpaca_eval config name "
                        "(e.g. weighted_alpaca_eval_gpt4_turbo) or a path to a configs.yaml")
    s.add_argument("--judge-model", default=None, help="sets the judge's completions_kwargs.model_name")
    s.add_argument("--judge-base-url", default=None, help="sets completions_kwargs.client_kwargs.base_url "
                                                          "(an OpenAI-compatible server such as vLLM's)")
    s.add_argument("--judge-set", action="append", metavar="KEY=VALUE",
                   help="override a key of the judge config (completions_kwargs.batch_size=8); repeatable")
    s.add_argument("--out", metavar="DIR", help="output folder (default: <outputs folder>/alpaca_eval/<judge>)")
    s.add_argument("--name", help="the model's name in the leaderboard (default: the outputs' generator)")
    s.add_argument("--length-controlled", choices=("auto", "require", "off"), default="auto",
                   help="auto: report it when valid, say why not otherwise; require: fail when not valid")
    s.add_argument("--official-set", metavar="FILE", default=None,
                   help="a local copy of the official alpaca_eval_gpt4_baseline.json to check the instructions against")
    s.add_argument("--lc-files", metavar="DIR", default=None, help="a folder holding df_gamed.csv (else Hub or HF cache)")
    s.add_argument("--label", action="append", metavar="KEY=VALUE",
                   help="objective=..., model=..., dataset=... stored in the summary for mpo eval report")
    s.add_argument("--allow-failed", action="store_true",
                   help="report even if some judgements failed (they are left out of n)")
    s.add_argument("--seed", type=int, default=0, help="AlpacaEval annotator seed")
    s.set_defaults(fn=cmd_alpaca)

    s = ev.add_parser("report", help="several judged runs as a Table-2-style Markdown and CSV table",
                      formatter_class=_Fmt)
    s.add_argument("runs", nargs="+", metavar="RUN",
                   help="training run folders, eval folders, alpaca_eval/<judge> folders or summary.json files")
    s.add_argument("--judge", default=None, help="which judge's results, when a run has several")
    s.add_argument("--label", action="append", metavar="RUN:KEY=VALUE",
                   help="set a run's objective, model or dataset label (RUN as given); repeatable")
    s.add_argument("--out", default="eval_report", metavar="DIR", help="where table.md, table.csv, runs.csv go")
    s.add_argument("--digits", type=int, default=1, help="decimals shown")
    s.add_argument("--title", default=None, help="a title line above the table")
    s.add_argument("--allow-mixed", action="store_true",
                   help="tabulate runs judged by different judges or against different references")
    s.set_defaults(fn=cmd_report)
