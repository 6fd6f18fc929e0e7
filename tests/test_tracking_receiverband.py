"""The receiver's bandwidth as a discrete state of each particle, weighed against traced maps of several bandwidths."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import logsumexp
from traced_worlds import world_toa

from raytrack.channel.mpc import MultipathComponents
from raytrack.errors import InputError
from raytrack.geometry.floorplan import floor_plan
from raytrack.io import load_building
from raytrack.simulation.biasmap import traced_band_maps
from raytrack.simulation.measurements import RadioConfig
from raytrack.simulation.mpcfilter import make_mpc_filter
from raytrack.tracking.constraints import ConstraintSet
from raytrack.tracking.models import make_measurement_model
from raytrack.tracking.motion import MotionLimits
from raytrack.tracking.mpc_likelihood import MultipathLikelihood
from raytrack.tracking.multipath import MultipathEpoch
from raytrack.tracking.noise import ToaModel
from raytrack.tracking.receiverband import BandMaps, BandMixedMultipath, BandwidthModel, band_share
from raytrack.tracking.reflection_term import at_bandwidth, reflection_term
from raytrack.tracking.runner import make_tracker

FACTORS = (0.5, 1.0)  # half the stated bandwidth, the stated one


@pytest.fixture(scope="module")
def office():
    building = load_building("office")
    plan = floor_plan(building)
    maps = traced_band_maps(building, plan, np.random.default_rng(4), radio=RadioConfig(), cell_m=1.0,
                            samples_per_cell=6, kernel_sigma_s=0.5e-9, hypotheses=((0.0, 1.5),), start=0, wall_loss_db=None,
                            through_wall_order=None,
                            bandwidth_factors=FACTORS, bandwidth_start=1)
    return building, plan, maps


def _track(building, plan, maps, toa, xy, seed=0):
    model = make_measurement_model(building.anchor_positions_m(), building.tracking_height_m, ToaModel(sigma_s=0.5e-9),
                                   likelihood="traced", traced_map=maps, robust=True)
    assert model.band is not None and model.num_band_hypotheses == 2
    pf = make_tracker("pf", model, wall_map=plan, limits=MotionLimits(2.0, 3.0), num_particles=1500,
                      rng=np.random.default_rng(seed))
    shares = []
    for k in range(len(xy)):
        pf.step(0.1 * k, toa[k])
        shares.append(pf.band_share)
    assert pf.bands is not None and len(pf.bands) == 1500
    return np.mean(shares[len(xy) // 2:], axis=0)  # the second half: after the data has spoken


def test_the_receivers_bandwidth_is_learnt_from_the_data(office):
    """Links detected at half the bandwidth move the posterior to that map; the stated receiver keeps it."""
    building, plan, maps = office
    assert maps.bandwidths_hz == (250e6, 500e6) and maps.start == 1
    T = 120
    xy = np.column_stack([np.linspace(8.5, 11.5, T), 2.5 + 0.8 * np.sin(np.linspace(0, 3, T))])
    assert plan.contains(xy).all()
    half = _track(building, plan, maps, world_toa(building, maps.hypothesis(0).hypothesis(0), xy, np.random.default_rng(1)), xy)
    stated = _track(building, plan, maps, world_toa(building, maps.hypothesis(1).hypothesis(0), xy, np.random.default_rng(1)), xy)
    # the prior gives the stated bandwidth 0.6, the half 0.4
    assert half[0] > 0.8, f"share of 250 MHz with a 250 MHz receiver: {half}"
    assert stated[1] > 0.7, f"share of 500 MHz with a 500 MHz receiver: {stated}"


def test_each_bandwidth_detects_on_its_own(office):
    """The half bandwidth's detections are not the stated one's: wider pulses report later first paths."""
    _, _, maps = office
    half, stated = (maps.hypothesis(b).hypothesis(0).bias_samples_s for b in (0, 1))
    both = np.isfinite(half) & np.isfinite(stated)
    assert both.sum() > 1000
    assert np.median(half[both]) > np.median(stated[both])


def test_bandwidth_model_prior_and_jumps():
    model = BandwidthModel(prior_stated=0.6, switch_probability=0.1)
    np.testing.assert_allclose(model.prior(3, 1), [0.2, 0.6, 0.2])
    assert model.prior(1, 0).tolist() == [1.0]
    rng = np.random.default_rng(0)
    drawn = model.draw(rng, 20000, 3, 1)
    np.testing.assert_allclose(np.bincount(drawn) / len(drawn), [0.2, 0.6, 0.2], atol=0.02)
    bands = np.ones(20000, dtype=np.int64)
    jumped = model.jump(rng, bands, 3)
    moved = jumped != bands
    assert abs(moved.mean() - 0.1) < 0.01  # a jump always lands on another bandwidth
    assert set(np.unique(jumped[moved])) == {0, 2}
    assert BandwidthModel(switch_probability=0.0).jump(rng, bands, 3) is bands
    np.testing.assert_allclose(band_share(np.array([0, 2, 2]), np.array([0.5, 0.25, 0.25]), 3), [0.5, 0.0, 0.5])
    for bad in ({"prior_stated": 0.0}, {"prior_stated": 1.5}, {"switch_probability": 1.0},
                {"switch_probability": -0.1}):
        with pytest.raises(InputError):
            BandwidthModel(**bad)


def test_band_maps_checks(office):
    _, _, maps = office
    with pytest.raises(InputError, match="bandwidths"):
        BandMaps(bands=maps.bands, bandwidths_hz=(5e8,), start=0)
    with pytest.raises(InputError, match="increasing"):
        BandMaps(bands=maps.bands, bandwidths_hz=(5e8, 2.5e8), start=0)
    with pytest.raises(InputError, match="start"):
        BandMaps(bands=maps.bands, bandwidths_hz=maps.bandwidths_hz, start=2)
    with pytest.raises(InputError, match="bandwidth_factors"):
        traced_band_maps(None, None, np.random.default_rng(0), bandwidth_factors=(1.0, 0.5))


class _Term:
    """A multipath term with a fixed log-likelihood per hypothesis (x + offset), recording the shares it got."""

    def __init__(self, offset: float):
        self.offset, self.shares = offset, []

    def epoch_log_likelihood(self, xy, components, anchors, band_share=None):
        self.shares.append(None if band_share is None else np.array(band_share))
        return xy[:, 0] + self.offset


def _no_components(num_anchors: int) -> MultipathEpoch:
    e = np.zeros(0)
    return MultipathEpoch(MultipathComponents(np.zeros(0, np.int64), e, e.astype(complex), e, e, num_anchors),
                          np.arange(num_anchors), "kept")


def test_band_mixed_multipath_mixes_the_bandwidths_terms_by_their_share(office):
    building, plan, _ = office
    anchors, h = building.anchor_positions_m(), building.tracking_height_m
    stated = reflection_term(plan, anchors, h, 500e6)
    half = at_bandwidth(stated, 250e6)
    assert stated.shares_geometry(half) and half.resolution_s == pytest.approx(2 * stated.resolution_s)
    apart = reflection_term(plan, anchors, h, 250e6)  # built on its own: the same numbers, its own geometry
    assert not stated.shares_geometry(apart)
    rng = np.random.default_rng(5)
    xy = np.column_stack([rng.uniform(2, 18, 400), rng.uniform(1, 11, 400)])
    xy = xy[plan.contains(xy)]
    delays = np.array([30e-9, 34e-9, 41e-9, 38e-9, 52e-9])
    comps = MultipathComponents(np.array([0, 0, 0, 1, 1]), delays, np.ones(5, complex), np.full(5, np.nan),
                                np.full(5, 20.0), 2)
    cirs = np.array([0, 3])
    each = [t.epoch_log_likelihood(xy, comps, cirs) for t in (half, stated)]
    np.testing.assert_allclose(apart.epoch_log_likelihood(xy, comps, cirs), each[0], rtol=1e-12)
    assert np.ptp(each[0] - each[1]) > 0.1  # the bandwidths disagree
    for pair in ((half, stated), (apart, stated)):  # shared geometry and not: the same mixture
        mixed = BandMixedMultipath(pair, start=1)
        np.testing.assert_allclose(mixed.epoch_log_likelihood(xy, comps, cirs), each[1], rtol=1e-12)
        np.testing.assert_allclose(mixed.epoch_log_likelihood(xy, comps, cirs, np.array([0.3, 0.7])),
                                   logsumexp([each[0] + np.log(0.3), each[1] + np.log(0.7)], axis=0), rtol=1e-12)
        # shares are normalised; a bandwidth no particle holds drops out
        np.testing.assert_allclose(mixed.epoch_log_likelihood(xy, comps, cirs, np.array([2.0, 0.0])), each[0],
                                   rtol=1e-12)
    for bad in (np.array([1.0]), np.array([0.5, -0.1]), np.zeros(2)):
        with pytest.raises(InputError, match="band_share"):
            mixed.epoch_log_likelihood(xy, comps, cirs, bad)
    with pytest.raises(InputError):
        BandMixedMultipath((), start=0)
    with pytest.raises(InputError, match="start"):
        BandMixedMultipath((half,), start=1)
    with pytest.raises(InputError, match="budget"):
        at_bandwidth(stated, 250e6, budget=object())


def test_the_filter_gives_its_multipath_term_the_bandwidths_prior_share(office):
    """Each epoch the term gets the particles' share of each bandwidth before that epoch's evidence."""
    building, plan, maps = office
    model = make_measurement_model(building.anchor_positions_m(), building.tracking_height_m, ToaModel(sigma_s=0.5e-9),
                                   likelihood="traced", traced_map=maps, robust=True, missed=False)
    term = _Term(0.0)
    pf = make_tracker("pf", model, wall_map=plan, limits=MotionLimits(2.0, 3.0), num_particles=1000,
                      rng=np.random.default_rng(3), multipath=term)
    xy = np.column_stack([np.linspace(8.5, 11.5, 12), np.full(12, 2.5)])
    toa = world_toa(building, maps.hypothesis(0).hypothesis(0), xy, np.random.default_rng(1))
    before = []
    for k in range(len(xy)):
        before.append(None if pf.log_weights is None else pf.band_share)
        pf.step(0.1 * k, toa[k], components=_no_components(len(building.anchors)))
    assert len(term.shares) == len(xy) and all(s is not None and s.shape == (2,) for s in term.shares)
    np.testing.assert_allclose([s.sum() for s in term.shares], 1.0)
    np.testing.assert_allclose(term.shares[0], np.bincount(pf.draw_bands(200000), minlength=2) / 200000, atol=0.05)
    for got, prior in zip(term.shares[1:], before[1:]):  # the last posterior, moved by the jumps (1 %)
        np.testing.assert_allclose(got, prior, atol=0.03)
    assert abs(term.shares[-1][0] - term.shares[1][0]) > 0.05  # the share moves with the first paths


def test_pf_mpc_builds_the_reflections_term_at_each_bandwidth_of_its_first_paths(office):
    building, plan, maps = office
    anchors = building.anchor_positions_m()
    kw = dict(limits=MotionLimits(2.0, 3.0), num_particles=200, accel_psd_m2_s3=0.5, constraints=ConstraintSet(),
              rng=np.random.default_rng(0))
    radio = RadioConfig()
    pf = make_mpc_filter(building, plan, anchors, radio, ToaModel(sigma_s=0.5e-9), maps, **kw)
    mixed = pf.multipath
    assert isinstance(mixed, BandMixedMultipath) and mixed.start == maps.start == 1
    assert [t.resolution_s for t in mixed.terms] == pytest.approx([1.5 / b for b in maps.bandwidths_hz])
    one = make_mpc_filter(building, plan, anchors, radio, ToaModel(sigma_s=0.5e-9), maps.hypothesis(1), **kw)
    assert isinstance(one.multipath, MultipathLikelihood)
    assert one.multipath.resolution_s == pytest.approx(1.5 / radio.bandwidth_hz)


def test_initialise_keeps_given_bands_without_drawing(office):
    building, plan, maps = office
    anchors, h = building.anchor_positions_m(), building.tracking_height_m
    model = make_measurement_model(anchors, h, ToaModel(sigma_s=0.5e-9), likelihood="traced", traced_map=maps)
    pf = make_tracker("pf", model, wall_map=plan, limits=MotionLimits(2.0, 3.0), num_particles=50,
                      rng=np.random.default_rng(0))
    cloud = np.column_stack([np.full(50, 10.0), np.full(50, 2.5), np.zeros((50, 2))])
    state = pf.rng.bit_generator.state
    pf.initialise(cloud, 0.0, bands=np.arange(50) % 2)
    assert pf.rng.bit_generator.state == state  # the filter's random stream is untouched
    np.testing.assert_array_equal(pf.bands, np.arange(50) % 2)
    pf.initialise(cloud, 0.0)  # without: drawn from the prior
    assert pf.rng.bit_generator.state != state and pf.bands is not None
    with pytest.raises(InputError, match="indices below 2"):
        pf.initialise(cloud, 0.0, bands=np.full(50, 2))
    plain = make_tracker("pf", make_measurement_model(anchors, h, ToaModel(sigma_s=0.5e-9), likelihood="floorplan",
                                                      wall_map=plan), wall_map=plan, num_particles=50,
                         rng=np.random.default_rng(0))
    with pytest.raises(InputError, match="no bandwidth hypotheses"):
        plain.initialise(cloud, 0.0, bands=np.zeros(50, np.int64))
