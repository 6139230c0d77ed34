"""A verifiable-instruction task of the IFEval kind, generated here: short requests crossed with
constraints that lm-eval's IFEval checkers verify (``bench_llm.ifeval_checkers``).

Every prompt is a request written for this project (``REQUESTS``: short tasks whose good answers fit in
about 64-96 tokens) followed by one or two constraint sentences, each worded by its own checker
(``build_description``), so the prompt says exactly what the checker tests. Constraint parameters are
drawn per prompt, at sizes a short answer can meet (``CONSTRAINTS``).

    split = make_split(n_train=300, n_held_out=150, seed=0)   # {"train": [...], "held_out": [...]}

Training and held-out prompts are disjoint in both parts: the requests are split in two (a held-out
prompt's request never appears in training), and a share of the constraint pairs is kept for held-out
prompts only (``held_out_pair`` marks them), so the held-out set also measures combinations the
training data never showed. Each record is ``{"key", "prompt", "instruction_id_list", "kwargs",
"request", "held_out_pair"}``; the first four are IFEval's format.

Left out, and why: ``language:response_language`` (a 135M model answers in English; the checker needs
langdetect's non-English profiles to mean anything), ``detectable_format:constrained_response`` (it
fits only yes/no questions), ``combination:*`` and ``startend:constrained_start`` (they repeat or
rewrite the prompt, which the short requests do not support), ``length_constraints:
nth_paragraph_first_word`` (a paragraph count and a first word at once, too long for short answers).
"""

from __future__ import annotations

import itertools
import json
import random
from typing import Callable

REQUESTS = [
    "Write a short note thanking a neighbour for watering your plants.",
    "Describe a rainy afternoon in a small town.",
    "Explain why people like to keep a diary.",
    "Give advice to someone who wants to start running.",
    "Describe your favourite kind of breakfast.",
    "Write a short message inviting a friend to a picnic.",
    "Explain what a library is to a child.",
    "Describe the sound of the sea at night.",
    "Give tips for keeping a desk tidy.",
    "Write a short product description for a blue umbrella.",
    "Explain why sleep is important.",
    "Describe a walk through a pine forest.",
    "Write a short welcome message for new members of a chess club.",
    "Explain how to make a cup of tea.",
    "Describe a busy train station in the morning.",
    "Give reasons to learn a second language.",
    "Write a short apology for arriving late to a meeting.",
    "Describe an old wooden bridge.",
    "Explain what a volcano is.",
    "Give advice for a first day at a new job.",
    "Write a short review of a quiet cafe.",
    "Describe the first snow of winter.",
    "Explain why bees matter to farmers.",
    "Write a short note asking a colleague to send a report.",
    "Describe a market full of fruit stalls.",
    "Give tips for saving money on groceries.",
    "Explain how a bicycle works.",
    "Describe a cat sleeping in the sun.",
    "Write a short announcement that the office will close early on Friday.",
    "Explain why the moon changes shape in the sky.",
    "Give advice to someone learning to cook.",
    "Describe a lighthouse on a stormy night.",
    "Write a short birthday message for a grandmother.",
    "Explain what recycling is and why it helps.",
    "Describe a garden in spring.",
    "Give tips for studying for an exam.",
    "Write a short letter to a pen pal about your town.",
    "Explain why people plant trees.",
    "Describe a mountain village at sunrise.",
    "Give reasons to visit a museum.",
    "Write a short reminder about a dentist appointment.",
    "Explain how rain forms.",
    "Describe a crowded beach in summer.",
    "Give advice for travelling with a small bag.",
    "Write a short thank-you note to a teacher.",
    "Explain what a map is used for.",
    "Describe a kitchen that smells of fresh bread.",
    "Give tips for a good night's sleep.",
    "Write a short invitation to a board game evening.",
    "Explain why exercise is good for the heart.",
    "Describe a river after heavy rain.",
    "Give advice to someone adopting a dog.",
    "Write a short message congratulating a friend on a new job.",
    "Explain what a calendar helps people do.",
    "Describe an empty playground at dusk.",
    "Give tips for writing a clear email.",
    "Write a short note to a landlord about a broken window.",
    "Explain why people enjoy music.",
    "Describe a field of sunflowers.",
    "Give reasons to drink water during the day.",
    "Write a short slogan and a sentence about a bakery.",
    "Explain how to plant a seed.",
    "Describe a snowy street lit by lamps.",
    "Give advice for speaking in front of a class.",
    "Write a short farewell message for a coworker who is leaving.",
    "Explain what a compass does.",
    "Describe the view from a high window.",
    "Give tips for keeping houseplants alive.",
    "Write a short notice about a lost set of keys.",
    "Explain why the ocean is salty.",
    "Describe a thunderstorm over the hills.",
    "Give advice for a long car trip.",
    "Write a short note wishing a sick friend a quick recovery.",
    "Explain what a budget is.",
    "Describe a bookshop on a quiet street.",
    "Give tips for learning to swim.",
    "Write a short message to a team about a finished project.",
    "Explain how a plant uses sunlight.",
    "Describe a harbour full of small boats.",
    "Give reasons to cook at home.",
    "Write a short request to borrow a ladder from a neighbour.",
    "Explain why stars twinkle.",
    "Describe a bowl of hot soup on a cold day.",
    "Give advice for making new friends in a new city.",
    "Write a short note about a school trip for parents.",
    "Explain what a passport is for.",
    "Describe an autumn park.",
    "Give tips for a tidy kitchen.",
    "Write a short message to cancel a dinner reservation.",
    "Explain why people wear seat belts.",
]

