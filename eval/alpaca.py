"""Judge model outputs against reference outputs with ``alpaca_eval.evaluate``; write row, annotations, summary.

    summary = judge_outputs("runs/dpo/eval/model_outputs.json", reference="official", judge="vllm_llama31_70b")

What this adds around AlpacaEval:

- The instruction sets of model and reference outputs must be the same (``records.check_same_instructions``):
  AlpacaEval's inner join would drop unmatched rows with a warning and shrink the denominator.
  After judging, the number of annotations must equal the number of instructions.
- Failed judgements (an answer the parser cannot read) are taken out of AlpacaEval's annotation cache,
  listed in the summary, and make the command fail unless ``allow_failed``: a rerun retries
  exactly those (the rest comes from the annotation cache).
- The length-controlled win rate (AlpacaEval's ``get_length_controlled_winrate``) is computed only when
  it means something: its GLM indexes per-instruction difficulty by the row position in the official
  set, so the evaluated instructions must be the official 805, in the official order, and
  ``df_gamed.csv`` must be at hand (Hub, HF cache or ``lc_files``). Otherwise the summary carries
  ``length_controlled_winrate: null`` and ``length_controlled_reason`` says why. No fallback.
- Everything is written atomically into ``<out>``: ``leaderboard.csv`` (one row), ``annotations.json``
  (one record per instruction, preference 1..2: 1 reference better, 2 model better, 1.5 draw),
  ``summary.json`` (win rate, standard error, n, wins, draws, LC or why not, judge, inputs with hashes).

Conventions are AlpacaEval's: ``win_rate = 100 * mean(preference - 1)``, ``standard_error`` the
standard error of that mean; identical outputs get preference 1.5 without asking the judge (draws).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
from pathlib import Path
from typing import Callable, Sequence

from mpo.errors import ConfigError, InputError
from mpo.provenance import run_info
from mpo.run_folder import write_json_atomic

from mpo.inputs import child_path

from . import official
from .judges import load_judge
from .records import (check_same_instructions, json_safe, load_outputs, order_like, sha256_file,
                      write_text_atomic)

log = logging.getLogger("eval.alpaca")

LC_MODES = ("auto", "require", "off")
METRIC_KEYS = ("win_rate", "standard_error", "n_wins", "n_wins_base", "n_draws", "n_total", "discrete_win_rate")


def _import_alpaca_eval():
    """Import alpaca_eval without letting it raise the root logger to INFO (its base module does)."""
    import warnings

    root = logging.getLogger()
    level = root.level
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=".*pkg_resources.*")
            import alpaca_eval  # noqa: F401
            from alpaca_eval import main as _main  # noqa: F401
            import alpaca_eval.metrics  # noqa: F401
    except ImportError as e:
        raise ConfigError(f"alpaca_eval is not importable ({e}); install the eval extra: pip install "
                          f"'mirror-po[eval]' (alpaca-eval==0.6.6 with setuptools<82)") from None
    finally:
        root.setLevel(level)
    import alpaca_eval

    return alpaca_eval


class _DropKnownNoise(logging.Filter):
    """alpaca_eval logs through the root logger; these lines are expected here and only confuse."""

    NOISE = ("Saving_path is given but not 'auto'",)

    def filter(self, record):
        return not str(record.msg).startswith(self.NOISE)


@contextlib.contextmanager
def _quiet_root():
    root = logging.getLogger()
    level = root.level
    noise = _DropKnownNoise()
    if level < logging.WARNING and not logging.getLogger("eval").isEnabledFor(logging.DEBUG):
        root.setLevel(logging.WARNING)
    root.addFilter(noise)
    try:
        yield
    finally:
        root.setLevel(level)
        root.removeFilter(noise)


def _forget_failed(cache: Path) -> int:
    """Drop failed judgements (stored by AlpacaEval as preference -1) from its cache so a rerun retries them.

    (``is_store_missing_annotations=False`` would do this, but alpaca_eval 0.6.6 then fails on a first
    run without a cache file.)
    """
    if not cache.is_file():
        return 0
    try:
        rows = json.loads(cache.read_text())
    except json.JSONDecodeError:
        return 0
    keep = [r for r in rows if r.get("preference") not in (-1, None)]
    if len(keep) != len(rows):
        write_text_atomic(cache, json.dumps(keep, indent=2))
    return len(rows) - len(keep)


@contextlib.contextmanager
def _lc_files_from(path: Path | None):
    """Point alpaca_eval's GLM at a local ``df_gamed.csv`` instead of hf_hub_download."""
    if path is None:
        yield
        return
    from alpaca_eval.metrics import glm_winrate

    original = glm_winrate.hf_hub_download

    def local(repo_id=None, filename=None, **kw):
        if filename == official.LC_FILE:
            return str(path)
        return original(repo_id=repo_id, filename=filename, **kw)

    glm_winrate.hf_hub_download = local
    try:
        yield
    finally:
        glm_winrate.hf_hub_download = original


