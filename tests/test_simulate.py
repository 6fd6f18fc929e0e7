"""End-to-end simulation: ground truth, traced measurements, trackers, recording, report."""

from __future__ import annotations

import json

import numpy as np
import pytest

from raytrack.channel.toa import causality_margin_s
from raytrack.cli import main
from raytrack.constants import SPEED_OF_LIGHT_M_S as C
from raytrack.errors import InputError
from raytrack.io import load_building
from raytrack.simulation.scenario import ScenarioConfig, run_scenario
from raytrack.simulation.trajectory import check_trajectory
from raytrack.viz import summarize_rrd

EPOCHS = 15  # 3 s at 5 Hz
PARTICLES = 300


@pytest.fixture(scope="module")
def office_run():
    building = load_building("office")
    cfg = ScenarioConfig(seconds=3.0, rate_hz=5.0, filters=("pf", "ekf"), particles=PARTICLES, seed=4)
    return run_scenario(building, cfg, keep_particles=True)


def test_truth_is_physical(office_run):
    r = office_run
    assert len(r.truth) == EPOCHS
    check_trajectory(r.truth, r.floor_plan, v_max_m_s=r.config.limits.v_max_m_s)  # raises if not
    assert r.truth.max_acceleration_m_s2() <= r.config.limits.a_max_m_s2 + 1e-9


def test_measured_toa_respects_the_speed_of_light(office_run):
    m = office_run.measurements
    ok = np.isfinite(m.toa_s)
    assert ok.mean() > 0.5, "most links should be detected in the office"
    margin = causality_margin_s(office_run.config.radio.bandwidth_hz)
    early = m.toa_s[ok] - m.distance_m[ok] / C
    assert early.min() >= -margin, f"TOA {early.min() * 1e9:.2f} ns before d/c (margin {margin * 1e9:.2f} ns)"
    # Where the link is blocked, the first arrival is late: a positive NLOS bias on average.
    nlos = ok & ~m.los
    if nlos.any():
        assert np.mean(m.nlos_bias_s[nlos]) > 0


def test_trackers_and_metrics(office_run):
    rows = {row["tracker"]: row for row in office_run.table()}
    assert set(rows) == {"pf", "ekf"}
    for row in rows.values():
        assert np.isfinite(row["rmse_m"]) and row["rmse_m"] < 2.0
    assert rows["pf"]["wall_crossings"] == 0
    pf = office_run.runs["pf"]
    assert pf.particles_xy.shape == (EPOCHS, PARTICLES, 2)


def test_same_seed_same_result():
    building = load_building("shoebox")
    cfg = ScenarioConfig(seconds=2.0, rate_hz=5.0, filters=("pf", "ekf"), particles=200, seed=11)
    a, b = run_scenario(building, cfg), run_scenario(building, cfg)
    np.testing.assert_array_equal(a.measurements.toa_s, b.measurements.toa_s)
    for name in cfg.filters:
        np.testing.assert_array_equal(a.runs[name].result.states, b.runs[name].result.states)


def test_unknown_filter_and_trajectory_are_errors():
    with pytest.raises(InputError, match="unknown filter"):
        ScenarioConfig(filters=("pf", "magic"))
    with pytest.raises(InputError, match="unknown trajectory"):
        run_scenario(load_building("shoebox"), ScenarioConfig(trajectory="moonwalk", seconds=1.0))


def test_cli_writes_a_complete_recording_and_report(tmp_path, capsys):
    rrd = tmp_path / "run.rrd"
    report = tmp_path / "report"
    code = main(["simulate", "shoebox", "--seconds", "3", "--rate-hz", "5", "--particles", str(PARTICLES),
                 "--filters", "pf,ekf", "--rrd", str(rrd), "--report", str(report), "--quiet"])
    assert code == 0
    out = capsys.readouterr().out
    assert "RMSE" in out and "pf" in out and "ekf" in out
    assert rrd.is_file() and not (tmp_path / "run.rrd.partial").exists()
    stats = summarize_rrd(rrd)
    building = load_building("shoebox")
    anchors = [a.id for a in building.anchors]
    expected = ["world/anchors", "world/truth", "world/estimates/pf", "world/estimates/pf/ellipse",
                "world/estimates/ekf", "world/particles/pf", "plots/error/pf", "plots/error/ekf", "plots/ess/pf",
                "floorplan/walls"] + [f"world/paths/{a}" for a in anchors] + [f"plots/cir/{a}" for a in anchors]
    missing = [e for e in expected if e not in stats]
    assert not missing, f"missing entities {missing}; have {sorted(stats)}"
    assert any(e.startswith("world/building/") for e in stats)
    assert stats["world/truth"]["temporal_rows"] == EPOCHS and "step" in stats["world/truth"]["timelines"]
    assert stats["world/particles/pf"]["min_instances"] == stats["world/particles/pf"]["max_instances"] == PARTICLES
    assert stats["world/particles/pf"]["rows"] == EPOCHS
    for name in ("trajectories.png", "error_time.png", "error_cdf.png", "metrics.md", "metrics.json"):
        assert (report / name).is_file(), name
    doc = json.loads((report / "metrics.json").read_text())
    assert [r["tracker"] for r in doc["metrics"]] == ["pf", "ekf"]
    assert (report / "trajectories.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("kind", ["random-walk", "circle"])
def test_other_trajectories_stay_physical(kind):
    from raytrack.geometry.floorplan import floor_plan
    from raytrack.simulation.scenario import make_truth

    building = load_building("lcorridor" if kind == "random-walk" else "mall")
    plan = floor_plan(building)
    cfg = ScenarioConfig(trajectory=kind, seconds=6.0)
    truth = make_truth(building, plan, cfg, np.random.default_rng(3))
    check_trajectory(truth, plan, v_max_m_s=cfg.limits.v_max_m_s)
    assert truth.max_acceleration_m_s2() <= cfg.limits.a_max_m_s2 + 1e-9


def test_cli_records_by_default_and_not_with_no_rrd(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = ["simulate", "shoebox", "--seconds", "1", "--rate-hz", "5", "--filters", "ekf", "--quiet"]
    assert main(args + ["--no-rrd"]) == 0
    assert list(tmp_path.iterdir()) == []
    assert main(args) == 0
    assert [p.name for p in tmp_path.iterdir()] == ["shoebox.rrd"]
    assert summarize_rrd(tmp_path / "shoebox.rrd")["world/truth"]["temporal_rows"] == 5


def test_progress_outside_a_terminal_is_periodic_lines():
    import io

    from raytrack.progress import LineProgress, progress

    buf = io.StringIO()  # not a terminal
    bar = progress(10, "dataset", "episode", initial=2, file=buf)
    assert isinstance(bar, LineProgress)
    bar._interval = 0.0  # report every update
    bar.set_postfix_str("office")
    bar.update(3)
    bar.close()
    lines = buf.getvalue().splitlines()
    assert lines[0].startswith("dataset: 5/10 episodes, ") and "ETA" in lines[0] and lines[0].endswith("(office)")
    assert len(lines) == 2, lines  # close() reports where an unfinished run stopped
    pct = LineProgress(100, "simulate office", "%", file=buf, interval_s=1e9)
    buf.truncate(0), buf.seek(0)
    pct.update(40)
    assert buf.getvalue() == ""  # within the interval: quiet
    pct.update(60)
    assert buf.getvalue().startswith("simulate office: 100 %, ")  # the end is always reported
