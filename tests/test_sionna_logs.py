"""The other simulator's logs (``benchmarks/data/sionna``) agree with raytrack's geometry where they must.

The benchmark trusts these files as "a world traced by someone else"; these checks make sure
they describe the bundled maps' walks and anchors, and that the receiver applied to them sees
what physics says: line-of-sight links arrive at |p − a|/c, nothing arrives earlier, and a
detected TOA is never earlier than that by more than the detector's noise allows.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.geometry.floorplan import floor_plan
from raytrack.io import load_building
from raytrack.simulation.measurements import RadioConfig
from raytrack.simulation.scenario import ScenarioConfig, make_truth
from raytrack.tracing import TraceConfig, Tracer

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
MAPS = ("office", "lcorridor", "shoebox")


def _bench():
    sys.path.insert(0, str(BENCH))
    spec = importlib.util.spec_from_file_location("bench_sionna_logs", BENCH / "bench_sionna_logs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("name", MAPS)
def test_log_is_the_maps_walk_and_anchors(name):
    bench = _bench()
    log = bench.load_log(name, seconds=3.0)
    building = load_building(name)
    assert [str(a) for a in log["anchor_ids"]] == [a.id for a in building.anchors]
    np.testing.assert_allclose(log["anchors_m"], building.anchor_positions_m(), atol=1e-12)
    cfg = ScenarioConfig(seconds=float(bench.load_log(name)["time_s"][-1] + 0.1), rate_hz=10.0, seed=0)
    truth = make_truth(building, floor_plan(building), cfg, np.random.default_rng(0))
    T = len(log["time_s"])
    np.testing.assert_allclose(log["position_m"], truth.position_m[:T], atol=1e-9)
    assert log["header"]["versions"]["sionna-rt"].startswith("2.2")


@pytest.mark.parametrize("name", MAPS)
def test_line_of_sight_delays_and_causality(name):
    """Sionna's LOS paths are at |p − a|/c (float32), none earlier; raytrack finds the same LOS links."""
    bench = _bench()
    log = bench.load_log(name, seconds=3.0)
    building = load_building(name)
    T, M = len(log["time_s"]), len(log["anchor_ids"])
    tracer_los = np.zeros((T, M), dtype=bool)
    for m, a in enumerate(building.anchors):
        paths = Tracer(building, TraceConfig(max_order=0, transmission="none")).trace(a.position_m, log["position_m"])
        tracer_los[paths.rx_index[paths.los], m] = True
        p = bench.sionna_paths(log, m, building.frequency_hz)
        d = np.linalg.norm(log["position_m"] - a.position_m, axis=1) / SPEED_OF_LIGHT_M_S
        assert np.all(p.delay_s >= d[p.rx_index] * (1 - 2e-6)), "a Sionna path earlier than light"
        los = p.rx_index[p.los]
        np.testing.assert_allclose(p.delay_s[p.los], d[los], rtol=2e-6)
        sionna_los = np.zeros(T, dtype=bool)
        sionna_los[los] = True
        np.testing.assert_array_equal(sionna_los, tracer_los[:, m], err_msg=f"{name} anchor {a.id}: LOS links differ")
    assert tracer_los.any()


def test_receiver_on_sionna_paths_is_causal_and_finds_los(rng):
    """The benchmark's receiver: LOS links detected on their direct path, nothing far earlier than light."""
    bench = _bench()
    log = bench.load_log("office", seconds=3.0)
    radio = RadioConfig()
    toa = bench.receive(log, radio, 6.5e9, rng)
    d = np.linalg.norm(log["position_m"][:, None, :] - log["anchors_m"][None], axis=2) / SPEED_OF_LIGHT_M_S
    residual = toa - d
    found = np.isfinite(residual)
    assert found.mean() > 0.5
    assert np.all(residual[found] > -1e-9), f"earliest residual {np.nanmin(residual):.3g} s"
    los = np.zeros_like(found)
    for m in range(len(log["anchor_ids"])):
        p = bench.sionna_paths(log, m, 6.5e9)
        los[p.rx_index[p.los], m] = True
    assert los.any()
    los_residual = np.abs(residual[los & found])
    # a floor or ceiling reflection within a pulse length can pull one detection late; most sit on the direct path
    assert np.median(los_residual) < 0.2e-9 and np.mean(los_residual < 0.5e-9) > 0.8, (
        f"LOS residuals: median {np.median(los_residual):.3g} s, share < 0.5 ns {np.mean(los_residual < 0.5e-9):.2f}")
