"""Rule-based parsing of the manipulated object's name from a Bridge instruction."""

from __future__ import annotations

import re

_ARTICLES = r"(?:the|a|an|some|that|this|one)\s+"
_PATTERNS = [
    # "put the X in/on/into/onto ... the Y", "move the X to the Y", "place X next to Y"
    rf"^(?:put|place|move|set|drop|transfer|stack|push|slide|take|bring|get)\s+(?:{_ARTICLES})?(?P<obj>.+?)\s+"
    r"(?:in|into|inside|on|onto|on top of|to|towards|toward|from|off|out of|at|next to|near|under|over|in front of|behind|"
    r"between|left of|right of|above|below|upright|back)\b",
    # "pick up the X", "pick the X up", "lift the X", "grab the X"
    rf"^(?:pick up|pick|lift up|lift|grab|grasp|hold|take out|remove)\s+(?:{_ARTICLES})?(?P<obj>.+?)(?:\s+up)?(?:\s+(?:from|out of|off|and)\b.*)?$",
    # "flip the X upright", "turn the X ...", "open/close the X", "fold the X", "wipe ... with the X"
    rf"^(?:flip|turn|rotate|open|close|fold|unfold|wipe|sweep|knock over|topple)\s+(?:over\s+)?(?:{_ARTICLES})?(?P<obj>.+?)(?:\s+(?:upright|over|vertical|horizontal|to|with|which|that|in|on|from)\b.*)?$",
    # anything else: the verb's object ("put X ..." without a preposition)
    rf"^(?:put|place|move|set|drop|transfer|stack|push|slide|take|bring|get)\s+(?:{_ARTICLES})?(?P<obj>.+)$",
]
_COMPILED = [re.compile(p) for p in _PATTERNS]
_TRAILING = re.compile(r"\s+(?:up|down|away|there|here|please)$")


def parse_object_name(instruction: str) -> str:
    """The object a pick-and-place instruction acts on ("put the red cup in the sink" -> "red cup").

    Falls back to the instruction's first noun-ish words when no rule matches; returns "object" for an
    empty instruction.
    """
    text = re.sub(r"[^a-z0-9\s\-']", " ", instruction.lower()).strip()
    text = re.sub(r"\s+", " ", text)
    if not text:
        return "object"
    for pat in _COMPILED:
        m = pat.match(text)
        if m and m.group("obj").strip():
            return _clean(m.group("obj"))
    words = [w for w in text.split() if w not in {"the", "a", "an"}]
    return _clean(" ".join(words[1:3]) if len(words) > 1 else words[0])


def _clean(name: str) -> str:
    """Drop leading articles and trailing particles."""
    name = re.sub(rf"^{_ARTICLES}", "", name.strip())
    prev = None
    while prev != name:
        prev, name = name, _TRAILING.sub("", name)
    return name.strip() or "object"
