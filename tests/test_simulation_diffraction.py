"""Simulated measurements and traced maps with ``RadioConfig(diffraction=...)``, and ``simulate --diffraction``.

Oracle: behind the L corridor's corner the diffracted path is shorter than any reflection,
so the noise-free first-path excess delay must drop when diffraction is on; the radio's
switch decides even with tracers built without it; a traced map's cache key follows it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from raytrack.cli import main
from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.em.interactions import DIFFRACTION
from raytrack.geometry.floorplan import floor_plan
from raytrack.io import load_building
from raytrack.simulation.biasmap import traced_bias_map
from raytrack.simulation.mapcache import TracedMapSpec, cache_key
from raytrack.simulation.measurements import RadioConfig, simulate_measurements
from raytrack.tracing import Tracer, TraceConfig

# From A1: the first receiver has a reflected path without diffraction, the others nothing at all.
BEHIND_CORNER_M = np.array([[18.0, 3.5, 1.2], [18.75, 5.0, 1.2], [18.75, 9.0, 1.2], [18.0, 13.0, 1.2]])


@pytest.fixture(scope="module")
def lcorridor():
    return load_building("lcorridor")


def _measure(building, radio, tracers=None):
    a1 = [a for a in building.anchors if a.id == "A1"]
    t = np.arange(len(BEHIND_CORNER_M), dtype=np.float64)
    return simulate_measurements(building, t, BEHIND_CORNER_M, np.random.default_rng(0), radio=radio, anchors=a1,
                                 tracers=tracers)


def test_diffracted_first_arrivals_around_the_corner(lcorridor):
    off = _measure(lcorridor, RadioConfig(diffraction=False))
    on = _measure(lcorridor, RadioConfig(diffraction=True))
    assert not np.any(off.paths[0].interaction == DIFFRACTION)
    assert np.any(on.paths[0].interaction == DIFFRACTION)
    excess_off, excess_on = off.first_path_excess_delay_s[:, 0], on.first_path_excess_delay_s[:, 0]
    assert excess_off[0] - excess_on[0] > 0.1e-9, f"first path {excess_off[0]:.3e} s off, {excess_on[0]:.3e} s on"
    assert np.all(np.isnan(excess_off[1:])) and np.all(np.isfinite(excess_on[1:])), (excess_off, excess_on)
    p = on.paths[0]
    for r in range(1, len(BEHIND_CORNER_M)):  # only paths via the edge reach them
        mine = p.rx_index == r
        assert np.all(np.any(p.interaction[mine] == DIFFRACTION, axis=1))
        np.testing.assert_allclose(excess_on[r], p.delay_s[mine].min() - on.distance_m[r, 0] / SPEED_OF_LIGHT_M_S,
                                   rtol=1e-12)
    # The radio decides, also for tracers that were built without diffraction.
    plain = {"A1": Tracer(lcorridor, TraceConfig(max_order=2))}
    again = _measure(lcorridor, RadioConfig(diffraction=True), tracers=plain)
    np.testing.assert_array_equal(again.first_path_excess_delay_s, on.first_path_excess_delay_s)
    # All four are in the walls' shadow: the default radio ("shadow") finds the same first paths.
    default = _measure(lcorridor, RadioConfig())
    assert RadioConfig().diffraction == "shadow"
    np.testing.assert_array_equal(default.first_path_excess_delay_s, on.first_path_excess_delay_s)


def test_traced_map_follows_the_switch_and_its_cache_key_too(lcorridor):
    plan = floor_plan(lcorridor)
    a1 = lcorridor.anchor_positions_m()[:1]
    kw = dict(cell_m=2.0, samples_per_cell=1, anchors_m=a1, snr_db=40.0)
    off = traced_bias_map(lcorridor, plan, np.random.default_rng(1), radio=RadioConfig(diffraction=False), **kw)
    on = traced_bias_map(lcorridor, plan, np.random.default_rng(1), radio=RadioConfig(diffraction=True), **kw)
    b_off, b_on = off.bias_samples_s, on.bias_samples_s
    both = np.isfinite(b_off) & np.isfinite(b_on)
    assert both.sum() > 5
    assert np.any(b_on[both] < b_off[both] - 0.1e-9), "no cell's first arrival came earlier with diffraction"
    spec = TracedMapSpec()
    keys = {cache_key("maps/lcorridor.obj", a1, 1.2, replace(spec, radio=RadioConfig(diffraction=d)))
            for d in (False, True, "shadow")}
    assert len(keys) == 3, "a map traced with one diffraction mode would be reused with another"


def test_simulate_cli_passes_the_switch(monkeypatch, capsys):
    import raytrack.simulation.scenario as scenario

    seen = []
    real = scenario.run_scenario

    def spy(building, cfg, **kwargs):
        result = real(building, cfg, **kwargs)
        seen.append((cfg.radio.diffraction, result.measurements))
        return result

    monkeypatch.setattr(scenario, "run_scenario", spy)
    args = ["simulate", "lcorridor", "--seconds", "1", "--rate-hz", "2", "--filters", "ekf", "--no-rrd", "--quiet",
            "--max-order", "1", "--anchors", "A4"]
    assert main([*args, "--diffraction"]) == 0, capsys.readouterr().err
    assert main([*args, "--diffraction", "off"]) == 0, capsys.readouterr().err
    assert main(args) == 0, capsys.readouterr().err
    (on, m_on), (off, m_off), (default, _) = seen
    assert on is True and off is False and default == "shadow"
    assert any(np.any(p.interaction == DIFFRACTION) for p in m_on.paths)
    assert not any(np.any(p.interaction == DIFFRACTION) for p in m_off.paths)