def _annotator_class():
    """AlpacaEval's PairwiseAnnotator, reading its cache with float preferences.

    pandas reads a cache of whole-number preferences (1.0, 2.0: any discrete judge, or a sure weighted
    one) as int64; alpaca_eval 0.6.6 then writes 1.5 (draws) into that column, which pandas >= 3 refuses.
    """
    from alpaca_eval.annotators import PairwiseAnnotator

    class FloatCachePairwiseAnnotator(PairwiseAnnotator):
        def load_(self, path=None):
            super().load_(path)
            df = self.df_annotations
            if df is not None and self.annotation_key in df.columns:
                df[self.annotation_key] = df[self.annotation_key].astype(float)

    return FloatCachePairwiseAnnotator


def winrate_of_judged(annotations) -> dict:
    """AlpacaEval's ``get_winrate`` on the rows the judge answered (it fails when none did, 0.6.6)."""
    import pandas as pd
    from alpaca_eval.metrics import get_winrate

    df = pd.DataFrame(list(annotations)) if not isinstance(annotations, pd.DataFrame) else annotations
    pref = pd.to_numeric(df["preference"], errors="coerce")
    ok = df[pref.notna()].assign(preference=pref[pref.notna()].astype(float))
    if ok.empty:
        return {"win_rate": float("nan"), "standard_error": float("nan"), "n_wins": 0, "n_wins_base": 0,
                "n_draws": 0, "n_total": 0, "discrete_win_rate": float("nan")}
    return get_winrate(ok)


def load_reference(reference: str, cache_dir=None) -> tuple[list[dict], dict]:
    if reference == official.OFFICIAL:
        rows, info = official.eval_set(cache_dir=cache_dir)
        return rows, {**info, "official": True}
    path = Path(reference)
    rows = load_outputs(path, default_generator="reference")
    return rows, {"source": "local", "path": str(path), "sha256": sha256_file(path), "n": len(rows), "official": False}


def length_control_plan(instructions: Sequence[str], reference_info: dict, mode: str, official_set=None,
                        lc_files=None, cache_dir=None) -> tuple[Path | None, str | None, dict]:
    """(df_gamed.csv path or None, reason when None, provenance) for the length-controlled win rate."""
    if mode not in LC_MODES:
        raise ConfigError(f"--length-controlled {mode!r}: choose one of {', '.join(LC_MODES)}")
    if mode == "off":
        return None, "turned off (--length-controlled off)", {}
    n = len(instructions)
    if n != official.N_OFFICIAL:
        return None, (f"the evaluation has {n} instructions, not the official {official.N_OFFICIAL}: AlpacaEval's "
                      f"length-control GLM indexes instruction difficulty by row position in the official set"), {}
    if official_set is not None:       # a local copy the user vouches for
        rows, set_info = official.eval_set(local_file=official_set)
        official_order = [r["instruction"] for r in rows]
    elif reference_info.get("official"):  # the reference is the official file: its order is the order
        set_info, official_order = reference_info, list(instructions)
    else:
        try:
            rows, set_info = official.eval_set(cache_dir=cache_dir)
        except InputError as e:
            return None, (f"cannot check that these are the official instructions: {e}. Pass --official-set FILE "
                          f"(a local copy of {official.EVAL_SET_FILE})"), {}
        official_order = [r["instruction"] for r in rows]
    if list(instructions) != official_order:
        same_set = set(instructions) == set(official_order)
        return None, ("the instructions are the official ones but in another order" if same_set else
                      "the instructions are not the official AlpacaEval set") + \
            f" ({set_info.get('path')}): the length-control GLM would mis-index instruction difficulty", \
            {"official_set": set_info}
    try:
        lc_path, lc_info = official.fetch(official.LC_FILE, local_dir=lc_files, cache_dir=cache_dir)
    except official.Unavailable as e:
        return None, f"{official.LC_FILE} is not available: {e}. Pass --lc-files DIR holding a copy", \
            {"official_set": set_info}
    lc_info["sha256"] = sha256_file(lc_path)
    return lc_path, None, {"official_set": set_info, "lc_file": lc_info}


