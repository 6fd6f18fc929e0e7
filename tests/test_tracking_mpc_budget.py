"""Detection probabilities from the link budget: path length, the wall's reflection loss, the threshold."""

from __future__ import annotations

import math

import numpy as np
import pytest
from tracking_walls import SegmentWalls

from raytrack.channel.mpc import MultipathComponents
from raytrack.constants import SPEED_OF_LIGHT_M_S as C
from raytrack.errors import InputError
from raytrack.tracking.mpc_budget import COS_GRID, DetectionBudget, power_table, snr_1m, transmission_power
from raytrack.tracking.mpc_likelihood import MultipathLikelihood
from raytrack.tracking.virtual_anchors import reflectors, virtual_anchors

LX, LY = 12.0, 8.0
ROOM = np.array([[[0, 0], [0, LY]], [[LX, 0], [LX, LY]], [[0, 0], [LX, 0]], [[0, LY], [LX, LY]]], dtype=float)
INNER = np.array([[[6.0, 3.0], [6.0, 8.0]]])
ANCHORS = np.array([[1.0, 1.0, 2.5], [11.0, 6.0, 2.2]])
KAPPA = 10.0


def budget(walls: int, wall_power: float | np.ndarray = 0.5, mirrors: int = 0, **kw) -> DetectionBudget:
    table = np.broadcast_to(np.asarray(wall_power, dtype=float).reshape(-1, 1), (walls, COS_GRID))
    settings = dict(snr_1m=KAPPA * 10.0**2, threshold=KAPPA, fading_db=3.0, max_probability=0.9,
                    wall_power=table, mirror_power=np.full((mirrors, COS_GRID), 0.3), blocked_power=0.1)
    return DetectionBudget(**{**settings, **kw})  # type: ignore[arg-type]


def test_probability_is_the_margin_over_the_threshold():
    b = budget(1)
    # eq. (1): at the threshold half of P_max, 1 σ_fade over it Φ(1) of it
    np.testing.assert_allclose(b.probability(np.array([KAPPA, KAPPA * 10 ** 0.3, 1e9 * KAPPA, 0.0])),
                               [0.45, 0.9 * 0.8413447460685429, 0.9, 0.0], rtol=1e-9)
    with pytest.raises(InputError, match="max_probability"):
        budget(1, max_probability=1.5)
    with pytest.raises(InputError, match="wall_power"):
        budget(1, wall_power=2.0)


def test_the_kernel_table_is_eq_1_to_round_off():
    # the compiled kernel's piecewise polynomials in ln SNR against ndtr, over both tails and the table's edges
    from raytrack.tracking.mpc_budget import TABLE_STEP
    from raytrack.tracking.mpc_kernel import _detection

    b = budget(1, fading_db=3.5, max_probability=0.95)
    u0, table = b.kernel_table()
    form = np.array([*b.erfc_form(), u0, 1.0 / TABLE_STEP])
    # from P ~ 1e-270 (below that erfc and ndtr underflow to subnormals at slightly different SNRs)
    snr = np.r_[0.0, np.exp(np.linspace(u0 - 20.0, u0 + TABLE_STEP * len(table) + 5.0, 20001))]
    got = np.array([_detection(x, form, table) for x in snr])
    want = b.probability(snr)
    assert got[0] == 0.0 and np.all(got[1:] > 0), "P is 0 only without signal"
    err = np.abs(got - want)
    assert err.max() < 1e-14, f"table off eq. (1) by {err.max():.2e}"
    assert np.max(err[want > 0] / want[want > 0]) < 1e-12, "table off eq. (1) in relative terms"
    assert got[-1] == 0.95, "P_max above the table"


def test_slab_tables_have_the_fresnel_limits():
    # a good conductor reflects nearly everything at any angle; a lossless dielectric
    # reflects everything at grazing incidence, and TM has its Brewster minimum
    metal, glass = 1.0 - 1e7j, 6.0 + 0.0j
    te, tm = power_table(np.array([metal, glass]), np.array([0.01, 0.01]), 6.5e9, "TE"), \
        power_table(np.array([metal, glass]), np.array([0.01, 0.01]), 6.5e9, "TM")
    assert te.shape == (2, COS_GRID)
    np.testing.assert_allclose(te[0], 1.0, atol=1e-3)
    np.testing.assert_allclose([te[1, 0], tm[1, 0]], 1.0, atol=1e-9)
    assert tm[1, 1:-1].min() < 0.05 * te[1, 1:-1].min(), "no Brewster minimum in TM"
    assert 0.0 < transmission_power(glass, 0.01, 6.5e9) <= 1.0


def test_snr_of_a_free_space_path_is_friis():
    # |a|² = (λ / 4π)² at 1 m; E_p B of the raised cosine (roll-off 0.5): T(1 − β/4) B with T = 1.5 / B
    f, b = 6.5e9, 5e8
    want = (C / f / (4 * math.pi)) ** 2 * 1.5 * (1 - 0.5 / 4) / 1e-12
    np.testing.assert_allclose(snr_1m(f, b, 1e-12), want, rtol=1e-3)


