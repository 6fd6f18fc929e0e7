"""Shared test fixtures."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator, so every random test is reproducible."""
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory):
    """Traced maps the CLI caches go to a folder of the test run, never the user's cache."""
    import os

    folder = tmp_path_factory.mktemp("raytrack-cache")
    old = os.environ.get("RAYTRACK_CACHE_DIR")
    os.environ["RAYTRACK_CACHE_DIR"] = str(folder)
    yield folder
    if old is None:
        os.environ.pop("RAYTRACK_CACHE_DIR", None)
    else:
        os.environ["RAYTRACK_CACHE_DIR"] = old
