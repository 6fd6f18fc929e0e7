"""argparse types shared by the commands: a bad value is argparse's one-line error naming the flag."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def positive_finite(what: str) -> Callable[[str], float]:
    """An argparse type: a finite number > 0 (``inf`` and ``nan`` parse as floats but are no ``what``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number of {what}") from None
        if not 0 < value < math.inf:
            raise argparse.ArgumentTypeError(f"must be a finite number of {what} > 0, got {text!r}")
        return value

    return parse


MIN_PARTICLES = 100
"""Fewer particles give no usable spread (one particle reports a covariance of zero)."""
MAX_PARTICLES = 2_000_000
"""About 350 bytes of working memory per particle and step: 2 M is ≈ 0.7 GB."""


def particle_count(text: str) -> int:
    """An argparse type: an integer number of particles in ``[MIN_PARTICLES, MAX_PARTICLES]``."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number of particles") from None
    if not MIN_PARTICLES <= value <= MAX_PARTICLES:
        raise argparse.ArgumentTypeError(
            f"must be between {MIN_PARTICLES} and {MAX_PARTICLES:,} particles (about 350 bytes each per step), "
            f"got {value:,}")
    return value
