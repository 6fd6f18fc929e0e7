"""kf_predict / kf_update take FilterPy's argument order and agree with filterpy.kalman."""

from __future__ import annotations

import numpy as np
import pytest

from raytrack.errors import InputError
from raytrack.tracking.kalman import kf_predict, kf_update
from raytrack.tracking.motion import cv_process_noise, cv_transition


def _case(rng, n=4, m=2):
    A = rng.normal(size=(n, n))
    P = A @ A.T + np.eye(n)
    B = rng.normal(size=(m, m))
    return rng.normal(size=n), P, rng.normal(size=m), B @ B.T + 0.1 * np.eye(m), rng.normal(size=(m, n))


def test_positional_order_is_x_P_z_R_H():
    # Position measured with noise variance 0.25: K = P Hᵀ / (H P Hᵀ + R) = 4 / 4.25 by hand.
    x, P = np.array([1.0, 0.5]), np.diag([4.0, 1.0])
    R, H = np.array([[0.25]]), np.array([[1.0, 0.0]])
    upd = kf_update(x, P, np.array([3.0]), R, H)
    k = 4.0 / 4.25
    np.testing.assert_allclose(upd.x, [1.0 + k * 2.0, 0.5], rtol=1e-14)
    np.testing.assert_allclose(upd.P, np.diag([4.0 * 0.25 / 4.25, 1.0]), rtol=1e-14)


def test_keywords_and_positions_agree(rng):
    x, P, z, R, H = _case(rng)
    a, b = kf_update(x, P, z, R, H), kf_update(x, P, z, H=H, R=R)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.P, b.P)


def test_the_old_order_is_refused(rng):
    x, P, z, R, H = _case(rng, n=4, m=2)
    with pytest.raises(InputError, match="FilterPy's: R before H"):
        kf_update(x, P, z, H, R)


def test_matches_filterpy(rng):
    fk = pytest.importorskip("filterpy.kalman")
    for n, m in ((4, 2), (4, 4), (3, 1)):
        x, P, z, R, H = _case(rng, n, m)
        F = cv_transition(0.1) if n == 4 else np.eye(n) + 0.1 * rng.normal(size=(n, n))
        Q = cv_process_noise(0.1, 0.5) if n == 4 else 0.01 * np.eye(n)
        xp, Pp = kf_predict(x, P, F, Q)
        fx, fP = fk.predict(x, P, F, Q)
        np.testing.assert_allclose(xp, fx, rtol=1e-12, atol=1e-14, err_msg=f"predict x, n={n}")
        np.testing.assert_allclose(Pp, fP, rtol=1e-12, atol=1e-14, err_msg=f"predict P, n={n}")
        upd = kf_update(xp, Pp, z, R, H)  # the same positional call as filterpy's
        ux, uP, y, _, S, _ = fk.update(xp, Pp, z, R, H, return_all=True)
        np.testing.assert_allclose(upd.x, ux, rtol=1e-10, atol=1e-12, err_msg=f"update x, n={n} m={m}")
        np.testing.assert_allclose(upd.P, uP, rtol=1e-10, atol=1e-12, err_msg=f"update P, n={n} m={m}")
        np.testing.assert_allclose(upd.innovation, y, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(upd.S, S, rtol=1e-12, atol=1e-14)
