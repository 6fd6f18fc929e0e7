"""Where raytrack keeps what it can rebuild: ``$RAYTRACK_CACHE_DIR``, else ``$XDG_CACHE_HOME/raytrack``, else ``~/.cache/raytrack``."""

from __future__ import annotations

import os
from pathlib import Path


def cache_dir(kind: str) -> Path:
    """The cache folder of one kind of product (``traced-maps``, ``scenes``, ``maps``); not created here."""
    root = os.environ.get("RAYTRACK_CACHE_DIR")
    if root:
        return Path(root).expanduser() / kind
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "raytrack" / kind