KEYWORDS = ["river", "window", "lantern", "morning", "bridge", "music", "paper", "orange", "cloud", "garden",
            "silver", "journey", "candle", "forest", "harbor", "ticket", "pocket", "blanket", "whistle", "honey"]
COMMON_WORDS = ["very", "really", "good", "nice", "thing", "great", "just", "also", "lot", "things"]
END_PHRASES = ["Is there anything else I can help with?", "Let me know if you have any other questions",
               "That is all for now", "Thank you for reading"]

# instruction id -> its parameters, drawn for one prompt by rng (sizes a short answer can meet)
CONSTRAINTS: dict[str, Callable[[random.Random], dict]] = {
    "change_case:english_lowercase": lambda g: {},
    "change_case:english_capital": lambda g: {},
    "change_case:capital_word_frequency": lambda g: {"capital_frequency": g.choice([2, 3]),
                                                     "capital_relation": "at least"},
    "punctuation:no_comma": lambda g: {},
    "startend:quotation": lambda g: {},
    "startend:end_checker": lambda g: {"end_phrase": g.choice(END_PHRASES)},
    "detectable_format:title": lambda g: {},
    "detectable_format:json_format": lambda g: {},
    "detectable_format:number_bullet_lists": lambda g: {"num_bullets": g.choice([2, 3, 4])},
    "detectable_format:number_highlighted_sections": lambda g: {"num_highlights": g.choice([1, 2])},
    "detectable_format:multiple_sections": lambda g: {"section_spliter": g.choice(["Section", "PART"]),
                                                      "num_sections": 2},
    "detectable_content:postscript": lambda g: {"postscript_marker": g.choice(["P.S.", "P.P.S"])},
    "detectable_content:number_placeholders": lambda g: {"num_placeholders": g.choice([1, 2])},
    "keywords:existence": lambda g: {"keywords": sorted(g.sample(KEYWORDS, 2))},
    "keywords:forbidden_words": lambda g: {"forbidden_words": sorted(g.sample(COMMON_WORDS, 2))},
    "keywords:frequency": lambda g: {"keyword": g.choice(KEYWORDS), "frequency": g.choice([2, 3]),
                                     "relation": "at least"},
    "keywords:letter_frequency": lambda g: {"letter": g.choice("bkwy"), "let_frequency": g.choice([2, 3, 4]),
                                            "let_relation": "at least"},
    "length_constraints:number_words": lambda g: g.choice([{"num_words": g.choice([40, 50, 60]),
                                                            "relation": "less than"},
                                                           {"num_words": g.choice([15, 20, 30]),
                                                            "relation": "at least"}]),
    "length_constraints:number_sentences": lambda g: g.choice([{"num_sentences": g.choice([3, 4, 5]),
                                                                "relation": "less than"},
                                                               {"num_sentences": g.choice([2, 3]),
                                                                "relation": "at least"}]),
    "length_constraints:number_paragraphs": lambda g: {"num_paragraphs": g.choice([2, 3])},
}

