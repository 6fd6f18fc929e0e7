"""Tracking logs read back: one row per epoch, particle counts, ellipses, weights, scalars."""

from __future__ import annotations

import numpy as np
import pytest

from raytrack.errors import InputError
from raytrack.viz import (
    blueprint_time_ranges,
    component_rows,
    default_blueprint,
    ellipse_xy,
    log_estimate,
    log_estimate_style,
    log_particles,
    log_scalars,
    log_trail_segment,
    log_truth,
    log_truth_style,
    normalized_weights,
    open_recording,
    send_series,
    set_epoch,
    summarize_rrd,
)
from raytrack.viz.tracking import CHI2_95_2DOF, WEIGHT_RADIUS_M, weight_style

EPOCHS = 5
N = 200
DT_S = 0.1


@pytest.fixture
def run(tmp_path, rng):
    """A 5-epoch recording of truth, a PF (N particles), its estimate and scalars."""
    path = tmp_path / "track.rrd"
    truth = np.column_stack([np.linspace(1, 5, EPOCHS), np.full(EPOCHS, 2.0), np.full(EPOCHS, 1.2)])
    clouds, weights = [], []
    with open_recording(path) as rec:
        for k in range(EPOCHS):
            set_epoch(rec, k, DT_S * k)
            log_truth(rec, truth[k])
            xy = truth[k, :2] + 0.3 * rng.standard_normal((N, 2))
            lw = rng.normal(size=N)
            clouds.append(xy)
            weights.append(lw)
            log_particles(rec, "pf", xy, lw, height_m=1.2)
            log_estimate(rec, "pf", truth[k] + 0.1, np.diag([0.04, 0.01]), truth[: k + 1] + 0.1)
            log_scalars(rec, {"error/pf": 0.1 * k, "ess/pf": N / 2, "nees/pf": np.nan})
    return path, truth, clouds, weights


def test_one_row_per_epoch(run):
    path, *_ = run
    s = summarize_rrd(path)
    for entity in ("world/truth", "world/particles/pf", "world/estimates/pf", "world/estimates/pf/trail",
                   "world/estimates/pf/ellipse", "floorplan/estimates/pf", "floorplan/estimates/pf/ellipse",
                   "plots/error/pf", "plots/ess/pf"):
        e = s[entity]
        assert e["temporal_rows"] == EPOCHS, f"{entity}: {e['temporal_rows']} rows for {EPOCHS} epochs"
        assert e["timelines"] == ["step", "time"], f"{entity}: {e['timelines']}"
        assert e["ranges"]["step"] == [0, EPOCHS - 1], e["ranges"]
        np.testing.assert_allclose(e["ranges"]["time"], [0.0, DT_S * (EPOCHS - 1)], atol=1e-9)
    assert s["floorplan/truth"]["temporal_rows"] == EPOCHS
    assert "plots/nees/pf" not in s, "NaN scalars are skipped, not logged"


def test_particle_counts_and_positions(run):
    path, truth, clouds, weights = run
    e = summarize_rrd(path)["world/particles/pf"]
    assert e["instances"] == EPOCHS * N and e["min_instances"] == e["max_instances"] == N, e
    rows = component_rows(path, "world/particles/pf", "Points3D:positions")
    assert len(rows) == EPOCHS
    for k, xyz in enumerate(rows):
        np.testing.assert_allclose(xyz[:, :2], clouds[k], atol=1e-5, err_msg=f"epoch {k}")
        np.testing.assert_allclose(xyz[:, 2], 1.2, atol=1e-6)
    radii = component_rows(path, "world/particles/pf", "Points3D:radii")
    for k, r in enumerate(radii):  # the heaviest particle is the largest
        assert int(np.argmax(r)) == int(np.argmax(weights[k])), f"epoch {k}"


def test_trail_grows_and_ellipse_is_the_95_percent_contour(run):
    path, truth, *_ = run
    trails = component_rows(path, "world/estimates/pf/trail", "LineStrips3D:strips")
    assert [len(t[0]) for t in trails] == list(range(1, EPOCHS + 1))
    np.testing.assert_allclose(trails[-1][0], truth + 0.1, atol=1e-5)
    ring = component_rows(path, "world/estimates/pf/ellipse", "LineStrips3D:strips")[-1][0].astype(np.float64)
    d = ring[:, :2] - (truth[-1, :2] + 0.1)
    maha = d[:, 0] ** 2 / 0.04 + d[:, 1] ** 2 / 0.01
    np.testing.assert_allclose(maha, CHI2_95_2DOF, rtol=1e-4, err_msg="ellipse points off the χ² = 5.991 contour")
    np.testing.assert_allclose(ring[:, 2], truth[-1, 2] + 0.1, atol=1e-6)


