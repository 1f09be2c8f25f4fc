"""Parsing ``--episodes 0,2,5-9`` (shared by build-index and act)."""

from __future__ import annotations

from holodex_cli.errors import UsageError


def parse_episodes(text: str | None) -> list[int] | None:
    """``"0,2,5-9"`` -> [0, 2, 5, 6, 7, 8, 9]; None or "" -> None (all episodes)."""
    if not text:
        return None
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        try:
            if "-" in part:
                lo, hi = (int(p) for p in part.split("-", 1))
                if hi < lo:
                    raise ValueError
                out.extend(range(lo, hi + 1))
            else:
                out.append(int(part))
        except ValueError:
            raise UsageError(f"--episodes {text!r}: expected numbers and ranges like 0,2,5-9") from None
    return out
