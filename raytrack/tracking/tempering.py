"""How much one epoch's evidence may count: a power on the likelihood from the innovations' whiteness.

The filter multiplies each epoch's likelihood into its weights as if the epochs' link errors
were independent. A map that is not the world errs the same way for many epochs in a row: a
missing cabinet delays the same links wherever the track passes it, a receiver other than
the stated one biases every link alike, and the walk carries the same wrong wall along. N
epochs with errors correlated ρ from one epoch to the next then carry the information of
about ``N (1 − ρ)/(1 + ρ)`` independent ones (the variance inflation of an AR(1) mean), and
the posterior of a filter that counts them all is too narrow by that factor: on the
mismatch benchmark's L corridor with everything wrong at once the PF covered the truth
with its 95 % ellipse at 78 % of the epochs.

The filter therefore raises each epoch's likelihood to the power

    η = (1 − ρ̂ λ̂) / (1 + ρ̂ λ̂),   ρ̂ clipped to [0, 1), η to [η_min, 1]              (1)

a fractional posterior (Bhattacharya, Pati & Yang 2019, "Bayesian fractional posteriors",
Annals of Statistics 47(1); Grünwald & van Ommen 2017, "Inconsistency of Bayesian inference
for misspecified linear models, and a proposal for repairing it", Bayesian Analysis 12(4))
whose power comes from the data. ρ̂ is the lag-one autocorrelation of the normalised
innovations

    u_m,k = (τ̂_m,k − E[τ_m | z_1:k−1]) / sd[τ_m | z_1:k−1]                            (2)

(the prior cloud's predicted first arrival, with the LOS prior's expected bias
``(1 − P_los) · b̄_NLOS``, against the measured one), pooled over anchors and averaged over
a window of about ``1/α`` epochs. λ̂ = 1 − K̂ is how much of its past the filter keeps:
K̂ is the moving average of the epoch's gain ``1 − tr P⁺ / tr P⁻`` (posterior over prior
position spread). A filter that forgets each epoch (K = 1) accumulates nothing and
needs no discount; one with a long memory (K → 0) averages AR(1) errors, and their mean
is as variable as the mean of ``(1 − ρ)/(1 + ρ)`` times as many independent ones; for an
exponential memory of weight λ in between the factor is eq. (1)'s (the variance of an
exponentially weighted mean of an AR(1) series). A filter whose model fits has white
innovations (Mehra 1970, "On the identification of variances and adaptive Kalman
filtering", IEEE TAC 15(2)), so ρ̂ ≈ 0 and η ≈ 1: a map that is right keeps its full
weight. Only evidence whose errors persist is discounted.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from raytrack.errors import InputError


@dataclass(frozen=True, slots=True)
class EvidencePowerModel:
    """Eq. (1)–(2): the likelihood's power from the innovations' lag-one autocorrelation.

    Parameters
    ----------
    forgetting : float
        Step α of the moving averages of eq. (2)'s products, in (0, 1]: 0.02, about 50 epochs.
    min_power : float
        Floor η_min on the power, in (0, 1].
    clip : float
        Normalised innovations are clipped to ±clip: one outlier must not decide ρ̂.
    subsample : int
        Prior particles eq. (2)'s prediction is averaged over (>= 1).
    """

    forgetting: float = 0.02
    min_power: float = 0.25
    clip: float = 4.0
    subsample: int = 512

    def __post_init__(self) -> None:
        if not 0.0 < self.forgetting <= 1.0:
            raise InputError(f"evidence-power forgetting must be in (0, 1], got {self.forgetting}")
        if not 0.0 < self.min_power <= 1.0:
            raise InputError(f"min_power must be in (0, 1], got {self.min_power}")
        if not self.clip > 0:
            raise InputError(f"innovation clip must be > 0, got {self.clip}")
        if int(self.subsample) < 1:
            raise InputError(f"evidence-power subsample must be >= 1, got {self.subsample}")


@dataclass(frozen=True, slots=True)
class InnovationMemory:
    """What eq. (2)'s autocorrelation needs from the past: the last innovations and three moving averages.

    Attributes
    ----------
    previous : (M,) float64 — last epoch's normalised innovation per anchor (NaN: none)
    lag_product, energy_now, energy_previous : float
        Moving averages of ``u_k u_{k−1}``, ``u_k²`` and ``u_{k−1}²`` over the anchors with both;
        they start at 0, 1, 1 (white innovations of unit variance).
    gain : float
        Moving average K̂ of the filter's gain ``1 − tr P⁺ / tr P⁻`` (starts at 0: a long memory).
    """

    previous: np.ndarray
    lag_product: float = 0.0
    energy_now: float = 1.0
    energy_previous: float = 1.0
    gain: float = 0.0

    @classmethod
    def start(cls, num_anchors: int) -> "InnovationMemory":
        return cls(np.full(int(num_anchors), np.nan))

    def correlation(self) -> float:
        """ρ̂ of eq. (1), clipped to [0, 1)."""
        den = np.sqrt(self.energy_now * self.energy_previous)
        return float(np.clip(self.lag_product / den, 0.0, 1.0 - 1e-9)) if den > 0 else 0.0


def evidence_power(model: EvidencePowerModel, memory: InnovationMemory) -> float:
    """Eq. (1)."""
    kept = memory.correlation() * (1.0 - memory.gain)
    return float(np.clip((1.0 - kept) / (1.0 + kept), model.min_power, 1.0))


def normalised_innovations(predicted_s: np.ndarray, toa_s: np.ndarray, sigma_s: float, clip: float) -> np.ndarray:
    """Eq. (2): ``(M,)`` from ``(n, M)`` equally weighted prior predictions of each first arrival; NaN where no TOA."""
    pred = np.asarray(predicted_s, dtype=np.float64)
    spread = np.sqrt(pred.var(axis=0) + float(sigma_s) ** 2)
    u = (np.asarray(toa_s, dtype=np.float64) - pred.mean(axis=0)) / spread
    return np.clip(u, -clip, clip)


def remember(model: EvidencePowerModel, memory: InnovationMemory, u: np.ndarray) -> InnovationMemory:
    """One epoch of the moving averages of eq. (2)'s products (anchors with an innovation now and before)."""
    u = np.asarray(u, dtype=np.float64)
    both = np.isfinite(u) & np.isfinite(memory.previous)
    out = replace(memory, previous=u.copy())
    if not both.any():
        return out
    a = model.forgetting
    now, before = u[both], memory.previous[both]
    return replace(out, lag_product=(1 - a) * memory.lag_product + a * float(np.mean(now * before)),
                   energy_now=(1 - a) * memory.energy_now + a * float(np.mean(now**2)),
                   energy_previous=(1 - a) * memory.energy_previous + a * float(np.mean(before**2)))


def remember_gain(model: EvidencePowerModel, memory: InnovationMemory, prior_spread_m2: float,
                  posterior_spread_m2: float) -> InnovationMemory:
    """One epoch of K̂: the moving average of ``1 − tr P⁺ / tr P⁻``, clipped to [0, 1]."""
    if not (prior_spread_m2 > 0 and np.isfinite(prior_spread_m2) and np.isfinite(posterior_spread_m2)):
        return memory
    k = float(np.clip(1.0 - posterior_spread_m2 / prior_spread_m2, 0.0, 1.0))
    return replace(memory, gain=(1 - model.forgetting) * memory.gain + model.forgetting * k)
