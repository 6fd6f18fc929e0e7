"""``raytrack simulate --measurements mpc`` and ``raytrack track --mpc``: the multipath-assisted filter from the tools."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from raytrack.cli import main

pytest.importorskip("raytrack.io")


def test_simulate_mpc_with_one_anchor_prints_a_pf_mpc_row(capsys):
    code = main(["simulate", "office", "--measurements", "mpc", "--anchors", "A1", "--seconds", "2", "--quiet",
                 "--no-rrd", "--particles", "500", "--filters", "pf,pf-mpc", "--bandwidth-hz", "1e9"])
    out = capsys.readouterr().out
    assert code == 0, out
    rows = {line.split()[0]: line.split() for line in out.splitlines()[2:] if line.strip()}
    assert set(rows) == {"pf", "pf-mpc"}, out
    assert np.isfinite(float(rows["pf-mpc"][1])), out  # an RMSE in metres
    assert out.splitlines()[0].split()[:3] == ["tracker", "RMSE", "m"]  # the table keeps its columns


def test_simulate_mpc_recording_shows_the_virtual_anchors(tmp_path, capsys):
    from raytrack.viz import summarize_rrd

    rrd = tmp_path / "mpc.rrd"
    code = main(["simulate", "office", "--measurements", "mpc", "--anchors", "A1", "--seconds", "1", "--quiet",
                 "--rrd", str(rrd), "--particles", "300", "--filters", "pf-mpc", "--bandwidth-hz", "1e9"])
    assert code == 0, capsys.readouterr().out
    s = summarize_rrd(rrd)
    assert s["world/virtual_anchors/A1"]["static_rows"] == 1, sorted(s)
    epochs = s["world/estimates/pf-mpc"]["temporal_rows"]
    assert epochs == 10  # 1 s at 10 Hz
    assert s["world/virtual_anchors/A1/visible"]["temporal_rows"] == epochs
    assert s["world/associated_paths/A1"]["temporal_rows"] == epochs


@pytest.mark.parametrize("flags, needle", [
    (["--anchors", "A9"], "--anchors: unknown anchor id(s) 'A9'"),
    (["--anchors", ""], "--anchors: give one or more anchor ids"),
    (["--anchors", "A1,,A2"], "--anchors: give one or more anchor ids"),
    (["--anchors", "A1,A1"], "--anchors: an anchor is named twice"),
    (["--filters", "pf-mpc"], "--filters: pf-mpc needs the multipath components"),
])
def test_simulate_refuses_bad_anchor_lists_naming_the_flag(flags, needle, capsys):
    code = main(["simulate", "office", "--seconds", "1", "--quiet", "--no-rrd", *flags])
    err = capsys.readouterr().err
    assert code == 2 and needle in err and "Traceback" not in err, err


@pytest.fixture(scope="module")
def office_run(tmp_path_factory):
    """Measurements and multipath components of a 2 s office walk, all anchors, as CSV files."""
    from raytrack.geometry.floorplan import floor_plan
    from raytrack.io import load_building
    from raytrack.simulation.measurements import simulate_measurements
    from raytrack.simulation.scenario import ScenarioConfig, make_truth

    building = load_building("office")
    cfg = ScenarioConfig(seconds=2.0, measurements="mpc")
    truth = make_truth(building, floor_plan(building), cfg, np.random.default_rng(0))
    meas = simulate_measurements(building, truth.time_s, truth.position_m, np.random.default_rng(1), multipath=True)
    folder = tmp_path_factory.mktemp("mpc")
    meas_csv, mpc_csv = folder / "meas.csv", folder / "mpc.csv"
    ids = meas.anchor_ids
    with open(meas_csv, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time_s", "anchor_id", "toa_s"])
        w.writerows([f"{t:.3f}", a, repr(float(meas.toa_s[k, m]))] for k, t in enumerate(meas.time_s)
                    for m, a in enumerate(ids))
    c = meas.components
    with open(mpc_csv, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time_s", "anchor_id", "delay_s", "amplitude_db", "delay_sigma_s"])
        for i in range(len(c)):
            k, m = divmod(int(c.cir_index[i]), len(ids))
            w.writerow([f"{meas.time_s[k]:.3f}", ids[m], repr(float(c.delay_s[i])),
                        f"{20 * np.log10(abs(c.amplitude[i])):.2f}", repr(float(c.delay_sigma_s[i]))])
    return meas_csv, mpc_csv, truth.position_m[:, :2]


def _track(meas, out, *extra):
    return main(["track", "--map", "office", "--measurements", str(meas), "--out", str(out), "--likelihood",
                 "floorplan", "--particles", "1000", *extra])


def test_track_with_mpc_reads_the_components_and_tracks(office_run, tmp_path, capsys):
    meas, mpc, xy = office_run
    out = tmp_path / "est.csv"
    code = _track(meas, out, "--mpc", str(mpc))
    text = capsys.readouterr()
    assert code == 0, text.err
    assert "multipath components in 20 epochs" in text.out, text.out
    with open(out, newline="") as fh:
        data = np.array([[float(v) for v in row] for row in list(csv.reader(fh))[1:]])
    err = np.linalg.norm(data[:, 1:3] - xy, axis=1)
    assert len(data) == len(xy) and np.median(err[5:]) < 0.5, f"median error {np.median(err[5:]):.2f} m"


def _bad_copy(src, dst, line: int, fix) -> None:
    rows = src.read_text().splitlines()
    i = line - 1 if line > 0 else len(rows) + line  # a line number, or from the end
    rows[i] = fix(rows[i])
    dst.write_text("\n".join(rows) + "\n")


@pytest.mark.parametrize("line, fix, needle", [
    (4, lambda r: r.replace(",A", ",Z", 1), "row 4: unknown anchor id"),
    (3, lambda r: ",".join(r.split(",")[:2] + ["soon"] + r.split(",")[3:]), "row 3"),
    (-1, lambda r: "9.999" + r[r.index(","):], "time_s 9.999 is no epoch"),
])
def test_track_refuses_a_bad_mpc_file_naming_the_row(office_run, tmp_path, capsys, line, fix, needle):
    meas, mpc, _ = office_run
    bad = tmp_path / "bad.csv"
    _bad_copy(mpc, bad, line, fix)
    code = _track(meas, tmp_path / "est.csv", "--mpc", str(bad))
    err = capsys.readouterr().err
    row = line if line > 0 else len(bad.read_text().splitlines()) + 1 + line
    assert code == 2 and needle in err and f"row {row}" in err and str(bad) in err and "Traceback" not in err, err


def test_track_mpc_needs_a_map_and_the_pf(office_run, tmp_path, capsys):
    meas, mpc, _ = office_run
    code = main(["track", "--measurements", str(meas), "--mpc", str(mpc), "--out", str(tmp_path / "e.csv")])
    err = capsys.readouterr().err
    assert code == 2 and "--mpc needs --map" in err, err
    code = _track(meas, tmp_path / "e.csv", "--mpc", str(mpc), "--filter", "ekf")
    err = capsys.readouterr().err
    assert code == 2 and "--mpc needs --filter pf" in err, err
