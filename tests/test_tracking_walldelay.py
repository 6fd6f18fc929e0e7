"""The walls' delay as a building parameter chosen online among traced hypotheses."""

from __future__ import annotations

import numpy as np
import pytest
from traced_worlds import world_toa

from raytrack.errors import InputError
from raytrack.geometry.floorplan import floor_plan
from raytrack.io import load_building
from raytrack.simulation.biasmap import traced_bias_maps
from raytrack.simulation.measurements import RadioConfig
from raytrack.tracking.models import make_measurement_model
from raytrack.tracking.motion import MotionLimits
from raytrack.tracking.noise import ToaModel
from raytrack.tracking.runner import make_tracker
from raytrack.tracking.walldelay import WallDelayMaps, WallDelayModel

HYPOTHESES = ((0.0, 0.0), (1.0, 1.0))  # a thin-wall world, the nominal slab


@pytest.fixture(scope="module")
def office():
    building = load_building("office")
    plan = floor_plan(building)
    maps = traced_bias_maps(building, plan, np.random.default_rng(4), radio=RadioConfig(), cell_m=1.0,
                            samples_per_cell=6, kernel_sigma_s=0.5e-9, hypotheses=HYPOTHESES, start=1,
                            wall_loss_db=None, through_wall_order=None)
    return building, plan, maps


def _track(building, plan, maps, toa, xy, seed=0):
    model = make_measurement_model(building.anchor_positions_m(), building.tracking_height_m, ToaModel(sigma_s=0.5e-9),
                                   likelihood="traced", traced_map=maps, robust=True)
    assert model.wall is not None and model.initial_state().wall_index == 1
    pf = make_tracker("pf", model, wall_map=plan, limits=MotionLimits(2.0, 3.0), num_particles=1500,
                      rng=np.random.default_rng(seed))
    for k in range(len(xy)):
        pf.step(0.1 * k, toa[k])
    return pf._adaptive.wall_index


def test_the_walls_delay_is_learnt_from_the_data(office):
    """A world without wall delay moves the track to that hypothesis; the nominal world keeps it nominal."""
    building, plan, maps = office
    T = 160
    # a slow walk through the room x in [7, 13], y < 5: every anchor outside it, behind a partition
    xy = np.column_stack([np.linspace(8.5, 11.5, T), 2.5 + 0.8 * np.sin(np.linspace(0, 3, T))])
    assert plan.contains(xy).all()
    thin = world_toa(building, maps.hypothesis(0), xy, np.random.default_rng(1))
    nominal = world_toa(building, maps.hypothesis(1), xy, np.random.default_rng(1))
    assert _track(building, plan, maps, thin, xy) == 0
    assert _track(building, plan, maps, nominal, xy) == 1


def test_maps_are_checked_and_delegate_to_the_start(office):
    building, plan, maps = office
    assert maps.num_hypotheses == 2 and maps.num_anchors == len(building.anchors)
    xy = np.array([[10.0, 2.5]])
    r = np.array([[0.3e-9] * maps.num_anchors])
    anchors = np.arange(maps.num_anchors)
    np.testing.assert_array_equal(maps.log_pdf(xy, r, anchors), maps.hypothesis(1).log_pdf(xy, r, anchors))
    with pytest.raises(InputError, match="hypotheses"):
        WallDelayMaps(maps=maps.maps, factors=HYPOTHESES[:1], start=0)
    with pytest.raises(InputError, match="start"):
        WallDelayMaps(maps=maps.maps, factors=HYPOTHESES, start=2)
    with pytest.raises(InputError, match="forgetting"):
        WallDelayModel(forgetting=0.0)
    with pytest.raises(InputError, match="hypotheses="):
        traced_bias_maps(building, plan, np.random.default_rng(0), wall_delay_factor=(0.0, 1.0))
