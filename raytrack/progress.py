"""Progress for long commands: a bar on a terminal, periodic one-line reports anywhere else.

Under a pipe, ``nohup`` or a batch scheduler a bar's carriage returns make an unreadable
log, and tqdm's ``disable=None`` prints nothing at all; :func:`progress` then returns a
:class:`LineProgress`, which writes one line (done, rate, elapsed, ETA, stage) at most
every ``interval_s`` seconds and at the end. Both offer tqdm's ``update``,
``set_postfix_str``, ``n`` and ``close``.
"""

from __future__ import annotations

import sys
import time
from typing import IO


class LineProgress:
    """tqdm's interface as periodic lines (see the module doc)."""

    def __init__(self, total: float, desc: str, unit: str, *, initial: float = 0, file: IO[str] | None = None,
                 interval_s: float = 10.0) -> None:
        self.total, self.desc, self.unit, self.n = float(total), desc, unit, float(initial)
        self._file = file or sys.stderr
        self._interval = float(interval_s)
        self._start = self._last = time.monotonic()
        self._initial = float(initial)
        self._stage = ""

    def set_postfix_str(self, text: str, refresh: bool = True) -> None:
        self._stage = str(text)

    def update(self, n: float = 1) -> None:
        self.n += n
        now = time.monotonic()
        if now - self._last >= self._interval or self.n >= self.total:
            self._last = now
            self._write(now)

    def _write(self, now: float) -> None:
        elapsed = now - self._start
        done = self.n - self._initial
        rate = done / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.n) / rate if rate > 0 else float("nan")
        eta = f"ETA {left:.0f} s" if left == left else "ETA ?"
        count = f"{self.n:.0f} %" if self.unit == "%" else f"{self.n:.0f}/{self.total:.0f} {self.unit}s"
        stage = f" ({self._stage})" if self._stage else ""
        print(f"{self.desc}: {count}, {elapsed:.0f} s, {eta}{stage}", file=self._file, flush=True)

    def close(self) -> None:
        if self.n < self.total:  # stopped early: say where
            self._write(time.monotonic())


def progress(total: float, desc: str, unit: str, *, initial: float = 0, file: IO[str] | None = None):
    """A tqdm bar when ``file`` (default stderr) is a terminal, else a :class:`LineProgress`."""
    stream = file or sys.stderr
    if getattr(stream, "isatty", lambda: False)():
        from tqdm import tqdm

        # tqdm's own layout: the stage goes inside its brackets, after the rate ("[00:03<00:05, 9.1%/s, bias map]")
        return tqdm(total=total, initial=initial, desc=desc, unit=unit, file=stream, mininterval=0.5,
                    dynamic_ncols=True)
    return LineProgress(total, desc, unit, initial=initial, file=stream)
