"""Near matches of a mistyped task name, for the error messages of every task family."""

from __future__ import annotations

import difflib


def near_matches(name: str, choices: list[str], n: int = 8) -> list[str]:
    return difflib.get_close_matches(name, choices, n=n, cutoff=0.5) or sorted(choices)[:n]