def likelihood(bud: DetectionBudget | None, walls=ROOM, anchors=ANCHORS, mirrors=(), **kw) -> MultipathLikelihood:
    refl = reflectors(walls, np.arange(len(walls)))
    return MultipathLikelihood(virtual_anchors(refl, anchors), refl, SegmentWalls(walls, np.array([[0, 0], [LX, LY]])),
                               tag_height_m=1.2 if mirrors else None, vertical_mirrors_m=mirrors,
                               sigma_s=0.3e-9, map_sigma_s=0.1e-9, budget=bud, **kw)


@pytest.mark.parametrize("first_path", ["scored", "explained"])
def test_compiled_pass_matches_the_dense_reference(rng, first_path):
    walls = np.vstack([ROOM, INNER])
    like = likelihood(budget(len(walls), rng.uniform(0.05, 1.0, len(walls)), 2), walls, mirrors=(0.0, 3.0),
                      first_path=first_path, resolution_s=1.5e-9)
    xy = np.column_stack([rng.uniform(0.1, LX - 0.1, 300), rng.uniform(0.1, LY - 0.1, 300)])
    tau, w, _ = like.expected(np.array([[9.0, 5.0]]), 0)
    z0 = np.sort(np.sort(tau[0][w[0] > 0])[:6] + 0.1e-9 * rng.standard_normal(6))
    z1 = np.sort(rng.uniform(5e-9, 60e-9, 4))
    cir = np.r_[np.zeros(6, np.int64), np.full(4, 2, np.int64)]
    mpc = MultipathComponents(cir, np.r_[z0, z1], np.ones(10, complex), np.full(10, 0.05e-9), np.full(10, np.nan), 3)
    got = like.epoch_log_likelihood(xy, mpc, np.array([0, 1, 1]))
    want = (like.log_likelihood(xy, 0, z0, np.full(6, 0.05e-9)) + like.log_likelihood(xy, 1, [])
            + like.log_likelihood(xy, 1, z1, np.full(4, 0.05e-9)))
    assert np.any(like._blocked(xy, np.array([0]))), "the inner wall blocks no direct path"
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-8)


def test_a_missed_strong_reflection_is_evidence_a_missed_faint_one_is_not():
    # one anchor near a metal wall (x = 0) and a lossy one (x = 12): two hypotheses equally far
    # from the anchor, one by each wall. Nothing but the direct path measured: the hypothesis
    # whose strong, short reflection is missing loses; with constant detection probabilities
    # the two cost the same
    power = np.array([1.0, 0.02, 0.3, 0.3])  # walls x = 0 (metal), x = 12 (lossy), y = 0, y = 8
    anchor = np.array([[6.0, 4.0, 1.2]])
    near_metal, near_lossy = np.array([[1.0, 4.0]]), np.array([[11.0, 4.0]])
    z = [5.0 / C]
    for bud, gap_at_least, gap_at_most in ((budget(4, power), 0.5, np.inf), (None, -1e-9, 1e-9)):
        like = likelihood(bud, anchors=anchor)
        gap = float(like.log_likelihood(near_lossy, 0, z)[0] - like.log_likelihood(near_metal, 0, z)[0])
        assert gap_at_least <= gap <= gap_at_most, f"budget={bud is not None}: log-likelihood gap {gap:.3f}"


def test_far_paths_fade_below_the_threshold():
    like = likelihood(budget(4, 1.0), anchors=np.array([[1.0, 1.0, 1.2]]))
    # direct path P at 2 m and at 11 m: over and at the 10 m threshold distance
    _, w_near, _ = like.expected(np.array([[3.0, 1.0]]), 0)
    _, w_far, _ = like.expected(np.array([[11.0, 7.0]]), 0)
    assert w_near[0, 0] > 0.85 and w_far[0, 0] < 0.45, (w_near[0, 0], w_far[0, 0])


def test_a_budget_without_floor_and_ceiling_images_has_no_mirror_rows():
    """A multipath filter built without vertical mirrors (make_mpc_filter's default) gets a budget
    with no mirror rows, as wide as its wall rows — not a failed reshape of an empty table."""
    from raytrack.geometry.floorplan import floor_plan
    from raytrack.io import load_building
    from raytrack.simulation.measurements import RadioConfig
    from raytrack.simulation.scenario import vertical_mirrors_m
    from raytrack.tracking.reflection_term import building_budget
    from raytrack.tracking.reflectors import reflectors_of

    building = load_building("shoebox")
    refl = reflectors_of(floor_plan(building))
    radio = RadioConfig()
    kw = dict(frequency_hz=building.frequency_hz, bandwidth_hz=radio.bandwidth_hz, noise_power=radio.noise_power_relative())
    bare = building_budget(building, refl, (), **kw)
    full = building_budget(building, refl, vertical_mirrors_m(building), **kw)
    assert bare.mirror_power.shape == (0, full.wall_power.shape[1])
    assert full.mirror_power.shape == (2, full.wall_power.shape[1])
    np.testing.assert_array_equal(bare.wall_power, full.wall_power)
