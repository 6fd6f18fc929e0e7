"""`raytrack trace --diffraction`: the diffracted paths through the CLI, named in every layout."""

from __future__ import annotations

import json

import numpy as np
import pytest

from raytrack.cli import main
from raytrack.em.interactions import DIFFRACTION
from raytrack.io import load_building, trace_output
from raytrack.tracing import Tracer, TraceConfig

TX_M = [1.0, 1.25, 2.5]
RX_M = [[18.75, 9.0, 1.2], [15.0, 1.5, 1.2]]  # behind the L corridor's corner, and in sight of the TX


def _argv(*extra: str) -> list[str]:
    argv = ["trace", "lcorridor", "--tx", *map(str, TX_M)]
    for p in RX_M:
        argv += ["--rx", *map(str, p)]
    return argv + ["--max-order", "1", *extra]


@pytest.fixture(scope="module")
def expected():
    building = load_building("lcorridor")
    return building, Tracer(building, TraceConfig(max_order=1, diffraction=True)).trace(np.array(TX_M), np.array(RX_M))


def test_json_carries_the_diffracted_paths_by_name(capsys, expected):
    building, paths = expected
    assert main(_argv("--diffraction", "--json")) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["diffraction"] is True
    assert len(doc["paths"]) == len(paths)
    diffracted = np.flatnonzero(np.any(paths.interaction == DIFFRACTION, axis=1))
    names = {1: "reflection", 4: "transmission", 8: "diffraction"}
    seen = set()
    for i, rec in enumerate(doc["paths"]):
        real = paths.interaction[i] != 0
        assert rec["interactions"] == [names[int(k)] for k in paths.interaction[i][real]], rec
        if i in diffracted:
            assert rec["surfaces"] == paths.surface[i][real].tolist()
            assert rec["materials"] == [building.materials[int(m)].name for m in paths.material[i][real]]
            np.testing.assert_allclose(rec["vertices_m"], paths.vertices_m[i][real], rtol=1e-12)
            np.testing.assert_allclose(rec["delay_s"], paths.delay_s[i], rtol=1e-12)
            seen.add(tuple(rec["interactions"]))
    # the edge alone, and with a reflection before or after it
    assert seen == {("diffraction",), ("reflection", "diffraction"), ("diffraction", "reflection")}, seen
    # Off: the same receivers have no diffracted path, and the header says so.
    assert main(_argv("--json")) == 0
    off = json.loads(capsys.readouterr().out)
    assert off["diffraction"] is False
    assert len(off["paths"]) == len(paths) - len(diffracted)
    assert all("diffraction" not in rec["interactions"] for rec in off["paths"])


def test_parquet_and_table_name_the_diffraction(tmp_path, capsys, expected):
    _, paths = expected
    out = tmp_path / "p.parquet"
    assert main(_argv("--diffraction", "--out", str(out))) == 0
    capsys.readouterr()
    doc = trace_output.read_parquet(out)
    n = int(np.any(paths.interaction == DIFFRACTION, axis=1).sum())
    assert n > 0 and sum("diffraction" in rec["interactions"] for rec in doc["paths"]) == n
    assert main(_argv("--diffraction")) == 0
    table = capsys.readouterr().out
    assert "max order 1, edge diffraction" in table
    first_rx = table.split("\nrx 1")[0]
    assert first_rx.count(" D") >= 1, first_rx  # diffraction on surface k reads "Dk"