def test_styles_once_and_the_trail_as_one_segment_per_epoch(tmp_path):
    """Static styles are stored once; each epoch adds positions only and one trail segment,
    which the blueprint shows over a window of the last ``trail_steps`` epochs."""
    path = tmp_path / "styled.rrd"
    track = np.column_stack([np.linspace(1, 5, EPOCHS), np.linspace(2, 3, EPOCHS), np.full(EPOCHS, 1.2)])
    track[2] = np.nan  # an epoch without an estimate leaves a gap in the trail
    with open_recording(path, blueprint=default_blueprint(trails=["pf"], trail_steps=7)) as rec:
        log_truth_style(rec)
        log_estimate_style(rec, "pf")
        for k in range(EPOCHS):
            set_epoch(rec, k, DT_S * k)
            log_truth(rec, track[1] if k == 2 else track[k], styled=False)
            if np.isfinite(track[k]).all():
                log_estimate(rec, "pf", track[k], np.diag([0.04, 0.01]), styled=False)
            if k > 0:
                log_trail_segment(rec, "pf", track[k - 1], track[k])
    s = summarize_rrd(path)
    for entity, kind in (("world/estimates/pf", "Points3D"), ("floorplan/estimates/pf", "Points2D"),
                         ("world/estimates/pf/trail", "LineStrips3D"), ("world/estimates/pf/ellipse", "LineStrips3D"),
                         ("world/truth", "Points3D")):
        colors = component_rows(path, entity, f"{kind}:colors")
        assert len(colors) == 1 and s[entity]["static_rows"] == 1, f"{entity}: style logged {len(colors)} times"
    assert component_rows(path, "world/estimates/pf", "Points3D:labels") == [["pf"]]
    assert len(component_rows(path, "world/estimates/pf", "Points3D:positions")) == EPOCHS - 1
    segments = component_rows(path, "world/estimates/pf/trail", "LineStrips3D:strips")
    good = [k for k in range(1, EPOCHS) if np.isfinite(track[k - 1]).all() and np.isfinite(track[k]).all()]
    assert len(segments) == len(good) == EPOCHS - 3
    for seg, k in zip(segments, good):
        np.testing.assert_allclose(seg[0], track[k - 1:k + 1], atol=1e-5)
    windows = blueprint_time_ranges(path)
    assert windows == {"world/estimates/pf/trail": [("step", -7, 0)], "floorplan/estimates/pf/trail": [("step", -7, 0)]}
    with pytest.raises(InputError, match="trail_steps"):
        default_blueprint(trails=["pf"], trail_steps=0)
    with pytest.raises(InputError, match="3 numbers"):
        log_trail_segment(None, "pf", [0, 0], [1, 1, 1])


def test_ellipse_rotated_covariance(rng):
    a = rng.standard_normal((2, 2))
    cov = a @ a.T + 0.1 * np.eye(2)
    ring = ellipse_xy([1.0, -2.0], cov)
    d = ring - [1.0, -2.0]
    maha = np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d)
    np.testing.assert_allclose(maha, CHI2_95_2DOF, rtol=1e-9)
    np.testing.assert_allclose(ring[0], ring[-1], atol=1e-12, err_msg="outline must be closed")
    # Shoelace area of the polygon → π √det(χ² Σ) as the outline is refined.
    x, y = ring[:, 0], ring[:, 1]
    area = 0.5 * abs(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1]))
    np.testing.assert_allclose(area, np.pi * CHI2_95_2DOF * np.sqrt(np.linalg.det(cov)), rtol=5e-3)


def test_ellipse_degenerate_and_bad_covariance():
    ring = ellipse_xy([0.0, 0.0], np.zeros((2, 2)))
    np.testing.assert_array_equal(ring, 0.0)  # a point, not NaN
    ring = ellipse_xy([0.0, 0.0], np.array([[1.0, 0.0], [0.0, -1e-18]]))  # rounding below zero
    assert np.all(np.isfinite(ring))
    with pytest.raises(InputError, match="symmetric"):
        ellipse_xy([0, 0], np.array([[1.0, 0.5], [0.0, 1.0]]))
    with pytest.raises(InputError, match="finite"):
        ellipse_xy([0, 0], np.full((2, 2), np.nan))


def test_normalized_weights():
    lw = np.array([0.0, np.log(3.0), -np.inf])
    np.testing.assert_allclose(normalized_weights(lw), [0.25, 0.75, 0.0], rtol=1e-12)
    np.testing.assert_allclose(normalized_weights(lw + 1e4), [0.25, 0.75, 0.0], rtol=1e-12)  # no overflow
    np.testing.assert_allclose(normalized_weights(lw - 1e4), [0.25, 0.75, 0.0], rtol=1e-12)  # no underflow
    w = normalized_weights(np.full(4, -np.inf))
    np.testing.assert_array_equal(w, 0.25)  # all ruled out: uniform, not NaN
    np.testing.assert_array_equal(normalized_weights([np.nan, 0.0]), [0.0, 1.0])
    np.testing.assert_array_equal(normalized_weights([np.inf, 0.0, np.inf]), [0.5, 0.0, 0.5])
    assert normalized_weights(np.zeros(0)).shape == (0,)


