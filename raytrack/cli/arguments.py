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
