"""Re-acquisition of a lost track: a particle filter whose prior allows, each epoch, that the tag is anywhere.

A filter with one anchor loses its track where the anchor does not see the tag, and
finds it again only when every hypothesis is ruled out. :class:`ReacquiringFilter`
instead weighs, each epoch k, the predictive prior of a *lost-track* model

    p'(x_k | z_1:k−1) = (1 − ε) p(x_k | z_1:k−1) + ε u(x_k)                             (1)

(u uniform over the free space; ε = ``lost_probability``: the chance per epoch that the
motion model no longer holds). Its posterior is a mixture of the filter's own and of the
uniform prior's:

    p'(x_k | z_1:k) = (1 − ρ) p(x_k | z_1:k) + ρ ℓ(x_k) u(x_k) / Z_u,
    ρ = ε Z_u / ((1 − ε) Z_f + ε Z_u)                                                    (2)

with ``Z_f = p(z_k | z_1:k−1)`` the filter's predictive likelihood (its step reports it)
and ``Z_u = E_u[ℓ(x)]`` the likelihood's mean over the free space. The second part is
sampled by importance resampling: ``candidates`` uniform draws, each weighed with the
same likelihood ℓ the filter used (first-path density and multipath term), resampled to
``fraction · N`` particles of equal weight; their mean ℓ estimates ``Z_u``. These
replace as many of the filter's particles drawn at random (an unbiased thinning), the
kept ones weighed to ``1 − ρ`` and the new ones to ``ρ`` — exact weights for eq. (1),
not a heuristic reset: while the track holds, ``Z_f ≫ Z_u`` and the new particles carry
almost nothing; once lost, ``ρ`` → 1 and they take over within an epoch or two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from raytrack.errors import InputError
from raytrack.tracking.motion import clip_norm
from raytrack.tracking.particle import ParticleFilter
from raytrack.tracking.particle_weights import measurement_log_weights
from raytrack.tracking.proposal import sample_free_space
from raytrack.tracking.resampling import normalise_log_weights
from raytrack.tracking.results import StepResult


@dataclass(frozen=True, slots=True)
class ReacquisitionConfig:
    """Settings of :class:`ReacquiringFilter`.

    Parameters
    ----------
    lost_probability : float
        ε of eq. (1), per epoch. Larger re-acquires sooner and jumps to wrong places more
        often where the measurements say little (one anchor out of sight); with one office
        anchor at 10 Hz 1e-4 tracked best of 0, 1e-4 and 1e-2 (benchmarks/bench_mpc.py).
    fraction : float
        Share of the particles drawn from the uniform part each epoch.
    candidates : int
        Uniform draws per epoch behind them (and behind ``Z_u``).
    """

    lost_probability: float = 1e-4
    fraction: float = 0.02
    candidates: int = 2000

    def __post_init__(self) -> None:
        if not 0.0 < self.lost_probability < 1.0:
            raise InputError(f"lost_probability must lie in (0, 1), got {self.lost_probability!r}")
        if not 0.0 < self.fraction < 1.0:
            raise InputError(f"fraction must lie in (0, 1), got {self.fraction!r}")
        if int(self.candidates) < 1:
            raise InputError(f"candidates must be >= 1, got {self.candidates!r}")


def lost_share(log_z_filter: float, log_z_uniform: float, lost_probability: float) -> float:
    """ρ of eq. (2) from ``log Z_f`` and ``log Z_u`` (in logs: either may be far below the other)."""
    a = math.log1p(-lost_probability) + log_z_filter
    b = math.log(lost_probability) + log_z_uniform
    if not math.isfinite(b):
        return 0.0
    if not math.isfinite(a):
        return 1.0
    return 1.0 / (1.0 + math.exp(min(a - b, 700.0)))


class ReacquiringFilter:
    """A :class:`~raytrack.tracking.particle.ParticleFilter` under the lost-track prior, eq. (1).

    Parameters
    ----------
    pf : ParticleFilter
    config : ReacquisitionConfig
    rng : numpy.random.Generator
    """

    def __init__(self, pf: ParticleFilter, config: ReacquisitionConfig | None = None,
                 rng: np.random.Generator | None = None) -> None:
        if rng is None:
            raise InputError("ReacquiringFilter needs rng (a numpy.random.Generator)")
        self.pf, self.config, self.rng = pf, config or ReacquisitionConfig(), rng
        self.last_lost_share = 0.0

    def __getattr__(self, name: str):  # the filter's particles, weights, estimate, model, ...
        return getattr(self.pf, name)

    def step(self, time_s: float, toa_s: np.ndarray, rss_dbm: np.ndarray | None = None,
             arrivals_s: np.ndarray | None = None, likelihood=None, components=None) -> StepResult:
        """:meth:`ParticleFilter.step`, then the uniform part of eq. (2) mixed into the particles."""
        pf = self.pf
        first = pf.particles is None
        result = pf.step(time_s, toa_s, rss_dbm, arrivals_s, likelihood, components)
        self.last_lost_share = 0.0
        if first or result.recovered or not math.isfinite(result.log_likelihood):
            return result  # a fresh or re-initialised cloud is spread already
        toa = np.asarray(toa_s, dtype=np.float64).reshape(-1)
        if components is not None:
            toa = components.without_first_paths(toa)
        xy, _ = sample_free_space(self.rng, int(self.config.candidates), pf.wall_map, pf.search_box())
        states = np.hstack([xy, self._velocities(len(xy))])
        bands = pf.draw_bands(len(xy))  # each candidate with a receiver bandwidth of its own, as the particles
        ll = measurement_log_weights(pf.model, pf.config.constraints, states, toa, rss_dbm, arrivals_s, likelihood,
                                     pf.adaptive_state, bands)
        if components is not None and pf.multipath is not None:
            ll = ll + pf.multipath.epoch_log_likelihood(xy, components.components, components.anchors,
                                                        pf.band_share)
        ll = np.where(np.isnan(ll), -np.inf, ll)
        if not np.isfinite(ll).any():
            return result
        w, log_sum = normalise_log_weights(ll)
        log_z_uniform = log_sum - math.log(len(ll))
        rho = lost_share(result.log_likelihood, log_z_uniform, self.config.lost_probability)
        self.last_lost_share = rho
        assert pf.particles is not None and pf.log_weights is not None
        n = len(pf.particles)
        r = max(1, int(round(self.config.fraction * n)))
        pick = self.rng.choice(len(states), size=r, p=w)
        new = states[pick]
        drop = self.rng.choice(n, size=r, replace=False)
        keep = np.ones(n, bool)
        keep[drop] = False
        kept_w, kept_norm = normalise_log_weights(pf.log_weights[keep])
        with np.errstate(divide="ignore"):
            lw = np.concatenate([np.log(kept_w) + math.log1p(-rho) if rho < 1.0 else np.full(keep.sum(), -np.inf),
                                 np.full(r, math.log(rho) - math.log(r)) if rho > 0.0 else np.full(r, -np.inf)])
        if not np.isfinite(kept_norm):
            return result
        particles = np.vstack([pf.particles[keep], new])
        old = pf.bands
        pf.initialise(particles, float(time_s), lw,
                      None if old is None or bands is None else np.concatenate([old[keep], bands[pick]]))
        return result

    def _velocities(self, n: int) -> np.ndarray:
        lim = self.pf.config.limits
        v = (1.0 if lim is None else lim.v_max_m_s / 3.0) * self.rng.standard_normal((n, 2))
        return v if lim is None else clip_norm(v, lim.v_max_m_s)
