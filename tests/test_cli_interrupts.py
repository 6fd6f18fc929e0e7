"""Real signals to real runs: Ctrl-C (SIGINT) or SIGKILL in the middle of `simulate` and `track`.

Each run replaces a complete earlier output; after the signal that output must be as it
was, and what the run leaves beside it is whole or marked ``.partial``. The signal is sent
once the run is observably inside its work (the ``.partial`` recording has data; the
tracker has started), never after a fixed sleep, so a slow machine only makes it later.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from raytrack.cli import main
from raytrack.constants import SPEED_OF_LIGHT_M_S as C
from raytrack.tracking.measurement import ranges_m
from raytrack.viz import log_truth, open_recording, set_epoch
from raytrack.viz.inspect import recording_complete
from raytrack.viz.recording import partial_path

pytestmark = pytest.mark.skipif(os.name != "posix", reason="POSIX signals")

SIGNALS = pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])

# `raytrack` itself, with SIGINT handled as in a terminal (a job started in the background
# by a shell may inherit it ignored) and, for `track`, a marker file once the tracker runs.
LAUNCH = """\
import os, signal, sys
signal.signal(signal.SIGINT, signal.default_int_handler)
mark = os.environ.get("RAYTRACK_TEST_MARK")
if mark:
    import raytrack.tracking.runner as runner
    run_filter = runner.run_filter
    def announced(*args, **kwargs):
        open(mark, "w").close()
        return run_filter(*args, **kwargs)
    runner.run_filter = announced
from raytrack.cli import main
sys.exit(main(sys.argv[1:]))
"""


def start(argv: list[str], logs: Path, mark: Path | None = None) -> subprocess.Popen:
    env = dict(os.environ, **({"RAYTRACK_TEST_MARK": str(mark)} if mark else {}))
    return subprocess.Popen([sys.executable, "-c", LAUNCH, *argv], stdout=open(logs / "stdout", "wb"),
                            stderr=open(logs / "stderr", "wb"), env=env)


def signal_when(proc: subprocess.Popen, ready, what: str, sig: int, logs: Path, timeout_s: float = 180.0) -> int:
    """Send ``sig`` as soon as ``ready()``; the run's exit code."""
    deadline = time.monotonic() + timeout_s
    try:
        while not ready():
            if proc.poll() is not None:
                pytest.fail(f"the run ended (exit {proc.returncode}) before {what}: {stderr(logs)}")
            if time.monotonic() > deadline:
                pytest.fail(f"no {what} after {timeout_s:g} s: {stderr(logs)}")
            time.sleep(0.01)
        proc.send_signal(sig)
        return proc.wait(timeout=timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def stderr(logs: Path) -> str:
    return (logs / "stderr").read_text(errors="replace")[-2000:]


def expected_exit(sig: int) -> int:
    return 130 if sig == signal.SIGINT else -signal.SIGKILL  # the CLI's Ctrl-C code; killed by the signal


@SIGNALS
def test_simulate_signalled_while_recording_keeps_the_earlier_recording(tmp_path, sig):
    out, logs = tmp_path / "out", tmp_path
    out.mkdir()
    rrd = out / "office.rrd"
    with open_recording(rrd, recording_id="earlier") as rec:  # a complete earlier recording
        for k in range(5):
            set_epoch(rec, k, 0.1 * k)
            log_truth(rec, [k, 1.0, 1.0])
    before = rrd.read_bytes()
    partial = partial_path(rrd)
    proc = start(["simulate", "office", "--seconds", "3", "--filters", "ekf", "--rrd", str(rrd), "--quiet"], logs)
    code = signal_when(proc, lambda: partial.is_file() and partial.stat().st_size > 0,
                       f"data in {partial.name}", sig, logs)
    assert code == expected_exit(sig), f"exit {code}: {stderr(logs)}"
    assert rrd.read_bytes() == before, "the signalled run changed the complete recording"
    assert sorted(p.name for p in out.iterdir()) == ["office.rrd", "office.rrd.partial"], list(out.iterdir())
    assert recording_complete(rrd)
    if sig == signal.SIGINT:  # the run closed its partial recording: it has its footer
        assert recording_complete(partial), "the interrupted run's .partial has no footer"
        assert "interrupted" in stderr(logs)


def write_inputs(folder: Path, epochs: int) -> tuple[Path, Path]:
    """Four anchors and TOA of a target walking a straight line in a 12 × 9 m room."""
    anchors_m = np.array([[0.0, 0.0, 2.5], [12.0, 0.0, 2.5], [12.0, 9.0, 2.5], [0.0, 9.0, 2.5]])
    t = np.arange(epochs) * 0.1
    xy = np.column_stack([2.0 + 8.0 * t / t[-1], 3.0 + 3.0 * t / t[-1]])
    toa = ranges_m(xy, anchors_m, 1.0) / C + 1e-9 * np.random.default_rng(1).standard_normal((epochs, 4))
    anchors, meas = folder / "anchors.csv", folder / "meas.csv"
    with open(anchors, "w", newline="") as fh:
        csv.writer(fh).writerows([["anchor_id", "x_m", "y_m", "z_m"]] + [[f"A{m}", *p] for m, p in enumerate(anchors_m)])
    with open(meas, "w", newline="") as fh:
        csv.writer(fh).writerows([["time_s", "anchor_id", "toa_s", "rss_dbm"]]
                                 + [[f"{t[k]:.3f}", f"A{m}", repr(float(toa[k, m])), ""]
                                    for k in range(epochs) for m in range(4)])
    return anchors, meas


@SIGNALS
def test_track_signalled_while_tracking_keeps_the_earlier_estimates(tmp_path, sig):
    out, logs = tmp_path / "out", tmp_path
    out.mkdir()
    anchors, meas = write_inputs(out, epochs=600)
    est = out / "est.csv"
    io = ["track", "--anchors", str(anchors), "--measurements", str(meas), "--out", str(est), "--height-m", "1"]
    assert main(io + ["--filter", "ekf"]) == 0  # the complete earlier output
    before = est.read_bytes()
    mark = logs / "tracking"
    # a particle filter slow enough (minutes) that the signal lands while it runs
    proc = start(io + ["--filter", "pf", "--particles", "400000"], logs, mark=mark)
    code = signal_when(proc, mark.exists, "the tracker starting", sig, logs)
    assert code == expected_exit(sig), f"exit {code}: {stderr(logs)}"
    assert est.read_bytes() == before, "the signalled run changed the complete EST.csv"
    assert sorted(p.name for p in out.iterdir()) == ["anchors.csv", "est.csv", "meas.csv"], list(out.iterdir())
