"""Counts in CLI messages: ``1 path``, ``2 paths``, ``1 entity``, ``3 entities``."""

from __future__ import annotations


def plural(n: int, word: str, many: str | None = None) -> str:
    """``f"{n} {word}"`` for n = 1, else ``f"{n} {many}"`` (default ``word + "s"``); n as given."""
    return f"{n} {word}" if n == 1 else f"{n} {many or word + 's'}"