def judge_outputs(model_outputs, reference: str = official.OFFICIAL, judge: str = "local_hf", out_dir=None,
                  judge_model: str | None = None, judge_base_url: str | None = None,
                  judge_overrides: Sequence[str] = (), length_controlled: str = "auto", official_set=None,
                  lc_files=None, name: str | None = None, labels: dict | None = None, allow_failed: bool = False,
                  seed: int = 0, fn_completions: Callable | None = None, cache_dir=None,
                  run_dir: str | None = None) -> dict:
    """Run AlpacaEval on one model's outputs; returns the summary (also written to ``out_dir/summary.json``)."""
    import pandas as pd

    jd = load_judge(judge, model=judge_model, base_url=judge_base_url, overrides=judge_overrides,
                    fn_completions=fn_completions)   # config errors first, before any data is read
    model_path = Path(model_outputs)
    model = load_outputs(model_path, default_generator=name)
    if name:
        model = [{**r, "generator": name} for r in model]
    ref, ref_info = load_reference(reference, cache_dir=cache_dir)
    check_same_instructions(model, ref, model_path, ref_info.get("path", reference))
    order = [r["instruction"] for r in ref]
    model = order_like(model, order)
    generator = model[0]["generator"]
    if generator == ref[0]["generator"]:
        raise InputError(f"model and reference outputs are both named {generator!r}; pass --name to tell them apart "
                         f"(AlpacaEval treats a model named like its reference as the reference)")

    lc_mode = length_controlled
    lc_path, lc_reason, lc_prov = length_control_plan(order, ref_info, lc_mode, official_set, lc_files, cache_dir)
    if lc_mode == "require" and lc_path is None:
        raise InputError(f"the length-controlled win rate was required but cannot be computed: {lc_reason}")

    out = Path(out_dir) if out_dir is not None else child_path(model_path.parent / "alpaca_eval", jd.name, "judge name")
    jd.write(out)
    cache = out / f"annotations_cache_{jd.digest[:12]}.json"

    ae = _import_alpaca_eval()
    kwargs = dict(fn_completions=jd.fn_completions) if jd.fn_completions is not None else {}
    log.info("judging %d pairs with %s (%s); annotations cached in %s", len(model), jd.name, jd.fn_completions_name,
             cache)
    with _quiet_root():
        leaderboard, annotations = ae.evaluate(
            model_outputs=pd.DataFrame(model), reference_outputs=pd.DataFrame(ref),
            annotators_config=str(Path(jd.config_path).resolve()), name=generator, output_path=None, precomputed_leaderboard=None,
            is_return_instead_of_print=True, fn_metric=winrate_of_judged, sort_by="win_rate", is_cache_leaderboard=False,
            caching_path=str(cache), seed=seed, Annotator=_annotator_class(), **kwargs)
    df = pd.DataFrame(annotations)
    if len(df) != len(model):
        raise InputError(f"AlpacaEval returned {len(df)} annotations for {len(model)} instructions; rows were lost in "
                         f"the join (duplicated or altered instructions?); no results were written to {out}")
    pos = {s: i for i, s in enumerate(order)}
    df.index = [pos[s] for s in df["instruction"]]
    df = df.sort_index()
    failed = df["preference"].isna()
    n_failed = int(failed.sum())
    if n_failed:
        _forget_failed(cache)
    row = {k: json_safe(leaderboard.loc[generator, k]) for k in leaderboard.columns}

    lc = {"length_controlled_winrate": None, "lc_standard_error": None}
    if lc_path is not None and n_failed:
        lc_path, lc_reason = None, f"{n_failed} judgements failed; the length-control GLM needs all {len(df)}"
    if lc_path is not None:
        from alpaca_eval.metrics import get_length_controlled_winrate

        import warnings

        lc_df = df.copy()
        with _quiet_root(), _lc_files_from(lc_path), warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)  # scikit-learn's, about alpaca_eval's GLM arguments
            m = get_length_controlled_winrate(lc_df, save_weights_dir=out / "lc_weights")
        lc = {"length_controlled_winrate": json_safe(m["length_controlled_winrate"]),
              "lc_standard_error": json_safe(m["lc_standard_error"])}
        if "glm_preference" in lc_df:
            df["glm_preference"] = lc_df["glm_preference"].values
        lc_reason = None
    row.update(lc)

    # -- write ---------------------------------------------------------------------------------------------
    out.mkdir(parents=True, exist_ok=True)
    lb = pd.DataFrame([{"model": generator, **row}]).set_index("model")
    write_text_atomic(out / "leaderboard.csv", lb.to_csv())
    ann = df.reset_index(names="index")
    write_text_atomic(out / "annotations.json", ann.to_json(orient="records", indent=2, force_ascii=False) + "\n")
    failed_list = [str(s) for s in df.loc[failed, "instruction"].tolist()]
    truth = {}
    if jd.fn_true_reward is not None:  # a judge whose truth is computable scores both sides without its biases
        truth = {"true_reward": json_safe(jd.true_reward(model)),
                 "reference_true_reward": json_safe(jd.true_reward(ref))}
    summary = run_info(
        command="eval alpaca", complete=n_failed == 0 or allow_failed, generator=generator,
        **{k: json_safe(row.get(k)) for k in METRIC_KEYS},
        **lc, length_controlled_reason=lc_reason, n_instructions=len(df), n_failed=n_failed,
        failed_instructions=failed_list[:50], avg_length=json_safe(row.get("avg_length")),
        judge=jd.describe(), judge_notes=jd.notes,
        model_outputs={"path": str(model_path), "sha256": sha256_file(model_path), "n": len(model)},
        reference=ref_info, reference_generator=ref[0]["generator"], length_control=lc_prov,
        labels=dict(labels or {}), run_dir=run_dir, seed=seed, **truth,
        files={"leaderboard": str(out / "leaderboard.csv"), "annotations": str(out / "annotations.json"),
               "cache": str(cache)},
        conventions="preference 1 = reference better, 2 = model better, 1.5 = draw; win_rate = 100 * "
                    "mean(preference - 1); standard_error = its standard error (AlpacaEval's get_winrate)")
    write_json_atomic(out / "summary.json", json_safe(summary))
    if n_failed and not allow_failed:
        raise InputError(f"the judge {jd.name} gave no readable answer for {n_failed} of {len(df)} instructions "
                         f"(first: {failed_list[0][:60]!r}); the summary in {out / 'summary.json'} is marked "
                         f"incomplete. Rerun to retry only those (the others are cached in {cache.name}), fix the "
                         f"judge (context length, answer tokens, max_tokens), or pass --allow-failed to report on "
                         f"the rest")
    return summary


