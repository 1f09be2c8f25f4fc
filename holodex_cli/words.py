"""Counted nouns and articles for messages: "1 episode", "3 episodes", "an encoder".

Standard library only, so that any layer (library errors, command summaries) can use it.
"""

from __future__ import annotations

_IRREGULAR = {"index": "indexes", "policy": "policies", "pass": "passes"}


def plural(word: str) -> str:
    """The plural of one of this tool's nouns: "episode" -> "episodes", "policy" -> "policies"."""
    if word in _IRREGULAR:
        return _IRREGULAR[word]
    if word.endswith(("s", "x", "ch", "sh")):
        return word + "es"
    if word.endswith("y") and len(word) > 1 and word[-2] not in "aeiou":
        return word[:-1] + "ies"
    return word + "s"


def count(n: float, word: str, many: str | None = None) -> str:
    """``n`` and the noun, singular for exactly 1: count(1, "episode") -> "1 episode",
    count(2, "BC training") -> "2 BC trainings" (the last word is made plural)."""
    if n == 1:
        return f"{n} {word}"
    if many is None:
        head, _, last = word.rpartition(" ")
        many = f"{head} {plural(last)}" if head else plural(last)
    return f"{n} {many}"


def article(word: str) -> str:
    """``word`` after "a" or "an" by its first letter: "an encoder", "a policy", "an index"."""
    return f"{'an' if word[:1].lower() in 'aeiou' else 'a'} {word}"