def test_weight_style_limits():
    colors, radii = weight_style(np.array([0.0, 0.25, 0.75]))
    assert colors.shape == (3, 4) and colors.dtype == np.uint8
    np.testing.assert_allclose(radii[[0, 2]], WEIGHT_RADIUS_M, rtol=1e-6)
    assert radii[0] < radii[1] < radii[2]


def test_particles_all_ruled_out_log_finite(tmp_path):
    path = tmp_path / "dead.rrd"
    with open_recording(path) as rec:
        set_epoch(rec, 0, 0.0)
        log_particles(rec, "pf", np.zeros((10, 2)), np.full(10, -np.inf), height_m=1.0, floorplan=True)
        set_epoch(rec, 1, 0.1)
        log_particles(rec, "pf", np.zeros((0, 2)), np.zeros(0), height_m=1.0)
    radii = component_rows(path, "world/particles/pf", "Points3D:radii")
    assert np.all(np.isfinite(radii[0])) and len(radii[0]) == 10, radii[0]
    assert summarize_rrd(path)["floorplan/particles/pf"]["instances"] == 10
    assert len(component_rows(path, "world/particles/pf", "Points3D:positions")[1]) == 0
    with pytest.raises(InputError, match="positions_xy"):
        log_particles(rec, "pf", np.zeros((3, 2)), np.zeros(4), height_m=1.0)


def test_scalars_values(run):
    path, *_ = run
    values = np.concatenate(component_rows(path, "plots/error/pf", "Scalars:scalars"))
    np.testing.assert_allclose(values, 0.1 * np.arange(EPOCHS), atol=1e-12)


def test_send_series_columnar(tmp_path):
    path = tmp_path / "series.rrd"
    t = np.array([0.0, 0.1, 0.25, 0.5])
    v = np.array([1.0, 4.0, 2.0, 3.0])
    with open_recording(path) as rec:
        send_series(rec, "plots/error/ls", t, v)
    e = summarize_rrd(path)["plots/error/ls"]
    assert e["rows"] == 4 and e["timelines"] == ["time"], e
    np.testing.assert_allclose(e["ranges"]["time"], [0.0, 0.5], atol=1e-9)
    np.testing.assert_allclose(np.concatenate(component_rows(path, "plots/error/ls", "Scalars:scalars")), v)
    with pytest.raises(InputError, match="as long as values"):
        send_series(rec, "plots/x", t, v[:2])


def test_bad_positions_and_times():
    with pytest.raises(InputError, match="truth"):
        log_truth(None, [np.nan, 0, 0])
    with pytest.raises(InputError, match="time_s"):
        set_epoch(None, 3, np.inf)


def test_scenario_recording_clears_a_cir_when_the_link_loses_its_paths(tmp_path):
    """office, 4 s: anchor A6's link loses every path mid-walk; its chart must go, not stay stale."""
    from raytrack.io import load_building
    from raytrack.simulation.scenario import ScenarioConfig, run_scenario
    from raytrack.viz.scenario import record_scenario

    result = run_scenario(load_building("office"), ScenarioConfig(seconds=4.0, filters=("ekf",)))
    meas = result.measurements
    m = list(meas.anchor_ids).index("A6")
    has_paths = np.bincount(meas.paths[m].rx_index, minlength=meas.num_epochs) > 0
    assert has_paths[0] and not has_paths.all(), "the walk no longer makes A6 lose its paths: pick another link"
    path = tmp_path / "office.rrd"
    with open_recording(path) as rec:
        record_scenario(rec, result)
    bars = component_rows(path, "plots/cir/A6", "BarChart:values")
    clears = component_rows(path, "plots/cir/A6", "Clear:is_recursive")
    assert (len(bars), len(clears)) == (int(has_paths.sum()), int((~has_paths).sum())), (len(bars), len(clears))
    s = summarize_rrd(path)
    assert s["plots/error/ekf"]["temporal_rows"] == meas.num_epochs  # one column, every epoch
    assert s["world/estimates/ekf"]["static_rows"] == 1 and s["world/truth"]["static_rows"] == 1  # styles once
    assert s["world/estimates/ekf/trail"]["temporal_rows"] == meas.num_epochs - 1  # one segment per epoch
    assert s["world/estimates/ekf/trail"]["max_instances"] == 1
    assert s["plots/error/ekf"]["timelines"] == ["step", "time"]