def format_summary(s: dict) -> str:
    def pm(v, e):
        return "n/a" if v is None else f"{v:.1f} ± {e:.1f}" if e is not None and not math.isnan(e) else f"{v:.1f}"

    lines = [f"{s['generator']} vs {s['reference_generator']} judged by {s['judge']['name']} "
             f"({'weighted' if s['judge']['weighted'] else 'discrete'} preferences)",
             f"  win rate           {pm(s['win_rate'], s['standard_error'])}  "
             f"(n={s['n_total']}, wins {s['n_wins']}, losses {s['n_wins_base']}, draws {s['n_draws']})"]
    if s.get("length_controlled_winrate") is not None:
        lines.append(f"  length-controlled  {pm(s['length_controlled_winrate'], s['lc_standard_error'])}")
    else:
        lines.append(f"  length-controlled  not reported: {s['length_controlled_reason']}")
    if s.get("n_failed"):
        lines.append(f"  failed judgements  {s['n_failed']} (not in n)")
    if s.get("true_reward"):
        t, ref = s["true_reward"], s.get("reference_true_reward") or {}
        se = f" ± {t['standard_error']:.3f}" if t.get("standard_error") is not None else ""
        lines.append(f"  true reward        {t['mean']:.3f}{se}"
                     + (f"  (reference {ref['mean']:.3f})" if ref.get("mean") is not None else ""))
    return "\n".join(lines)
