"""The official AlpacaEval 2 files, from the Hub or its local cache (``HF_HUB_OFFLINE=1`` works once cached).

The alpaca-eval 0.6.6 wheel ships configs, prompts and leaderboards but not the evaluation set: it loads
``tatsu-lab/alpaca_eval`` with a ``datasets`` loading script, which ``datasets>=4`` no longer runs. The
files behind that script are plain JSON/CSV in the dataset repository, so we fetch them directly with
``huggingface_hub.hf_hub_download``:

    alpaca_eval_gpt4_baseline.json   the 805 instructions with GPT-4 Turbo reference outputs
                                     (instruction, output, generator, dataset): instruction set and
                                     reference of AlpacaEval 2 in one file
    df_gamed.csv                     annotations of the "gamed" baselines and per-instruction difficulty
                                     that the length-controlled GLM is fitted with; it indexes the
                                     instructions by their row position in the file above

Each can also come from a local folder (``local_dir``), which is how a machine without Hub access uses
copies made elsewhere.
"""

from __future__ import annotations

import logging
from pathlib import Path

from mpo.errors import InputError

log = logging.getLogger("eval.official")

REPO_ID = "tatsu-lab/alpaca_eval"
REPO_TYPE = "dataset"
EVAL_SET_FILE = "alpaca_eval_gpt4_baseline.json"
LC_FILE = "df_gamed.csv"
N_OFFICIAL = 805
OFFICIAL = "official"   # the name users pass for the official set / reference


class Unavailable(Exception):
    """An official file could not be found locally nor fetched; ``str(e)`` says why."""


def fetch(filename: str, local_dir=None, revision: str | None = None, cache_dir=None) -> tuple[Path, dict]:
    """The path of an official file and where it came from; ``Unavailable`` with the reason otherwise."""
    if local_dir is not None:
        p = Path(local_dir) / filename
        if p.is_file():
            return p, {"source": "local", "path": str(p)}
        raise Unavailable(f"{p} does not exist")
    try:
        from huggingface_hub import hf_hub_download
    except ImportError as e:  # pragma: no cover - huggingface_hub comes with transformers/alpaca-eval
        raise Unavailable(f"huggingface_hub is not installed ({e})") from None
    try:
        path = Path(hf_hub_download(repo_id=REPO_ID, filename=filename, repo_type=REPO_TYPE, revision=revision,
                                    cache_dir=cache_dir))
    except Exception as e:  # offline without a cached copy, no network, gated, removed: all mean "not here"
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise Unavailable(f"{filename} could not be fetched from the Hub ({REPO_ID}) nor found in the local "
                          f"Hugging Face cache: {type(e).__name__}: {msg[:300]}") from None
    commit = path.parent.name if path.parent.parent.name == "snapshots" else None
    return path, {"source": "hub", "repo_id": REPO_ID, "filename": filename, "commit": commit, "path": str(path)}


def eval_set(local_file=None, revision: str | None = None, cache_dir=None) -> tuple[list[dict], dict]:
    """The official 805 records (instruction, output, generator, dataset) and their provenance."""
    from .records import load_outputs, sha256_file

    if local_file is not None:
        path, info = Path(local_file), {"source": "local", "path": str(local_file)}
        if not path.is_file():
            raise InputError(f"{path}: no such file (the local copy of the official set {EVAL_SET_FILE})")
    else:
        try:
            path, info = fetch(EVAL_SET_FILE, revision=revision, cache_dir=cache_dir)
        except Unavailable as e:
            raise InputError(
                f"the official AlpacaEval set is not available: {e}. On a machine without Hub access pass a "
                f"local file instead (--instructions FILE / --reference FILE, e.g. a copy of {EVAL_SET_FILE} "
                f"made with `hf download {REPO_ID} {EVAL_SET_FILE} --repo-type dataset` elsewhere), "
                f"or fill the Hugging Face cache on a connected machine first") from None
    rows = load_outputs(path, default_generator="gpt4_1106_preview")
    info.update(sha256=sha256_file(path), n=len(rows))
    if len(rows) != N_OFFICIAL:
        log.warning("%s has %d rows, not the %d of the official set", path, len(rows), N_OFFICIAL)
    return rows, info
