"""An outside peer: a Stone Soup bootstrap particle filter with a robust TOA likelihood (no map).

What a competent user builds from Stone Soup's components (``pip install stonesoup``;
not a raytrack dependency): ``ParticlePredictor`` over a ``CombinedLinearGaussianTransitionModel``
of two ``ConstantVelocity`` axes (Stone Soup's state order ``[x, vx, y, vy]``),
``ParticleUpdater`` with an ``ESSResampler`` (systematic, at ESS < N/2), and a TOA
measurement model of its own whose likelihood per link is the standard robust form

    p(τ̂ | x) = (1 − ε) N(τ̂ − d(x)/c; 0, σ²) + ε U(τ̂ − d(x)/c; −3 ns, 150 ns)

with ε = 0.3 (NLOS-heavy indoor links) and the same σ, process-noise density and particle
count as raytrack's trackers. Missing TOAs (NaN) are skipped. It knows no walls, no
speed bound and no map: raytrack's ``pf-free`` is the same idea with raytrack's own
LOS/NLOS mixture.
"""

from __future__ import annotations

import datetime

import numpy as np

C = 299_792_458.0


def run_stonesoup_pf(times_s, toa_s, anchors_m, height_m, *, sigma_s, accel_psd, num_particles, box_xy, seed,
                     outlier_weight=0.3):
    """``(states (T, 4) in raytrack's [x, y, vx, vy], covariances (T, 4, 4))`` of the Stone Soup PF."""
    from scipy.special import logsumexp
    from stonesoup.base import Property
    from stonesoup.models.measurement.base import MeasurementModel
    from stonesoup.models.transition.linear import CombinedLinearGaussianTransitionModel, ConstantVelocity
    from stonesoup.predictor.particle import ParticlePredictor
    from stonesoup.resampler.particle import ESSResampler
    from stonesoup.types.array import StateVectors
    from stonesoup.types.detection import Detection
    from stonesoup.types.hypothesis import SingleHypothesis
    from stonesoup.types.state import ParticleState
    from stonesoup.updater.particle import ParticleUpdater

    anchors = np.asarray(anchors_m, dtype=np.float64)
    log_u = -np.log(153e-9)

    class RobustToa(MeasurementModel):
        """One-way TOA to each anchor with a Gaussian-plus-uniform likelihood."""

        sigma: float = Property(doc="LOS TOA σ, s")
        eps: float = Property(doc="outlier weight")

        @property
        def ndim_meas(self) -> int:
            return len(anchors)

        def _delays(self, sv: np.ndarray) -> np.ndarray:  # (M, n)
            x, y = np.asarray(sv[0], dtype=float).ravel(), np.asarray(sv[2], dtype=float).ravel()
            d = np.sqrt((x[None] - anchors[:, 0, None]) ** 2 + (y[None] - anchors[:, 1, None]) ** 2
                        + (height_m - anchors[:, 2, None]) ** 2)
            return d / C

        def function(self, state, noise=False, **kwargs):
            return self._delays(state.state_vector)

        def rvs(self, num_samples=1, **kwargs):
            return self.sigma * np.random.default_rng(0).standard_normal((len(anchors), num_samples))

        def logpdf(self, state1, state2, **kwargs):
            z = np.asarray(state1.state_vector, dtype=float).ravel()
            ok = np.isfinite(z)
            r = z[ok, None] - self._delays(state2.state_vector)[ok]
            log_in = -0.5 * (r / self.sigma) ** 2 - np.log(self.sigma * np.sqrt(2 * np.pi)) + np.log1p(-self.eps)
            log_out = np.where((r > -3e-9) & (r < 150e-9), log_u + np.log(self.eps), -np.inf)
            return np.logaddexp(log_in, log_out).sum(axis=0)

        def pdf(self, state1, state2, **kwargs):
            return np.exp(self.logpdf(state1, state2))

    rng = np.random.default_rng(seed)
    transition = CombinedLinearGaussianTransitionModel([ConstantVelocity(accel_psd), ConstantVelocity(accel_psd)])
    model = RobustToa(ndim_state=4, mapping=(0, 2), sigma=sigma_s, eps=outlier_weight)
    predictor = ParticlePredictor(transition)
    updater = ParticleUpdater(model, resampler=ESSResampler())
    t0 = datetime.datetime(2026, 1, 1)
    lo, hi = np.asarray(box_xy[0], float), np.asarray(box_xy[1], float)
    n = int(num_particles)
    sv = np.vstack([rng.uniform(lo[0], hi[0], n), rng.normal(0, 0.5, n), rng.uniform(lo[1], hi[1], n),
                    rng.normal(0, 0.5, n)])
    state = ParticleState(StateVectors(sv), log_weight=np.full(n, -np.log(n)), timestamp=t0 + datetime.timedelta(seconds=float(times_s[0])))
    states, covs = [], []
    np.random.seed(seed)  # Stone Soup's transition noise draws from numpy's global generator
    for k, t in enumerate(times_s):
        stamp = t0 + datetime.timedelta(seconds=float(t))
        prediction = predictor.predict(state, timestamp=stamp) if k else state
        z = np.asarray(toa_s[k], dtype=float)
        if np.isfinite(z).any():
            state = updater.update(SingleHypothesis(prediction, Detection(z.reshape(-1, 1), timestamp=stamp,
                                                                          measurement_model=model)))
        else:
            state = prediction
        w = np.exp(np.asarray(state.log_weight, dtype=float) - logsumexp(state.log_weight))
        x = np.asarray(state.state_vector, dtype=float)[[0, 2, 1, 3]]  # → [x, y, vx, vy]
        mean = x @ w
        d = x - mean[:, None]
        states.append(mean)
        covs.append((d * w) @ d.T)
    return np.array(states), np.array(covs)
