"""What the grid trains on, built once and cached: the base model, the good and the bad generator, and
the two pools of labelled preference pairs.

    built = build(recipe)   # -> Built(start_model, good_model, pools, folder); a cache hit returns at once

1. **Base model**: ``model.save_base_model`` (the character tokenizer and a seeded random Llama).
2. **Generators**: ``generators.rows`` demonstrations of the task (``task.demonstration``), clean for
   the good generator and with the systematic errors and preambles of ``generators.bad`` for the bad
   one, each trained from the base model by ``llm.runner.train`` on the generator recipe: the same
   ``mpo train`` (SFT stage, full fine-tuning) a user runs. The bad generator is where every preference
   run starts.
3. **Samples**: two sampled responses per prompt from each generator, through
   ``eval.generate.generate_outputs`` (temperature ``dataset.temperature``, seeded per batch).
4. **Pools**: ``base``: one response of each generator per prompt, in random order; ``mixed``: each
   side from a generator drawn at random (about 25% good-good, 50% good-bad, 25% bad-bad). Each pair
   is labelled by the Bradley-Terry judge on the judged reward (``judge.preference_probability``, the
   AlpacaEval judge's own formula), drawn from that probability. Pairs with identical responses carry
   no preference, and an empty response is no row a trainer accepts: both are skipped (counted in the
   manifest); the first ``dataset.rows`` others are kept.

Everything is a function of the recipe sections it depends on (task, model, generators, dataset and
the data seed) and of the torch/transformers/TRL versions: their hash names the cache folder, and a
folder is used only once its ``DONE`` marker is written (``manifest.json`` beside it says what it holds).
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
from mpo.run_folder import is_done, mark_done, write_json_atomic, write_text_atomic

from . import task
from .judge import preference_probability
from .model import save_base_model
from .recipe import LLMBenchRecipe

log = logging.getLogger("bench_llm")

POOLS = ("base", "mixed")
EXTRA_PROMPTS = 1.5  # prompts drawn per kept pair, so that skipped identical pairs leave enough


@dataclass
class Built:
    folder: Path
    start_model: Path   # the bad generator: every preference run starts here
    good_model: Path
    pools: dict         # pool name -> list of labelled pairs
    prompts: list[str]  # every prompt the pairs were drawn from (held-out evaluation excludes them)


def sections(r: LLMBenchRecipe) -> dict:
    """The recipe sections the built models and pools depend on (the manifest records them)."""
    return json.loads(json.dumps({"task": to_dict(r.task), "model": to_dict(r.model),
                                  "generators": to_dict(r.generators), "dataset": to_dict(r.dataset),
                                  "seed": r.data_seed}, default=str))


def cache_key(r: LLMBenchRecipe) -> str:
    """The hash of ``sections`` (less the cache folder itself), the generator recipe's content (its values
    with its ``base:`` files merged: a comment or a reformatting leaves the key alone) and the versions."""
    from mpo.recipe import read_yaml, resolve_bases

    doc = sections(r)
    doc["generators"]["recipe"] = resolve_bases(read_yaml(r.generators.recipe), str(r.generators.recipe))
    doc["dataset"].pop("cache_dir")
    doc["versions"] = {k: versions().get(k) for k in ("torch", "transformers", "trl", "peft")}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()[:16]


def demonstration_rows(instructions: list[str], spec, seed: int) -> list[dict]:
    """SFT rows (chosen: the demonstration; rejected: its opposite, which the SFT stage never reads but the
    preference format needs, and which differs from it)."""
    rng = random.Random(seed)
    rows = []
    for inst in instructions:
        shown = task.demonstration(inst, rng, spec.error_rate, spec.verbose_rate)
        other = task.wrong_answer(inst) if task.correctness(inst, shown) == 1.0 else task.answer(inst)
        rows.append(_row(inst, shown, other))
    return rows


def _row(instruction: str, chosen: str, rejected: str, **extra) -> dict:
    return {"prompt": [{"role": "user", "content": instruction}], "chosen": [{"role": "assistant", "content": chosen}],
            "rejected": [{"role": "assistant", "content": rejected}], **extra}


def write_jsonl(path: Path, rows: list[dict]) -> Path:
    return write_text_atomic(path, "".join(json.dumps(x) + "\n" for x in rows))


def train_generator(r: LLMBenchRecipe, name: str, base: Path, data: Path, out: Path) -> Path:
    """``mpo train`` of the generator recipe from ``base`` on ``data``; returns the trained model folder."""
    from llm.runner import train

    overrides = [*r.generators.overrides, f"model.name_or_path={base}", f"data.train.0.name={data}",
                 f"output_dir={out}", f"name=generator-{name}", f"seed={r.seed}"]
    run_dir = train(r.generators.recipe, overrides, show_progress=False)
    return run_dir / "model"


def outputs(model_or_run: Path, instructions: list[str], out: Path, settings, name: str) -> Path:
    """``eval.generate``'s outputs file for ``instructions`` (resumable; sampling seeded per batch) from a
    model folder or an ``mpo train`` run folder."""
    from eval.generate import ModelSource, generate_outputs, spec_from_run

    spec = (spec_from_run(model_or_run) if (model_or_run / "run.json").is_file()
            else ModelSource(name_or_path=str(model_or_run), dtype="float32"))
    generate_outputs(spec, [{"instruction": i, "dataset": "bench_llm"} for i in instructions], out, settings, name=name,
                     dataset="bench_llm", instructions_info={"source": "bench_llm", "n": len(instructions)},
                     device="cpu")
    return out / "model_outputs.json"


def sample(model: Path, prompts: list[str], out: Path, r: LLMBenchRecipe, seed: int) -> list[str]:
    """One sampled response per prompt, in the order of ``prompts``."""
    from eval.generate import GenerationSettings

    settings = GenerationSettings(max_new_tokens=r.dataset.max_new_tokens, do_sample=True,
                                  temperature=r.dataset.temperature, seed=seed, batch_size=256)
    by = {x["instruction"]: x["output"] for x in json.loads(outputs(model, prompts, out, settings, out.name).read_text())}
    return [by[p] for p in prompts]


def label_pairs(prompts, draws, sources, second_draw: int, r: LLMBenchRecipe,
                rng: random.Random) -> tuple[list[dict], dict]:
    """The pool whose pair i is (draw 0 of generator sources[i][0], draw ``second_draw`` of generator
    sources[i][1]) for prompt i, with Bradley-Terry labels; pairs with identical or empty responses
    skipped (and counted); the first ``dataset.rows`` kept."""
    first = [draws[(s[0], 0)][i] for i, s in enumerate(sources)]
    second = [draws[(s[1], second_draw)][i] for i, s in enumerate(sources)]
    pairs, skipped = [], {"identical": 0, "empty": 0}
    for p, a, b, src in zip(prompts, first, second, sources):
        if not a.strip() or not b.strip():  # a generator that stopped at once: no row a trainer accepts
            skipped["empty"] += 1
            continue
        if a == b:
            skipped["identical"] += 1
            continue
        prob = preference_probability(p, a, b, r.task.length_bias, r.task.judge_temperature)
        first_wins = rng.random() < prob
        chosen, rejected = (a, b) if first_wins else (b, a)
        pairs.append({"prompt": p, "chosen": chosen, "rejected": rejected, "p_chosen": prob if first_wins else 1 - prob,
                      "chosen_from": src[0] if first_wins else src[1], "rejected_from": src[1] if first_wins else src[0],
                      "chosen_correctness": task.correctness(p, chosen),
                      "rejected_correctness": task.correctness(p, rejected)})
        if len(pairs) == r.dataset.rows:
            break
    return pairs, skipped


def build(r: LLMBenchRecipe) -> Built:
    key = cache_key(r)
    folder = Path(r.dataset.cache_dir) / f"bench_llm-{key}"
    paths = {"start": folder / "generators" / "bad" / "model", "good": folder / "generators" / "good" / "model"}
    if is_done(folder):
        log.info("cached: %s", folder)
        return _load(folder, paths)
    folder.mkdir(parents=True, exist_ok=True)
    seed = r.data_seed
    clock = {"start": time.perf_counter()}
    base = folder / "base_model"
    if not (base / "config.json").is_file():
        save_base_model(base, r.model, seed)

    kinds = tuple(r.task.kinds)
    demo = task.instructions(r.generators.rows, seed, kinds, distinct=False)  # demonstrations may repeat
    for name, spec, offset in (("good", r.generators.good, 1), ("bad", r.generators.bad, 2)):
        data = write_jsonl(folder / "generators" / f"{name}.jsonl", demonstration_rows(demo, spec, seed + offset))
        log.info("building %s: training the %s generator from scratch (mpo train, %d demonstrations)", folder.name,
                 name, len(demo))
        train_generator(r, name, base, data, folder / "generators" / name)
        clock[f"generator_{name}"] = time.perf_counter()

    n_prompts = int(r.dataset.rows * EXTRA_PROMPTS) + 8
    prompts = distinct_instructions(n_prompts, seed + 10, kinds, frozenset(), "dataset.rows")
    # each generator and draw its own sampling seed (one seed would correlate the two generators' samples)
    draws = {(g, d): sample(paths["start" if g == "bad" else "good"], prompts, folder / "samples" / f"{g}-{d}", r,
                            seed + 1000 * (1 + i) + 100 * d)
             for i, g in enumerate(("good", "bad")) for d in (0, 1)}
    clock["samples"] = time.perf_counter()
    rng = random.Random(seed + 20)
    manifest = {"key": key, "prompts": len(prompts), "pools": {}}
    pools = {}
    # base: one of each generator per prompt, in random order
    src = [("good", "bad") if rng.random() < 0.5 else ("bad", "good") for _ in prompts]
    pools["base"], skipped = label_pairs(prompts, draws, src, 0, r, rng)
    manifest["pools"]["base"] = {"rows": len(pools["base"]), "skipped": skipped}
    # mixed: each side from a generator drawn at random (the second side uses the second draw)
    src = [(rng.choice(("good", "bad")), rng.choice(("good", "bad"))) for _ in prompts]
    pools["mixed"], skipped = label_pairs(prompts, draws, src, 1, r, rng)
    manifest["pools"]["mixed"] = {"rows": len(pools["mixed"]), "skipped": skipped}
    for name, pairs in pools.items():
        if len(pairs) < r.dataset.rows:
            from mpo.errors import InputError

            raise InputError(f"dataset.rows: the {name} pool has only {len(pairs)} pairs of different, non-empty "
                             f"responses ({manifest['pools'][name]['skipped']} skipped); lower dataset.rows or raise "
                             f"dataset.temperature")
        write_jsonl(folder / "pools" / f"{name}.jsonl", pairs)
    write_json_atomic(folder / "prompts.json", {"prompts": prompts})
    marks = list(clock.items())
    manifest["seconds"] = {name: round(t - marks[i - 1][1], 2) for i, (name, t) in enumerate(marks) if i}
    manifest["seconds"]["total"] = round(time.perf_counter() - clock["start"], 2)
    write_json_atomic(folder / "manifest.json", {**manifest, "recipe_sections": sections(r), "versions": versions()})
    write_text_atomic(folder / "generator_recipe.yaml", Path(r.generators.recipe).read_text())
    mark_done(folder, key=key)
    return _load(folder, paths)


def distinct_instructions(n: int, seed: int, kinds, exclude, key: str) -> list[str]:
    """``task.instructions`` with the recipe key to change when the task has too few of them."""
    from mpo.errors import ConfigError

    try:
        return task.instructions(n, seed, kinds, exclude)
    except ValueError as e:
        raise ConfigError(f"{key}: {e}; lower {key} or add kinds to task.kinds") from None


def _load(folder: Path, paths: dict) -> Built:
    pools = {name: [json.loads(x) for x in (folder / "pools" / f"{name}.jsonl").read_text().splitlines()]
             for name in POOLS}
    prompts = json.loads((folder / "prompts.json").read_text())["prompts"]
    return Built(folder, paths["start"], paths["good"], pools, prompts)


def setting_rows(built: Built, setting, seed: int) -> tuple[list[dict], dict]:
    """The preference rows of one setting (conversational format) and what they hold.

    ``base`` and ``noisy`` share the base pool: noise flips labels, each with probability ``flip``
    (its own seeded stream per setting name), so noise levels differ only in the flips."""
    pool = built.pools["mixed" if setting.kind == "mixed" else "base"]
    rng = random.Random(f"{seed}-{setting.name}")
    rows, flipped = [], 0
    for x in pool:
        c, rj = x["chosen"], x["rejected"]
        flip = setting.kind == "noisy" and rng.random() < setting.flip
        if flip:
            c, rj = rj, c
            flipped += 1
        rows.append(_row(x["prompt"], c, rj, flipped=flip))
    chosen_better = sum(task.correctness(x["prompt"][0]["content"], x["chosen"][0]["content"]) >
                        task.correctness(x["prompt"][0]["content"], x["rejected"][0]["content"]) for x in rows)
    return rows, {"rows": len(rows), "flipped": flipped, "chosen_more_correct": chosen_better}
