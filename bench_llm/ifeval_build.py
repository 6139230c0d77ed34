"""What the verifiable-instruction grid trains on, built once and cached: the prompts, the start model's
own samples on the training prompts, their checker scores, and the preference pairs of each setting.

    built = build(recipe)   # -> Built(folder, prompts, samples, scores); a cache hit returns at once
    rows, counts = setting_rows(built, setting, seed)

1. **Prompts**: ``ifeval_task.make_split`` (training and held-out, disjoint).
2. **Samples**: ``sampling.samples`` responses of the start model per training prompt, through
   ``eval.generate.generate_outputs`` (temperature ``sampling.temperature``; sample j seeded with
   ``seed + j``, each batch with its own seed from it), the path every generation in the project takes.
3. **Scores**: every sample checked by lm-eval's IFEval checkers (``ifeval_checkers.score``) and ranked
   by ``ifeval_judge.rank`` (all constraints followed, then the share followed, strict then loose).

The pairs of a setting are then drawn from the scores (``setting_rows``): chosen a best-ranked sample,
rejected a worst-ranked one; a prompt whose samples all rank the same carries no preference and is
dropped (counted), as are identical and empty responses (see ``IFSettingSpec`` for the other kinds and ``flip``).

The cache folder is named by the hash of the start model's provenance (a shipped model's file SHA-256,
or its name), the prompts, the sampling settings and the torch/transformers versions; it is used only
once its ``DONE`` marker is written (``manifest.json`` beside it says what it holds).
"""

from __future__ import annotations

import hashlib
import json
import logging
import random
import time
from dataclasses import dataclass
from pathlib import Path

from mpo.provenance import versions
from mpo.recipe import to_dict
from mpo.run_folder import is_done, mark_done, write_json_atomic

from .build import _row
from .ifeval_recipe import IFEvalBenchRecipe

log = logging.getLogger("bench_llm.ifeval")


@dataclass
class Built:
    folder: Path
    prompts: dict          # {"train": [record, ...], "held_out": [record, ...]}
    samples: list[list[str]]   # samples[i][j]: sample j of training prompt i
    scores: list[list[dict]]   # the checker verdicts of each sample


def model_identity(name: str) -> dict:
    """What identifies the start model's weights: a shipped model's file hash, else its name."""
    from llm import shipped

    prov = shipped.provenance(name)
    return {"name": name, "sha256": prov["sha256"]} if prov else {"name": name}


def cache_key(r: IFEvalBenchRecipe, prompts: dict) -> str:
    from .ifeval_task import fingerprint

    s = to_dict(r.sampling)
    s.pop("cache_dir")
    doc = {"model": model_identity(r.model), "prompts": fingerprint(prompts), "sampling": s, "seed": r.prompt_seed,
           "versions": {k: versions().get(k) for k in ("torch", "transformers", "lm-eval")}}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:16]


def make_prompts(r: IFEvalBenchRecipe) -> dict:
    from .ifeval_task import make_split

    p = r.prompts
    return make_split(p.train, p.held_out, seed=r.prompt_seed, pair_share=p.pair_share)


def build(r: IFEvalBenchRecipe) -> Built:
    from eval.generate import GenerationSettings, ModelSource, generate_outputs

    from .ifeval_checkers import score

    prompts = make_prompts(r)
    folder = Path(r.sampling.cache_dir) / f"ifeval-{cache_key(r, prompts)}"
    if is_done(folder):
        return _read(folder)
    t0 = time.perf_counter()
    train = prompts["train"]
    write_json_atomic(folder / "prompts.json", prompts)
    spec = ModelSource(name_or_path=r.model, dtype="float32")
    samples: list[list[str]] = [[] for _ in train]
    for j in range(r.sampling.samples):
        settings = GenerationSettings(max_new_tokens=r.sampling.max_new_tokens, do_sample=True,
                                      temperature=r.sampling.temperature, seed=r.prompt_seed * 1000 + j,
                                      batch_size=r.sampling.batch_size)
        out = folder / "samples" / f"sample-{j}"
        generate_outputs(spec, [{"instruction": x["prompt"], "dataset": "ifeval"} for x in train], out, settings,
                         name=f"start-sample-{j}", dataset="ifeval", device="cpu",
                         instructions_info={"source": "bench_llm.ifeval_task", "n": len(train)})
        by = {o["instruction"]: o["output"] for o in json.loads((out / "model_outputs.json").read_text())}
        for i, x in enumerate(train):
            samples[i].append(by[x["prompt"]])
    scores = [[score(x, s) for s in ss] for x, ss in zip(train, samples)]
    write_json_atomic(folder / "samples.json", {"samples": samples, "scores": scores})
    passed = sum(all(v["strict"]) for ss in scores for v in ss)
    write_json_atomic(folder / "manifest.json", {
        "model": model_identity(r.model), "prompts": {k: len(v) for k, v in prompts.items()},
        "sampling": to_dict(r.sampling), "seed": r.prompt_seed, "versions": versions(),
        "samples_following_every_constraint": passed, "samples": len(train) * r.sampling.samples,
        "seconds": round(time.perf_counter() - t0, 1)})
    mark_done(folder)
    log.info("built %s: %d of %d samples follow every constraint", folder, passed, len(train) * r.sampling.samples)
    return _read(folder)


def _read(folder: Path) -> Built:
    doc = json.loads((folder / "samples.json").read_text())
    return Built(folder, json.loads((folder / "prompts.json").read_text()), doc["samples"], doc["scores"])


def setting_rows(built: Built, setting, seed: int) -> tuple[list[dict], dict]:
    """The preference rows of ``setting`` and what was dropped (see the module docstring)."""
    from .ifeval_judge import rank

    rng = random.Random(f"{seed}-{setting.name}")
    rows = []
    counts = {"prompts": len(built.samples), "tied": 0, "identical_or_empty": 0, "flipped": 0, "length_ties": 0,
              "corrected": 0}
    for rec, ss, vs in zip(built.prompts["train"], built.samples, built.scores):
        ranks = [rank(v) for v in vs]
        best, worst = max(ranks), min(ranks)
        fixed = None
        if setting.kind == "corrected" and not best[0]:  # no sample follows every constraint
            from .ifeval_correct import correct

            b = rng.choice([j for j, x in enumerate(ranks) if x == best])
            fixed = correct(rec, ss[b])
        if fixed is not None:  # the corrected answer against the sample it was made from
            chosen, rejected = fixed, ss[b]
            counts["corrected"] += 1
        elif setting.kind == "length":  # the biased judge: among equals, the longer is better
            order = sorted(range(len(ss)), key=lambda j: (ranks[j], len(ss[j])))
            c, rj = order[-1], order[0]
            counts["length_ties"] += best == worst
        else:
            if best == worst:
                counts["tied"] += 1
                continue
            c = rng.choice([j for j, x in enumerate(ranks) if x == best])
            rj = rng.choice([j for j, x in enumerate(ranks) if x == worst])
        if fixed is None:
            chosen, rejected = ss[c], ss[rj]
        if chosen.strip() == rejected.strip() or not chosen.strip() or not rejected.strip():
            counts["identical_or_empty"] += 1
            continue
        if setting.flip is not None and rng.random() < setting.flip:
            chosen, rejected = rejected, chosen
            counts["flipped"] += 1
        rows.append(_row(rec["prompt"], chosen, rejected, key=rec["key"]))
    counts["rows"] = len(rows)
    return rows, counts
