"""Stone Soup state order: the permutation, round trips, and the CV model in both orders."""

from __future__ import annotations

import datetime

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from raytrack.errors import InputError
from raytrack.tracking.interop import (
    covariance_from_stonesoup_order,
    covariance_to_stonesoup_order,
    from_stonesoup_order,
    to_stonesoup_order,
)
from raytrack.tracking.kalman import kf_predict
from raytrack.tracking.motion import cv_process_noise, cv_transition

finite = st.floats(-1e6, 1e6, allow_nan=False)


def test_components_land_where_stone_soup_expects_them():
    x, y, vx, vy = 1.0, 2.0, 3.0, 4.0
    np.testing.assert_array_equal(to_stonesoup_order([x, y, vx, vy]), [x, vx, y, vy])
    np.testing.assert_array_equal(from_stonesoup_order([x, vx, y, vy]), [x, y, vx, vy])
    P = np.diag([1.0, 2.0, 3.0, 4.0])
    P[0, 2] = P[2, 0] = 0.5  # cov(x, vx)
    Pss = covariance_to_stonesoup_order(P)
    np.testing.assert_array_equal(np.diag(Pss), [1.0, 3.0, 2.0, 4.0])
    assert Pss[0, 1] == Pss[1, 0] == 0.5, "cov(x, vx) sits at [0, 1] in Stone Soup's order"


@settings(max_examples=50, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(0, 5), st.just(4)), elements=finite),
       arrays(np.float64, st.tuples(st.integers(0, 3), st.just(4), st.just(4)), elements=finite))
def test_round_trips(states, covariances):
    np.testing.assert_array_equal(from_stonesoup_order(to_stonesoup_order(states)), states)
    np.testing.assert_array_equal(to_stonesoup_order(from_stonesoup_order(states)), states)
    np.testing.assert_array_equal(covariance_from_stonesoup_order(covariance_to_stonesoup_order(covariances)),
                                  covariances)
    assert to_stonesoup_order(states).shape == states.shape


def test_cv_model_maps_to_stone_soups_block_form():
    dt, q = 0.2, 0.5
    cv = np.array([[1.0, dt], [0.0, 1.0]])
    noise = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    zero = np.zeros((2, 2))
    np.testing.assert_allclose(covariance_to_stonesoup_order(cv_transition(dt)), np.block([[cv, zero], [zero, cv]]))
    np.testing.assert_allclose(covariance_to_stonesoup_order(cv_process_noise(dt, q)),
                               np.block([[noise, zero], [zero, noise]]), rtol=1e-15)


def test_prediction_commutes_with_the_reordering(rng):
    F, Q = cv_transition(0.1), cv_process_noise(0.1, 1.3)
    A = rng.normal(size=(4, 4))
    x, P = rng.normal(size=4), A @ A.T
    xp, Pp = kf_predict(x, P, F, Q)
    xs, Ps = kf_predict(to_stonesoup_order(x), covariance_to_stonesoup_order(P),
                        covariance_to_stonesoup_order(F), covariance_to_stonesoup_order(Q))
    np.testing.assert_allclose(from_stonesoup_order(xs), xp, rtol=1e-14)
    np.testing.assert_allclose(covariance_from_stonesoup_order(Ps), Pp, rtol=1e-14)


def test_matches_stone_soup_constant_velocity():
    linear = pytest.importorskip("stonesoup.models.transition.linear")
    dt, q = 0.25, 0.7
    model = linear.CombinedLinearGaussianTransitionModel([linear.ConstantVelocity(q), linear.ConstantVelocity(q)])
    step = datetime.timedelta(seconds=dt)
    np.testing.assert_allclose(covariance_from_stonesoup_order(model.matrix(time_interval=step)), cv_transition(dt))
    np.testing.assert_allclose(covariance_from_stonesoup_order(model.covar(time_interval=step)),
                               cv_process_noise(dt, q), rtol=1e-12)


def test_shapes_are_checked():
    with pytest.raises(InputError, match=r"\(\.\.\., 4\)"):
        to_stonesoup_order(np.zeros((3, 5)))
    with pytest.raises(InputError, match="covariances"):
        covariance_to_stonesoup_order(np.zeros((4, 3)))
