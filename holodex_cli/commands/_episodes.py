"""Parsing ``--episodes 0,2,5-9`` (shared by build-index and act)."""

from __future__ import annotations

from holodex_cli.io.dataset import parse_index_list


def parse_episodes(text: str | None) -> list[int] | None:
    """``"0,2,5-9"`` -> [0, 2, 5, 6, 7, 8, 9]; None or "" -> None (all episodes)."""
    return parse_index_list(text) if text else None
