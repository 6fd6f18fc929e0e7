"""``diffraction="shadow"``: edge diffraction only to the receivers in a wall's shadow."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from raytrack.cli.arguments import add_diffraction
from raytrack.em.interactions import DIFFRACTION
from raytrack.errors import InputError
from raytrack.geometry.floorplan import floor_plan
from raytrack.io import load_building
from raytrack.simulation.measurements import RadioConfig
from raytrack.tracing import Tracer, TraceConfig
from raytrack.tracing import diffraction as D


@pytest.fixture(scope="module")
def lcorridor():
    building = load_building("lcorridor")
    plan = floor_plan(building)
    rng = np.random.default_rng(3)
    lo, hi = np.array(plan.free_space.bounds[:2]), np.array(plan.free_space.bounds[2:])
    xy = rng.uniform(lo, hi, (1500, 2))
    xy = xy[plan.contains(xy) & (plan.distance_to_wall(xy) > 0.05)][:150]
    rx = np.column_stack([xy, np.full(len(xy), building.tracking_height_m)])
    tracer = Tracer(building, TraceConfig())
    return tracer, building.anchor_positions_m()[0], rx


def _diffracted(paths):
    return paths.select(np.any(paths.interaction == DIFFRACTION, axis=1))


def _keys(paths, receivers):
    """Per path of ``receivers``: (receiver, order, delay to 1e-12 s) — the path's identity here."""
    keep = paths.select(np.isin(paths.rx_index, receivers))
    return sorted(zip(keep.rx_index.tolist(), keep.order.tolist(), np.round(keep.delay_s, 12).tolist()))


def test_shadowed_receivers_are_those_the_direct_path_loses_to_walls(lcorridor):
    tracer, tx, rx = lcorridor
    specular = tracer.trace(tx, rx)
    los = np.zeros(len(rx), dtype=bool)
    los[specular.rx_index[specular.los]] = True
    shadow = D.shadowed_receivers(specular, 10.0)
    assert not np.any(los[shadow])  # in sight: never in shadow
    assert 0 < len(shadow) < len(rx)
    # every wall takes a dB or more: at 0.5 dB every receiver out of sight is in shadow
    assert set(D.shadowed_receivers(specular, 0.5)) == set(np.flatnonzero(~los))
    # no direct path at all (walls opaque): in shadow whatever the threshold
    opaque = tracer.trace(tx, rx, transmission="none")
    assert set(D.shadowed_receivers(opaque, 1e9)) == set(np.flatnonzero(~los))


def test_shadow_traces_a_subset_of_every_wedges_paths_and_the_first_order_ones_whole(lcorridor):
    tracer, tx, rx = lcorridor
    on = _diffracted(tracer.trace(tx, rx, diffraction=True))
    shadow = _diffracted(tracer.trace(tx, rx, diffraction="shadow"))
    inside = D.shadowed_receivers(tracer.trace(tx, rx), 10.0)
    assert set(np.unique(shadow.rx_index)) <= set(inside)
    got, full = _keys(shadow, inside), _keys(on, inside)
    assert set(got) <= set(full) and len(got) > 0
    first = [k for k in full if k[1] == 1]
    assert [k for k in got if k[1] == 1] == first  # first order: all of them in shadow
    assert any(k[1] == 2 for k in got)  # and reflection–diffraction where the first order is strong


def test_with_no_strength_test_shadow_is_every_wedges_paths_in_shadow(lcorridor, monkeypatch):
    tracer, tx, rx = lcorridor
    monkeypatch.setattr(D, "EDGE_REFLECTION_WITHIN_DB", np.inf)
    on = _diffracted(tracer.trace(tx, rx, diffraction=True))
    shadow = _diffracted(tracer.trace(tx, rx, diffraction="shadow"))
    inside = D.shadowed_receivers(tracer.trace(tx, rx), 10.0)
    assert _keys(shadow, inside) == _keys(on, inside)
    assert _keys(shadow, np.setdiff1d(np.arange(len(rx)), inside)) == []


def test_the_strength_test_drops_reflection_diffraction_paths_of_weak_edges(lcorridor, monkeypatch):
    tracer, tx, rx = lcorridor
    monkeypatch.setattr(D, "EDGE_REFLECTION_WITHIN_DB", -300.0)  # no first-order field is that strong
    shadow = _diffracted(tracer.trace(tx, rx, diffraction="shadow"))
    lit_by_some_path = np.unique(tracer.trace(tx, rx).rx_index)  # a receiver no specular path reaches is its own case
    assert len(shadow) and np.all(shadow.order[np.isin(shadow.rx_index, lit_by_some_path)] == 1)


@pytest.mark.parametrize("bad", ["yes", 1.5, None])
def test_a_diffraction_mode_other_than_on_off_shadow_is_refused(bad):
    with pytest.raises(InputError, match="diffraction"):
        TraceConfig(diffraction=bad)
    with pytest.raises(InputError, match="diffraction"):
        RadioConfig(diffraction=bad)


@pytest.mark.parametrize("bad", [-1.0, float("nan"), True])
def test_a_shadow_threshold_that_is_no_loss_is_refused(bad):
    with pytest.raises(InputError, match="diffraction_shadow_db"):
        TraceConfig(diffraction="shadow", diffraction_shadow_db=bad)


def test_the_flag_takes_on_shadow_off_and_bare_means_on():
    p = argparse.ArgumentParser()
    add_diffraction(p)
    assert p.parse_args([]).diffraction is False
    assert p.parse_args(["--diffraction"]).diffraction is True
    assert p.parse_args(["--diffraction", "shadow"]).diffraction == "shadow"
    assert p.parse_args(["--diffraction", "off"]).diffraction is False
    with pytest.raises(SystemExit):
        p.parse_args(["--diffraction", "sometimes"])