# Pairs this task never asks for together, beyond lm-eval's own conflicts: a whole response in quotes
# cannot also end with a phrase, a JSON answer has no title or sections.
EXTRA_CONFLICTS = {frozenset({"startend:quotation", "startend:end_checker"}),
                   frozenset({"detectable_format:json_format", "detectable_format:title"})}


def compatible_pairs() -> list[tuple[str, str]]:
    """Every unordered pair of constraints that lm-eval's ``INSTRUCTION_CONFLICTS`` and ours allow."""
    from .ifeval_checkers import registry

    checkers, conflicts = registry()
    missing = [k for k in CONSTRAINTS if k not in checkers]
    if missing:
        raise RuntimeError(f"lm-eval has no checker {missing[0]!r}: the installed lm-eval is not the lock's 0.4.13")
    out = []
    for a, b in itertools.combinations(sorted(CONSTRAINTS), 2):
        if b in conflicts.get(a, set()) or a in conflicts.get(b, set()) or frozenset({a, b}) in EXTRA_CONFLICTS:
            continue
        out.append((a, b))
    return out


def _record(key: int, request: str, ids: tuple[str, ...], g: random.Random, held_out_pair: bool) -> dict:
    from .ifeval_checkers import describe

    kwargs = [CONSTRAINTS[i](g) for i in ids]
    prompt = " ".join([request] + [describe(i, k) for i, k in zip(ids, kwargs)])
    return {"key": key, "prompt": prompt, "instruction_id_list": list(ids), "kwargs": kwargs, "request": request,
            "held_out_pair": held_out_pair}


def make_split(n_train: int, n_held_out: int, seed: int = 0, pair_share: float = 0.5,
               held_out_requests: float = 0.3, held_out_pairs: float = 0.25) -> dict[str, list[dict]]:
    """Training and held-out prompts (see the module docstring). ``pair_share``: the share of prompts
    with two constraints (the rest have one); ``held_out_requests`` and ``held_out_pairs``: the shares
    of requests and of constraint pairs kept for the held-out set. Reproducible from ``seed``."""
    g = random.Random(seed)
    requests = list(REQUESTS)
    g.shuffle(requests)
    cut = max(1, round(len(requests) * held_out_requests))
    req = {"held_out": requests[:cut], "train": requests[cut:]}
    pairs = compatible_pairs()
    g.shuffle(pairs)
    pcut = max(1, round(len(pairs) * held_out_pairs))
    pairs_for = {"held_out": pairs, "train": pairs[pcut:]}  # the first pcut pairs: held-out prompts only
    unseen = set(pairs[:pcut])
    singles = sorted(CONSTRAINTS)
    out: dict[str, list[dict]] = {}
    key = 0
    for part, n in (("train", n_train), ("held_out", n_held_out)):
        rows, seen = [], set()
        while len(rows) < n:
            request = g.choice(req[part])
            ids = tuple(g.choice(pairs_for[part])) if g.random() < pair_share else (g.choice(singles),)
            rec = _record(key, request, ids, g, ids in unseen)
            if rec["prompt"] in seen:  # the same request, constraints and parameters drawn twice
                continue
            seen.add(rec["prompt"])
            rows.append(rec)
            key += 1
        out[part] = rows
    return out


def fingerprint(split: dict) -> str:
    """A digest of the prompts (the cache key of what is built from them)."""
    import hashlib

    return hashlib.sha256(json.dumps(split, sort_keys=True).encode()).hexdigest()[:16]
