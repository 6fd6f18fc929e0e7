"""`raytrack trace` output: JSON against the in-process trace, NDJSON/Parquet round trips, --out."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

import raytrack.io
from raytrack.catalog import resolve_map
from raytrack.cli import main
from raytrack.geometry.floorplan import floor_plan, free_space_points
from raytrack.io import load_building, trace_output
from raytrack.tracing import INTERACTION_NAMES, NONE, Paths, trace

RTOL = 1e-12
PATH_KEYS = ["rx_index", "order", "interactions", "surfaces", "materials", "vertices_m", "length_m", "delay_s",
             "gain_re", "gain_im", "power_db", "aod_theta_rad", "aod_phi_rad", "aoa_theta_rad", "aoa_phi_rad",
             "los", "num_transmissions"]
RECEIVER_KEYS = ["rx_index", "num_paths", "los", "first_delay_s", "total_power_db", "rms_delay_spread_s"]


def _receivers(name: str, n: int, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    building = load_building(name)
    xy = free_space_points(floor_plan(building), n, np.random.default_rng(seed), clearance_m=0.1)
    return building.anchors[0].position_m, np.column_stack([xy, np.full(n, building.tracking_height_m)])


def _argv(map_arg: str, tx, rx, *extra: str, order: int = 2) -> list[str]:
    argv = ["trace", str(map_arg), "--tx", *map(repr, map(float, tx))]
    for p in rx:
        argv += ["--rx", *map(repr, map(float, p))]
    return argv + ["--max-order", str(order), *extra]


def _run_json(capsys, argv: list[str]) -> dict:
    assert main(argv) == 0, capsys.readouterr().err
    return json.loads(capsys.readouterr().out)


def _close(a, b) -> bool:
    if a is None or b is None:
        return a is b
    return bool(np.allclose(a, b, rtol=RTOL, atol=0.0))


def _expect_error(capsys, code: int, *needles: str) -> str:
    err = capsys.readouterr().err
    assert code == 2, f"exit code {code}, stderr: {err}"
    for n in needles:
        assert n in err, f"{n!r} not in stderr: {err}"
    assert "Traceback" not in err and err.count("\n") == 1, err
    return err


@pytest.fixture
def no_trace(monkeypatch):
    """Make loading the map fail loudly: an error must come before any tracing work."""
    def boom(*a, **k):
        raise AssertionError("the map was loaded before --out was checked")
    monkeypatch.setattr(raytrack.io, "load_building", boom)


@pytest.fixture
def scene_copy(tmp_path) -> Path:
    """The shoebox scene (Mitsuba XML, its meshes and sidecar) copied to a temporary folder."""
    src = resolve_map("shoebox")
    shutil.copy(src, tmp_path / src.name)
    shutil.copy(src.with_suffix(".toml"), tmp_path / (src.stem + ".toml"))
    shutil.copytree(src.parent / "meshes", tmp_path / "meshes")
    return tmp_path / src.name


# ----------------------------------------------------------------------------- content


@pytest.mark.parametrize("name", ["shoebox", "office"])
def test_json_equals_the_in_process_trace(name, capsys):
    tx, rx = _receivers(name, 6)
    doc = _run_json(capsys, _argv(name, tx, rx, "--json", "--bandwidth-hz", "500e6"))
    building = load_building(name)
    paths = trace(building, tx, rx, max_order=2)

    assert list(doc) == ["map", "frequency_hz", "tx_m", "rx_m", "max_order", "diffraction", "paths", "receivers"]
    assert doc["map"] == building.name and doc["max_order"] == 2 and doc["diffraction"] is False
    assert doc["frequency_hz"] == paths.frequency_hz
    np.testing.assert_array_equal(doc["tx_m"], tx)
    np.testing.assert_array_equal(doc["rx_m"], rx)
    assert len(doc["paths"]) == len(paths) > len(rx)
    kinds_seen = set()
    for i, rec in enumerate(doc["paths"]):
        assert list(rec) == PATH_KEYS
        real = paths.interaction[i] != NONE
        assert rec["rx_index"] == paths.rx_index[i] and rec["order"] == paths.order[i]
        assert rec["interactions"] == [INTERACTION_NAMES[int(k)] for k in paths.interaction[i][real]]
        assert rec["surfaces"] == paths.surface[i][real].tolist()
        assert rec["materials"] == [building.materials[int(m)].name for m in paths.material[i][real]]
        np.testing.assert_allclose(np.reshape(rec["vertices_m"], (-1, 3)), paths.vertices_m[i][real], rtol=RTOL)
        g = paths.gain[i]
        for key, want in [("length_m", paths.length_m[i]), ("delay_s", paths.delay_s[i]), ("gain_re", g.real),
                          ("gain_im", g.imag), ("power_db", 10 * np.log10(abs(g) ** 2) if g != 0 else None),
                          ("aod_theta_rad", paths.aod_theta_rad[i]), ("aod_phi_rad", paths.aod_phi_rad[i]),
                          ("aoa_theta_rad", paths.aoa_theta_rad[i]), ("aoa_phi_rad", paths.aoa_phi_rad[i])]:
            assert _close(rec[key], want), (i, key, rec[key], want)
        assert rec["los"] is bool(paths.los[i])
        assert rec["num_transmissions"] == paths.num_transmissions[i]
        kinds_seen.update(rec["interactions"])
    assert "reflection" in kinds_seen

    assert len(doc["receivers"]) == len(rx)
    for r, rec in enumerate(doc["receivers"]):
        assert list(rec) == [*RECEIVER_KEYS, "toa_s"]
        mine = paths.rx_index == r
        assert rec["rx_index"] == r and rec["num_paths"] == mine.sum()
        assert rec["los"] is bool(paths.los[mine].any())
        if not mine.any():  # nothing arrives: the delays and the power do not exist
            assert [rec[k] for k in RECEIVER_KEYS[3:]] == [None, None, None] and rec["toa_s"] is None
            continue
        p = np.abs(paths.gain[mine]) ** 2
        tau = paths.delay_s[mine]
        mean = (p * tau).sum() / p.sum()
        assert _close(rec["first_delay_s"], tau.min())
        assert _close(rec["total_power_db"], 10 * np.log10(p.sum()))
        assert np.isclose(rec["rms_delay_spread_s"], np.sqrt((p * (tau - mean) ** 2).sum() / p.sum()), rtol=1e-9)
        assert tau.min() - 1e-9 < rec["toa_s"] < tau.min() + 1e-9


def test_ndjson_and_parquet_hold_the_json_content(tmp_path, capsys):
    tx, rx = _receivers("office", 5)
    doc = _run_json(capsys, _argv("office", tx, rx, "--json"))

    assert main(_argv("office", tx, rx, "--format", "ndjson")) == 0
    text = capsys.readouterr().out
    lines = text.splitlines()
    assert len(lines) == 1 + len(doc["paths"]) and text.endswith("\n")
    first = json.loads(lines[0])
    assert list(first) == ["map", "frequency_hz", "tx_m", "rx_m", "max_order", "diffraction", "receivers"]
    assert trace_output.read_ndjson(text) == doc

    out = tmp_path / "paths.parquet"
    assert main(_argv("office", tx, rx, "--format", "parquet", "--out", str(out))) == 0
    assert f"to {out}" in capsys.readouterr().out
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(out)
    assert table.column_names == PATH_KEYS and table.num_rows == len(doc["paths"])
    assert table.schema.field("interactions").type == pa.list_(pa.string())
    assert table.schema.field("vertices_m").type == pa.list_(pa.list_(pa.float64(), 3))
    assert table.to_pylist() == doc["paths"]
    assert trace_output.read_parquet(out) == doc

    same = tmp_path / "paths.ndjson"  # --out alone: the format from the suffix
    assert main(_argv("office", tx, rx, "--out", str(same))) == 0
    assert same.read_text() == text


def test_every_layout_handles_no_path_and_null_values(tmp_path):
    empty = Paths.empty(np.zeros(3), np.ones((2, 3)), 6.5e9, width=2)
    head = trace_output.header("void", empty, 2)
    receivers = trace_output.receiver_columns(empty)
    import io

    buf = io.BytesIO()
    trace_output.write_json(buf, head, empty, receivers, ["concrete"])
    doc = json.loads(buf.getvalue())
    assert doc["paths"] == []
    assert doc["receivers"] == [{"rx_index": r, "num_paths": 0, "los": False, "first_delay_s": None,
                                 "total_power_db": None, "rms_delay_spread_s": None} for r in range(2)]
    buf = io.BytesIO()
    trace_output.write_ndjson(buf, head, empty, receivers, ["concrete"])
    assert trace_output.read_ndjson(buf.getvalue()) == doc
    with open(tmp_path / "e.parquet", "wb") as fh:
        trace_output.write_parquet(fh, head, empty, receivers, ["concrete"])
    assert trace_output.read_parquet(tmp_path / "e.parquet") == doc


def test_paths_with_gaps_and_zero_gain_encode_like_the_reference():
    """Interaction slots need not be left-packed; a zero gain has a null power."""
    building = load_building("shoebox")
    tx, rx = _receivers("shoebox", 3)
    p = trace(building, tx, rx, max_order=2)
    one = np.flatnonzero((p.interaction != NONE).sum(axis=1) == 1)[::2]  # move their interaction to slot 1
    fields = {}
    for name in ("interaction", "surface", "material", "vertices_m"):
        a = getattr(p, name).copy()
        a[one] = np.roll(a[one], 1, axis=1)
        fields[name] = a
    gain = p.gain.copy()
    gain[0] = 0
    q = dataclasses.replace(p, gain=gain, **fields)
    names = [m.name for m in building.materials]
    got = [json.loads(line) for line in trace_output.encode_paths(q, names, row_sep=b"\n").splitlines()]
    assert len(got) == len(q)
    for i, rec in enumerate(got):
        real = q.interaction[i] != NONE
        assert rec["interactions"] == [INTERACTION_NAMES[int(k)] for k in q.interaction[i][real]]
        assert rec["surfaces"] == q.surface[i][real].tolist()
        assert rec["materials"] == [names[int(m)] for m in q.material[i][real]]
        assert rec["vertices_m"] == q.vertices_m[i][real].tolist()
    assert got[0]["power_db"] is None and got[0]["gain_re"] == 0.0
    # chunks join to the same text
    whole = trace_output.encode_paths(q, names)
    parts = [trace_output.encode_paths(q, names, a, a + 7) for a in range(0, len(q), 7)]
    assert b",".join(parts) == whole


# ----------------------------------------------------------------------------- --out


def test_out_is_atomic_and_fsynced(tmp_path, capsys, monkeypatch):
    tx, rx = _receivers("shoebox", 2)
    doc = _run_json(capsys, _argv("shoebox", tx, rx, "--json"))
    out = tmp_path / "paths.json"
    out.write_text("old content")
    synced = []
    real_fsync = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(fd), real_fsync(fd)))
    assert main(_argv("shoebox", tx, rx, "--json", "--out", str(out))) == 0
    assert "wrote" in capsys.readouterr().out
    assert json.loads(out.read_text()) == doc
    assert synced, "the output was not fsynced"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paths.json"], "temporary file left behind"

    def fail(fh, *a, **k):
        fh.write(b'{"map": "half')
        raise RuntimeError("disk gone")
    monkeypatch.setitem(trace_output.WRITERS, "json", fail)
    with pytest.raises(RuntimeError):
        main(_argv("shoebox", tx, rx, "--json", "--out", str(out)))
    assert json.loads(out.read_text()) == doc, "a failed write touched the old file"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["paths.json"], "temporary file left behind"


@pytest.mark.parametrize("victim", ["shoebox.xml", "shoebox.toml", "meshes/floor.ply"])
def test_out_refuses_an_input_of_the_trace(scene_copy, victim, capsys, no_trace):
    target = scene_copy.parent / victim
    before = target.read_bytes()
    code = main(_argv(scene_copy, [2, 3, 1.5], [[7, 5, 1.2]], "--json", "--out", str(target)))
    _expect_error(capsys, code, "--out", "input", "refusing")
    assert target.read_bytes() == before


def test_out_folder_must_exist_and_be_a_folder(tmp_path, capsys, no_trace):
    missing = tmp_path / "nowhere" / "paths.json"
    code = main(_argv("shoebox", [2, 3, 1.5], [[7, 5, 1.2]], "--out", str(missing)))
    _expect_error(capsys, code, "--out", "does not exist", str(tmp_path / "nowhere"))
    assert not missing.parent.exists(), "the folder was created"
    code = main(_argv("shoebox", [2, 3, 1.5], [[7, 5, 1.2]], "--out", str(tmp_path)))
    _expect_error(capsys, code, "--out", "folder")
    code = main(_argv("shoebox", [2, 3, 1.5], [[7, 5, 1.2]], "--out", os.devnull))
    _expect_error(capsys, code, "--out", "not a regular file")
    code = main(_argv("shoebox", [2, 3, 1.5], [[7, 5, 1.2]], "--format", "parquet"))
    _expect_error(capsys, code, "--out")


# ----------------------------------------------------------------------------- manual and table


def test_help_documents_every_key_and_layout(capsys):
    with pytest.raises(SystemExit):
        main(["trace", "--help"])
    text = capsys.readouterr().out
    for key in ["map", "max_order", "diffraction", "frequency_hz", "tx_m", "rx_m", *PATH_KEYS, *RECEIVER_KEYS,
                "toa_s"]:
        assert f'"{key}"' in text, key
    for word in ["ndjson", "parquet", "--out", "atomically", "metadata key \"raytrack\""]:
        assert word in text, word
    with pytest.raises(SystemExit):
        main(["trace", "shoebox", "--tx", "1", "1", "1", "--rx", "2", "2", "1", "--json", "--format", "ndjson"])


def test_table_counts_read_as_english(capsys):
    assert main(_argv("shoebox", [2, 3, 1.5], [[7, 5, 1.2]], "--transmission", "none", order=0)) == 0
    out = capsys.readouterr().out
    assert "shoebox: 1 path," in out and ": 1 path, LOS" in out and "1 paths" not in out
