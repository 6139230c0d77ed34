"""Chosen answers corrected by rule, for the ``corrected`` setting of the verifiable-instruction bench.

On-policy samples never teach a constraint the start model never meets: SmolLM2-135M-Instruct's
samples follow "all lowercase", "all capitals", "wrap in quotation marks" and "end with this phrase"
in none of 360 samples (docs/bench_llm.md), so every pair of such a prompt has two failing answers or
is dropped. ``correct(record, text)`` rewrites the best sample by simple rules, one per constraint
(lowercase it, capitalise it, drop the commas, wrap it in quotes, append the end phrase, add the title,
the postscript, the keywords, placeholders, highlights, sections or bullets, cut it below a word or
sentence limit), and the result is kept only if lm-eval's checkers then find every constraint followed.
The checkers stay the judge; the rules only propose. This is the "answers corrected by rule" remedy
(FACTS.md), made a setting of its own so that the table shows it beside the on-policy data.
"""

from __future__ import annotations

import json
import re

from .ifeval_checkers import score

# Applied in this order: content is added first, then wrapping, then the rewrites of every character
# (case, commas), so that a later rule never undoes an earlier one's check.
ORDER = ("detectable_format:title", "keywords:existence", "keywords:frequency", "detectable_content:number_placeholders",
         "keywords:forbidden_words", "length_constraints:number_words", "length_constraints:number_sentences",
         "detectable_format:number_highlighted_sections", "detectable_format:number_bullet_lists",
         "detectable_format:multiple_sections", "length_constraints:number_paragraphs",
         "detectable_content:postscript", "detectable_format:json_format", "startend:end_checker",
         "startend:quotation", "change_case:english_lowercase", "change_case:english_capital",
         "punctuation:no_comma")


def _sentences(text: str) -> list[str]:
    parts = [s.strip() for s in re.split(r"(?<=[.!?])\s+", text.strip()) if s.strip()]
    return parts or [text.strip()]


def _title(record: dict) -> str:
    words = re.findall(r"[A-Za-z]+", record.get("request", record["prompt"]))[:4]
    return " ".join(w.capitalize() for w in words) or "Answer"


def _rule(cid: str, kw: dict, text: str, record: dict) -> str | None:
    s = _sentences(text)
    if cid == "change_case:english_lowercase":
        return text.lower()
    if cid == "change_case:english_capital":
        return text.upper()
    if cid == "punctuation:no_comma":
        return text.replace(",", "")
    if cid == "startend:quotation":
        return '"' + text.strip().strip('"') + '"'
    if cid == "startend:end_checker":
        return text.rstrip() + "\n" + kw["end_phrase"]
    if cid == "detectable_format:title":
        return text if re.search(r"<<[^\n]+>>", text) else f"<<{_title(record)}>>\n\n{text}"
    if cid == "detectable_content:postscript":
        return text.rstrip() + f"\n\n{kw['postscript_marker']} Thank you for reading."
    if cid == "keywords:existence":
        missing = [k for k in kw["keywords"] if not re.search(k, text, flags=re.IGNORECASE)]
        return text if not missing else text.rstrip() + "\n\nKeywords: " + " and ".join(missing) + "."
    if cid == "keywords:frequency":
        have = len(re.findall(r"\b" + re.escape(kw["keyword"]) + r"\b", text, flags=re.IGNORECASE))
        extra = max(0, kw["frequency"] - have)
        return text if not extra else text.rstrip() + "\n\n" + " ".join([kw["keyword"].capitalize() + "."] * extra)
    if cid == "keywords:forbidden_words":
        for w in kw["forbidden_words"]:
            text = re.sub(r"\b" + re.escape(w) + r"\b\s?", "", text, flags=re.IGNORECASE)
        return text
    if cid == "detectable_content:number_placeholders":
        return text.rstrip() + " " + " ".join(["[name]", "[date]", "[place]"][:kw["num_placeholders"]])
    if cid == "detectable_format:number_highlighted_sections":
        n = kw["num_highlights"]
        return "\n".join(f"*{x}*" if i < n else x for i, x in enumerate(s)) if len(s) >= n else None
    if cid == "detectable_format:number_bullet_lists":
        n = kw["num_bullets"]
        return "\n".join(f"* {x}" for x in s[:n]) if len(s) >= n else None
    if cid == "detectable_format:multiple_sections":
        n, name = kw["num_sections"], kw["section_spliter"]
        if len(s) < n:
            return None
        k = -(-len(s) // n)
        return "\n\n".join(f"{name} {i + 1}\n" + " ".join(s[i * k:(i + 1) * k]) for i in range(n))
    if cid == "length_constraints:number_paragraphs":
        n = kw["num_paragraphs"]
        if len(s) < n:
            return None
        k = -(-len(s) // n)
        return "\n\n***\n\n".join(" ".join(s[i * k:(i + 1) * k]) for i in range(n))
    if cid == "length_constraints:number_words" and kw["relation"] == "less than":
        words = text.split()
        return text if len(words) < kw["num_words"] else " ".join(words[:kw["num_words"] - 1])
    if cid == "length_constraints:number_sentences" and kw["relation"] == "less than":
        return " ".join(s[:kw["num_sentences"] - 1])
    if cid == "detectable_format:json_format":
        return json.dumps({"answer": text.strip()})
    return None  # no rule (at-least counts, letters, capital-word frequency): the sample must meet it itself


def correct(record: dict, text: str) -> str | None:
    """``text`` rewritten to follow every constraint of ``record``, or None when the rules cannot make
    lm-eval's checkers accept it."""
    if all(score(record, text)["strict"]):
        return text
    ids = dict(zip(record["instruction_id_list"], record["kwargs"]))
    out = text
    for cid in ORDER:
        if cid in ids:
            v = score({**record, "instruction_id_list": [cid], "kwargs": [ids[cid]]}, out)
            if v["strict"][0]:
                continue
            new = _rule(cid, ids[cid], out, record)
            if new is None or not new.strip():
                return None
            out = new
    return out if all(score(record, out)["strict"]) else None
