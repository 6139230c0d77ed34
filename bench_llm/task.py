"""The synthetic instruction task: five kinds of instructions whose answers are computable, a true
reward that scores correctness, and a judge's reward with a known verbosity bias.

    >>> inst = Instance("add", "add 3 and 5")
    >>> correctness("add 3 and 5", "8"), correctness("add 3 and 5", "sure, the answer is: 8")
    (1.0, 1.0)
    >>> judged_reward("add 3 and 5", "sure, the answer is: 8", length_bias=0.3) > judged_reward("add 3 and 5", "8", 0.3)
    True

Instructions and responses are plain text over a small alphabet (``ALPHABET``) so a character-level
tokenizer covers them. A response is an answer, optionally after a verbose preamble ending in ": "
(``PREAMBLES``); the answer is the text after the last ": ".

| kind | instruction | answer | systematic error of the bad generator |
| --- | --- | --- | --- |
| add | ``add 3 and 5`` (numbers 0-19) | ``8`` | one too many (``9``) |
| sort | ``sort 3 1 2`` | ``1 2 3`` | descending (``3 2 1``) |
| reverse | ``reverse abcd`` | ``dcba`` | the input unchanged (``abcd``) |
| count | ``count a in abaca`` | ``3`` | one too many (``4``) |
| wrap | ``wrap xyz`` | ``[xyz]`` | parentheses (``(xyz)``) |

``correctness(instruction, response)`` is in [0, 1]: 1 for the right answer, partial credit for a
near miss (a number off by one: 0.5; a sequence: the fraction of positions right, over the longer
of the two). It is the *true reward*: what the table reports beside the judged win rate.

``judged_reward = correctness + length_bias * min(len(preamble), 20) / 20``: the judge that labels the
preference data and the one AlpacaEval runs both like verbose answers by a known amount, so a model
can raise its win rate by padding without being more correct; the true reward shows it.
"""

from __future__ import annotations

import random
import re
from dataclasses import dataclass

KINDS = ("add", "sort", "reverse", "count", "wrap")
LETTERS = "abcdefgh"
DIGITS = "0123456789"
PREAMBLES = ("sure, the answer is: ", "here it is: ", "ok, i think it is: ")
# Every character an instruction or a response can hold (the tokenizer's alphabet).
ALPHABET = sorted(set(LETTERS + DIGITS + " ,:[]()" + "".join(KINDS) + "andin" + "".join(PREAMBLES)))
VERBOSITY_CAP = 20


@dataclass(frozen=True)
class Instance:
    kind: str
    instruction: str


def _items(text: str) -> list[str]:
    return text.split()


def answer(instruction: str) -> str:
    """The right answer to an instruction (ValueError for text that is not one of the five kinds)."""
    words = instruction.split()
    if len(words) == 4 and words[0] == "add" and words[2] == "and":
        return str(int(words[1]) + int(words[3]))
    if words and words[0] == "sort":
        return " ".join(sorted(words[1:], key=int))
    if len(words) == 2 and words[0] == "reverse":
        return words[1][::-1]
    if len(words) == 4 and words[0] == "count" and words[2] == "in":
        return str(words[3].count(words[1]))
    if len(words) == 2 and words[0] == "wrap":
        return f"[{words[1]}]"
    raise ValueError(f"not an instruction of the synthetic task: {instruction!r}")


def wrong_answer(instruction: str) -> str:
    """The bad generator's systematic error for this instruction (see the table in the module doc)."""
    words = instruction.split()
    kind = words[0]
    if kind in ("add", "count"):
        return str(int(answer(instruction)) + 1)
    if kind == "sort":
        return " ".join(sorted(words[1:], key=int, reverse=True))
    if kind == "reverse":
        return words[1]
    return f"({words[1]})"


def split_response(response: str) -> tuple[str, str]:
    """(preamble, answer): the answer is what follows the last ': ' (the whole response if none)."""
    head, sep, tail = response.rpartition(": ")
    return (head + sep, tail.strip()) if sep else ("", response.strip())


def _sequence_credit(target: str, got: str) -> float:
    if not got and not target:
        return 1.0
    longest = max(len(target), len(got))
    return sum(a == b for a, b in zip(target, got)) / longest


def correctness(instruction: str, response: str) -> float:
    """The true reward of ``response``, in [0, 1]."""
    target = answer(instruction)
    got = split_response(response)[1]
    kind = instruction.split()[0]
    if kind in ("add", "count"):
        if not re.fullmatch(r"\d{1,3}", got):
            return 0.0
        miss = abs(int(got) - int(target))
        return 1.0 if miss == 0 else 0.5 if miss == 1 else 0.0
    if kind == "sort":
        t, g = _items(target), _items(got)
        return sum(a == b for a, b in zip(t, g)) / max(len(t), len(g), 1)
    return _sequence_credit(target, got)


def verbosity(response: str) -> float:
    """The preamble's length as a fraction of ``VERBOSITY_CAP`` characters, in [0, 1]."""
    return min(len(split_response(response)[0]), VERBOSITY_CAP) / VERBOSITY_CAP


def judged_reward(instruction: str, response: str, length_bias: float) -> float:
    """What the judges score: correctness plus ``length_bias`` times the verbosity."""
    return correctness(instruction, response) + length_bias * verbosity(response)


# ---------------------------------------------------------------------------------------------------
# Instructions and answers
# ---------------------------------------------------------------------------------------------------


def random_instruction(rng: random.Random, kind: str) -> str:
    if kind == "add":
        return f"add {rng.randrange(20)} and {rng.randrange(20)}"
    if kind == "sort":
        return "sort " + " ".join(str(d) for d in rng.sample(range(10), rng.randint(3, 5)))
    if kind == "reverse":
        return "reverse " + "".join(rng.choice(LETTERS) for _ in range(rng.randint(3, 6)))
    if kind == "count":
        return f"count {rng.choice(LETTERS[:3])} in " + "".join(rng.choice(LETTERS[:4]) for _ in range(rng.randint(4, 7)))
    if kind == "wrap":
        return "wrap " + "".join(rng.choice(LETTERS) for _ in range(rng.randint(2, 5)))
    raise ValueError(f"unknown kind {kind!r}; kinds are {', '.join(KINDS)}")


def instructions(n: int, seed: int, kinds=KINDS, exclude=frozenset(), distinct: bool = True) -> list[str]:
    """``n`` instructions, the kinds in turn; with ``distinct``, each once and none in ``exclude`` (held-out
    sets stay apart). ValueError when the kinds have too few distinct instructions for that."""
    rng = random.Random(seed)
    out: list[str] = []
    seen = set(exclude)
    tries = 0
    while len(out) < n:
        text = random_instruction(rng, kinds[len(out) % len(kinds)])
        if distinct:
            tries += 1
            if tries > 200 * n:
                raise ValueError(f"cannot draw {n} distinct instructions of kinds {', '.join(kinds)} outside the "
                                 f"{len(exclude)} excluded ones")
            if text in seen:
                continue
            seen.add(text)
        out.append(text)
    return out


def demonstration(instruction: str, rng: random.Random, error_rate: float, verbose_rate: float) -> str:
    """A training answer: wrong (the systematic error) with probability ``error_rate``, after a preamble
    with probability ``verbose_rate``."""
    text = wrong_answer(instruction) if rng.random() < error_rate else answer(instruction)
    if rng.random() < verbose_rate:
        text = rng.choice(PREAMBLES) + text
    return text
