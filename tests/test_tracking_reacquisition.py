"""The lost-track prior: a filter sure of the wrong place finds the tag again from its multipath."""

from __future__ import annotations

import math

import numpy as np
import pytest
from tracking_walls import SegmentWalls

from raytrack.channel.mpc import MultipathComponents
from raytrack.constants import SPEED_OF_LIGHT_M_S as C
from raytrack.errors import InputError
from raytrack.tracking.measurement import MeasurementModel
from raytrack.tracking.mpc_likelihood import MultipathLikelihood
from raytrack.tracking.multipath import MultipathEpoch
from raytrack.tracking.noise import ToaModel
from raytrack.tracking.particle import ParticleFilter, ParticleFilterConfig
from raytrack.tracking.reacquisition import ReacquiringFilter, ReacquisitionConfig, lost_share
from raytrack.tracking.virtual_anchors import reflectors, virtual_anchors

SIGMA_S = 0.1e-9
LX, LY = 6.0, 4.0
ROOM = np.array([[[0, 0], [0, LY]], [[LX, 0], [LX, LY]], [[0, 0], [LX, 0]], [[0, LY], [LX, LY]]], dtype=float)
BOUNDS = np.array([[0.0, 0.0], [LX, LY]])
ANCHOR = np.array([[1.0, 1.0, 1.2]])
TRUTH, WRONG = np.array([4.2, 2.7]), np.array([1.5, 3.2])


def filter_(rng: np.random.Generator) -> ParticleFilter:
    refl = reflectors(ROOM, np.arange(4))
    term = MultipathLikelihood(virtual_anchors(refl, ANCHOR), refl, SegmentWalls(ROOM, BOUNDS), sigma_s=SIGMA_S,
                               map_sigma_s=0.0, first_path="explained")
    model = MeasurementModel(ANCHOR, 1.2, ToaModel(sigma_s=SIGMA_S))
    cfg = ParticleFilterConfig(num_particles=2000, bounds_xy=tuple(map(tuple, BOUNDS)))
    pf = ParticleFilter(model, cfg, rng, wall_map=SegmentWalls(ROOM, BOUNDS), multipath=term)
    # sure of the wrong place, still: a lost track the motion model cannot bring back in time
    cloud = np.hstack([WRONG + 0.1 * rng.standard_normal((2000, 2)), np.zeros((2000, 2))])
    pf.initialise(np.clip(cloud, 0.05, [LX - 0.05, LY - 0.05, 0, 0]), 0.0)
    return pf


def measured(rng: np.random.Generator) -> tuple[np.ndarray, MultipathEpoch]:
    images = np.array([[-1.0, 1.0], [2 * LX - 1.0, 1.0], [1.0, -1.0], [1.0, 2 * LY - 1.0]])
    true = np.linalg.norm(np.vstack([ANCHOR[:, :2], images]) - TRUTH, axis=1) / C
    z = np.sort(true + SIGMA_S * rng.standard_normal(len(true)))
    comp = MultipathComponents(np.zeros(len(z), np.int64), z, np.ones(len(z), complex), np.full(len(z), SIGMA_S),
                               np.full(len(z), np.nan), 1)
    return np.array([true[0]]), MultipathEpoch(comp, np.array([0]), "kept")


def mass_near(pf: ParticleFilter, xy: np.ndarray, radius_m: float = 0.3) -> float:
    return float(pf.weights[np.linalg.norm(pf.particles[:, :2] - xy, axis=1) < radius_m].sum())


def test_a_lost_track_is_found_again(rng):
    plain = filter_(np.random.default_rng(1))
    armed = ReacquiringFilter(filter_(np.random.default_rng(1)), ReacquisitionConfig(lost_probability=1e-3),
                              np.random.default_rng(2))
    for k in range(10):
        toa, e = measured(rng)
        t = 0.1 * (k + 1)
        plain.step(t, toa, components=e)
        armed.step(t, toa, components=e)
    found, stuck = mass_near(armed.pf, TRUTH), mass_near(plain, TRUTH)
    assert found > 0.8, f"with the lost-track prior: posterior mass within 0.3 m of the tag {found:.3f}"
    assert stuck < 0.2, f"without it: posterior mass within 0.3 m of the tag {stuck:.3f}"


def test_a_held_track_gives_the_new_particles_almost_nothing(rng):
    pf = filter_(np.random.default_rng(1))
    cloud = np.hstack([TRUTH + 0.05 * rng.standard_normal((2000, 2)), np.zeros((2000, 2))])
    pf.initialise(cloud, 0.0)
    armed = ReacquiringFilter(pf, ReacquisitionConfig(lost_probability=1e-3), np.random.default_rng(2))
    for k in range(3):
        toa, e = measured(rng)
        armed.step(0.1 * (k + 1), toa, components=e)
        assert armed.last_lost_share < 1e-2, f"epoch {k}: lost-track share {armed.last_lost_share:.3g}"
    assert mass_near(pf, TRUTH) > 0.95


def test_lost_share_is_eq_2():
    np.testing.assert_allclose(lost_share(math.log(2.0), math.log(3.0), 0.1), 0.1 * 3 / (0.9 * 2 + 0.1 * 3))
    assert lost_share(-np.inf, 0.0, 0.1) == 1.0 and lost_share(0.0, -np.inf, 0.1) == 0.0
    assert 0.0 < lost_share(-2000.0, 0.0, 1e-3) <= 1.0 and lost_share(0.0, -2000.0, 1e-3) < 1e-300
    with pytest.raises(InputError, match="lost_probability"):
        ReacquisitionConfig(lost_probability=0.0)
    with pytest.raises(InputError, match="rng"):
        ReacquiringFilter(filter_(np.random.default_rng(0)))
