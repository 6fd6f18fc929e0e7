"""open_recording (atomic, complete on failure), the blueprint, reading back, `raytrack view`."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import rerun as rr
from rerun.chunk import RrdReader

from raytrack.cli import main
from raytrack.cli import view as view_cli
from raytrack.errors import InputError, RaytrackWarning
from raytrack.viz import (
    blueprint_views,
    component_rows,
    default_blueprint,
    entity_path,
    log_truth,
    open_recording,
    set_epoch,
    summarize_rrd,
)
from raytrack.viz.recording import partial_path


def _write(path, epochs: int = 3, fail_at: int | None = None) -> None:
    with open_recording(path, recording_id="test-recording") as rec:
        for k in range(epochs):
            if k == fail_at:
                raise RuntimeError(f"simulated failure at epoch {k}")
            set_epoch(rec, k, 0.5 * k)
            log_truth(rec, [k, 2.0 * k, 1.0])


def test_recording_is_moved_into_place_and_reads_back(tmp_path):
    path = tmp_path / "run.rrd"
    _write(path, epochs=4)
    assert path.is_file(), "the recording is not at its target path"
    assert not partial_path(path).exists(), f"temporary file left behind: {partial_path(path)}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.rrd"], list(tmp_path.iterdir())
    stores = RrdReader(path).recordings()
    assert [s.recording_id for s in stores] == ["test-recording"], stores
    s = summarize_rrd(path)
    assert s["world/truth"]["rows"] == 4, s["world/truth"]
    assert s["world/truth"]["timelines"] == ["step", "time"], s["world/truth"]
    assert s["world/truth"]["ranges"] == {"step": [0, 3], "time": [0.0, 1.5]}, s["world/truth"]["ranges"]
    positions = np.vstack(component_rows(path, "world/truth", "Points3D:positions"))
    np.testing.assert_allclose(positions, [[k, 2.0 * k, 1.0] for k in range(4)], atol=1e-6)
    # Reproducibility: no wall-clock timeline sneaks in.
    assert all("log_time" not in e["timelines"] and "log_tick" not in e["timelines"] for e in s.values()), s


@pytest.mark.parametrize("interrupt", [RuntimeError("simulated failure at epoch 3"), KeyboardInterrupt()])
def test_a_run_that_stops_early_keeps_the_previous_file_and_a_readable_partial(tmp_path, interrupt):
    path = tmp_path / "failed.rrd"
    _write(path, epochs=6)  # a complete earlier recording
    before = summarize_rrd(path)

    def stop(k):
        raise interrupt

    with pytest.raises(type(interrupt)), pytest.warns(RaytrackWarning, match="previous recording there is unchanged"):
        with open_recording(path, recording_id="test-recording") as rec:
            for k in range(10):
                if k == 3:
                    stop(k)
                set_epoch(rec, k, 0.5 * k)
                log_truth(rec, [k, 2.0 * k, 1.0])
    assert summarize_rrd(path) == before, "an interrupted run replaced a complete recording"
    partial = partial_path(path)
    assert partial.is_file(), "the interrupted run's partial recording is gone"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a file without its footer warns on open: it must have one
        s = summarize_rrd(partial)
    assert s["world/truth"]["rows"] == 3, f"epochs 0..2 were logged before the failure, got {s['world/truth']}"
    assert s["world/truth"]["ranges"]["step"] == [0, 2]
    assert blueprint_views(partial), "the blueprint of a failed run is missing"


def test_existing_file_is_replaced_and_folders_created(tmp_path):
    path = tmp_path / "out" / "deeper" / "run.rrd"
    _write(path, epochs=5)
    _write(path, epochs=2)
    assert summarize_rrd(path)["world/truth"]["rows"] == 2, "the second run must replace the first"


def test_folder_as_target_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match=str(tmp_path)):
        with open_recording(tmp_path):
            pass


def test_default_blueprint_views(tmp_path):
    path = tmp_path / "bp.rrd"
    _write(path, epochs=1)
    views = {(v["kind"], v["origin"]) for v in blueprint_views(path)}
    expected = {("3D", "world"), ("2D", "floorplan"), ("TimeSeries", "plots/error"), ("TimeSeries", "plots/ess"),
                ("TimeSeries", "plots/nees"), ("TimeSeries", "plots"), ("BarChart", "plots/cir")}
    assert views == expected, f"views {sorted(views)}"


def test_blueprint_with_anchor_tabs(tmp_path):
    path = tmp_path / "tabs.rrd"
    with open_recording(path, blueprint=default_blueprint(["A1", "B 2"])):
        pass
    cir = sorted(v["origin"] for v in blueprint_views(path) if v["kind"] == "BarChart")
    assert cir == ["plots/cir/A1", f"plots/cir/{entity_path('B 2')}"], cir


def test_frames_are_logged(tmp_path):
    path = tmp_path / "frames.rrd"
    _write(path, epochs=1)
    s = summarize_rrd(path)
    assert s["world"]["components"] == ["ViewCoordinates:xyz"] and s["world"]["static"], s["world"]
    scale = component_rows(path, "floorplan/truth", "Transform3D:scale")
    np.testing.assert_array_equal(scale[0], [[1.0, -1.0, 1.0]])
    assert s["floorplan/truth"]["static_rows"] == 1 and s["floorplan/truth"]["temporal_rows"] == 1, s["floorplan/truth"]


def test_entity_path_escapes_one_part():
    assert entity_path("world", "paths", "A1") == "world/paths/A1"
    assert entity_path("a/b") != "a/b" and "/" in entity_path("a/b"), entity_path("a/b")


@pytest.mark.parametrize("content", [None, b"", b"definitely not a recording" * 4])
def test_missing_or_corrupt_file_is_an_input_error(tmp_path, content):
    path = tmp_path / "bad.rrd"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(InputError, match="bad.rrd"):
        summarize_rrd(path)


def test_truncated_file_is_an_error_or_reported_incomplete(tmp_path, capsys):
    from raytrack.viz.inspect import recording_complete

    path = tmp_path / "whole.rrd"
    _write(path, epochs=5)
    cut = tmp_path / "cut.rrd"
    data = path.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    assert recording_complete(path) and not recording_complete(cut)
    # Rerun 0.41 refuses to read a file cut mid-chunk, later releases read what is whole:
    # either way `view` names the file and says what is wrong
    code = main(["view", str(cut), "--stats"])
    err = capsys.readouterr().err
    assert "cut.rrd" in err and (code == 2 or "is incomplete" in err), (code, err)


def test_view_stats_cli(tmp_path, capsys):
    path = tmp_path / "v.rrd"
    _write(path, epochs=3)
    assert main(["view", str(path), "--stats"]) == 0
    out = capsys.readouterr().out
    assert "world/truth" in out and "step 0..2" in out, out
    assert main(["view", str(path), "--stats", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["entities"]["world/truth"]["rows"] == 3, data["entities"]["world/truth"]


def test_view_missing_file_is_one_line_error(tmp_path, capsys):
    assert main(["view", str(tmp_path / "nope.rrd")]) == 2
    err = capsys.readouterr().err
    assert "nope.rrd" in err and "Traceback" not in err, err


def test_view_headless_prints_hints(tmp_path, capsys, monkeypatch):
    path = tmp_path / "h.rrd"
    _write(path, epochs=1)
    monkeypatch.setattr(view_cli, "can_display", lambda: False)
    monkeypatch.setattr(view_cli.subprocess, "call", lambda *a, **k: pytest.fail("viewer spawned without a display"))
    assert main(["view", str(path)]) == 0
    out = capsys.readouterr().out
    for hint in ("rrd verify", "rrd stats", "rrd print", "--stats", "RrdReader"):
        assert hint in out, f"{hint!r} missing from:\n{out}"


def test_view_spawns_the_viewer_when_a_display_exists(tmp_path, monkeypatch):
    path = tmp_path / "d.rrd"
    _write(path, epochs=1)
    calls = []
    monkeypatch.setattr(view_cli, "can_display", lambda: True)
    monkeypatch.setattr(view_cli, "viewer_binary", lambda: "/opt/rerun")
    monkeypatch.setattr(view_cli.subprocess, "call", lambda cmd: calls.append(cmd) or 0)
    assert main(["view", str(path)]) == 0
    assert calls == [["/opt/rerun", str(path)]], calls


def test_can_display_rules():
    assert view_cli.can_display({}, "darwin") and view_cli.can_display({}, "win32")
    assert not view_cli.can_display({}, "linux")
    assert view_cli.can_display({"DISPLAY": ":0"}, "linux") and view_cli.can_display({"WAYLAND_DISPLAY": "w"}, "linux")


def test_recording_stream_is_explicit(tmp_path):
    # Nothing may go through (or create) Rerun's global recording.
    _write(tmp_path / "g.rrd", epochs=1)
    assert rr.get_global_data_recording() is None


def test_a_recording_whose_writer_was_killed_is_reported_incomplete(tmp_path, capsys):
    import subprocess
    import sys

    from raytrack.viz.inspect import recording_complete

    cut = tmp_path / "killed.rrd"
    script = (
        "import os, sys, rerun as rr\n"
        "rec = rr.RecordingStream('t', recording_id='x'); rec.save(sys.argv[1])\n"
        "for k in range(400):\n"
        "    rec.set_time('step', sequence=k); rec.log('world/p', rr.Points3D([[k, 0, 0]]))\n"
        "rec.flush()\n"
        "os._exit(0)  # as a SIGKILL would: no disconnect, no footer\n"
    )
    subprocess.run([sys.executable, "-c", script, str(cut)], check=True)
    whole = tmp_path / "whole.rrd"
    _write(whole, epochs=3)
    assert recording_complete(whole) and not recording_complete(cut)
    assert main(["view", str(cut), "--stats", "--json"]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["complete"] is False
    assert "is incomplete" in out.err
