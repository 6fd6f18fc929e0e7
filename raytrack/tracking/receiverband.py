"""The receiver's bandwidth as a hypothesis of the traced map, a discrete state of each particle.

The traced map predicts the bias the receiver's detector reports; the bandwidth decides
much of it. A wider pulse merges a reflection a few nanoseconds behind the direct path
into the detected peak, so a 250 MHz receiver reports line-of-sight links late where a
500 MHz one does not: on raytrack's L corridor the median LOS bias is 0.27 ns at 500 MHz
and 0.64 ns at 250 MHz (the same walk and anchors). A log's receiver is the one thing a
user may not know or may state wrongly, and a map traced for the wrong one explains its
links worse than no map: on the mismatch benchmark's L corridor, a 250 MHz receiver
tracked with a 500 MHz map had 95 % coverage 0.79 against 0.88 with a map traced for it.

The bandwidth is one static property of the log, shared by every link, so the data
identify it. The builder (:func:`~raytrack.simulation.biasmap.traced_band_maps`) detects the
same traced paths with the stated bandwidth and with its half (:data:`BANDWIDTH_FACTORS`),
and each particle of the filter carries one of them as a
discrete part of its state (a jump-Markov system: Doucet, Gordon & Krishnamurthy 2001,
"Particle filters for state estimation of jump Markov linear systems", IEEE TSP 49(3)).
A particle is weighed by its own bandwidth's density; resampling keeps the bandwidths that
explain the links with the positions they explain them at, so the posterior share of each
bandwidth is the data's verdict and the position estimate averages over them. A rare jump
(:attr:`BandwidthModel.switch_probability`) keeps every bandwidth represented, so a track
can still move to one it had left.

Why not the windowed maximum likelihood of the walls' delay (one hypothesis in force for
the whole cloud, its neighbours scored on the same particles): a cloud that has moved
under one bandwidth explains the data better with that bandwidth than with its neighbours,
wherever the truth is. On the office with a 250 MHz, 6 dB noisier receiver the windowed
choice sat at 1 GHz for 150 epochs while a filter with the 1 GHz map scored 25 nats worse
than one with the stated map over the same epochs.

Two choices, both measured on the mismatch benchmark's office and L corridor (seeds 0–2):

* No double bandwidth. The stated bandwidth bounds the effective one from above (front-end
  filters and the pulse shape only narrow it); a hypothesis at twice it cost the L corridor
  with the stated receiver 0.199 m against 0.183 m, and 0.444 m against 0.411 m where the
  receiver had half the bandwidth.
* The detection prior stays the stated receiver's. Which weak paths a receiver detects
  depends on its noise figure and link budget at least as much as on its bandwidth, which a
  bandwidth hypothesis does not model; with each bandwidth's own detection prior the office
  with a 250 MHz, 6 dB noisier receiver tracked at 0.118 m against 0.116 m, the L corridor
  at 0.411 m against 0.383 m.

:class:`BandMaps` is the density the measurement model holds: one
:class:`~raytrack.tracking.walldelay.WallDelayMaps` per bandwidth, in the order of
:data:`BANDWIDTH_FACTORS`.

:class:`BandMixedMultipath` carries the same hypothesis to a filter's reflections' term:
a component's delay error and the distance below which paths merge scale with 1/B, so
the term is built for each bandwidth and the filter weighs each particle by their
mixture, ``log Σ_b π_b p_b(Z | x)``, with ``π`` the particles' prior share of each
bandwidth. The share is learnt from the first paths alone: the reflections use it but
do not feed it back (a *cut* in the model, Plummer 2015, "Cuts in Bayesian graphical
models", Statistics and Computing 25(1)). Both ways of feeding it back were measured
on the mismatch benchmark (``--mpc``, seeds 0–2, the world's receiver 250 MHz, the
stated one 500 MHz):

* each particle's reflections at its own bandwidth: the reflections then pull the share
  of the bandwidth whose sharper term fits a wrong position; the L corridor with
  everything wrong was 1.09 × the first-path PF;
* the bandwidth chosen by the reflections' own predictive evidence (over the cloud, with
  forgetting): it kept the stated bandwidth on every epoch of the L corridor's 250 MHz
  logs (share 1.00), as the narrower term is the sharper one wherever the cloud is.

With the first paths' share (0.7–0.9 on the half bandwidth where the receiver has it,
0.06–0.19 where it does not) the L corridor's ``pf-mpc`` went from 0.378 to 0.322 m with
the 250 MHz receiver and from 0.398 to 0.319 m with everything wrong (the first-path PF
0.363 and 0.346 m); the office and the shoebox stayed below the first-path PF (0.94× and
0.96× with the 250 MHz receiver), and the cases with the stated receiver within 0.01 m.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.special import logsumexp

from raytrack.errors import InputError
from raytrack.threads import worker_pool
from raytrack.tracking.walldelay import WallDelayMaps

if TYPE_CHECKING:
    from raytrack.channel.mpc import MultipathComponents
    from raytrack.tracking.mpc_likelihood import MultipathLikelihood

BANDWIDTH_FACTORS = (0.5, 1.0)
"""Factors on the stated bandwidth the builder detects with (the stated one is the prior's likeliest)."""


@dataclass(frozen=True, slots=True)
class BandwidthModel:
    """The bandwidth as a particle's discrete state: its prior and its jumps.

    Parameters
    ----------
    prior_stated : float
        Prior probability of the stated bandwidth, in (0, 1]; the others share the rest
        equally. 0.6: the stated receiver is the likeliest one, but a share of 0.4 lets the
        data decide within a few epochs.
    switch_probability : float
        Per epoch, the probability that a particle's bandwidth jumps to another one (drawn
        from the prior of the others), in [0, 1). 0.01 keeps about 40 particles of 4 000 per
        bandwidth the data has ruled out, enough to come back to it (0.003 did as well on the
        mismatch benchmark's L corridor, within its seed-to-seed spread).
    """

    prior_stated: float = 0.6
    switch_probability: float = 0.01

    def __post_init__(self) -> None:
        if not 0.0 < self.prior_stated <= 1.0:
            raise InputError(f"prior_stated must be in (0, 1], got {self.prior_stated}")
        if not 0.0 <= self.switch_probability < 1.0:
            raise InputError(f"switch_probability must be in [0, 1), got {self.switch_probability}")

    def prior(self, num: int, start: int) -> np.ndarray:
        """``(num,)`` prior probabilities of the bandwidths, ``start`` the stated one."""
        if num == 1:
            return np.ones(1)
        p = np.full(num, (1.0 - self.prior_stated) / (num - 1))
        p[start] = self.prior_stated
        return p

    def draw(self, rng: np.random.Generator, n: int, num: int, start: int) -> np.ndarray:
        """``(n,)`` bandwidth indices drawn from the prior."""
        return rng.choice(num, size=n, p=self.prior(num, start)).astype(np.int64)

    def jump(self, rng: np.random.Generator, bands: np.ndarray, num: int) -> np.ndarray:
        """``bands`` after one epoch's jumps: each moves to another bandwidth (uniform) with ``switch_probability``."""
        if num == 1 or self.switch_probability == 0.0:
            return bands
        moves = np.flatnonzero(rng.random(len(bands)) < self.switch_probability)
        if not len(moves):
            return bands
        out = bands.copy()
        out[moves] = (bands[moves] + rng.integers(1, num, len(moves))) % num  # any band but its own
        return out


def band_share(bands: np.ndarray, weights: np.ndarray, num: int) -> np.ndarray:
    """``(num,)`` posterior share of each bandwidth: the particles' weights summed per band."""
    return np.bincount(bands, weights=weights, minlength=num)[:num]


@dataclass(frozen=True, slots=True)
class BandMaps:
    """Traced densities of one building and set of anchors, one set of wall-delay hypotheses per bandwidth.

    Parameters
    ----------
    bands : tuple of WallDelayMaps
        In bandwidth order (neighbours are one factor of 2 apart), each with the same
        wall-delay hypotheses and start.
    bandwidths_hz : tuple of float
        Each set's receiver bandwidth.
    start : int
        The bandwidth a track starts from (the stated receiver's).
    """

    bands: tuple
    bandwidths_hz: tuple
    start: int

    def __post_init__(self) -> None:
        if not self.bands or len(self.bands) != len(self.bandwidths_hz):
            raise InputError(f"{len(self.bands)} wall-delay sets for {len(self.bandwidths_hz)} bandwidths")
        if not all(isinstance(b, WallDelayMaps) for b in self.bands):
            raise InputError("every bandwidth needs a WallDelayMaps")
        if not 0 <= int(self.start) < len(self.bands):
            raise InputError(f"start must index one of the {len(self.bands)} bandwidths, got {self.start}")
        bw = np.asarray(self.bandwidths_hz, dtype=np.float64)
        if not (np.all(np.isfinite(bw)) and np.all(bw > 0) and np.all(np.diff(bw) > 0)):
            raise InputError(f"bandwidths_hz must be finite, > 0 and increasing, got {self.bandwidths_hz}")
        if len({(b.num_anchors, b.num_hypotheses, b.start, b.factors) for b in self.bands}) != 1:
            raise InputError("every bandwidth needs the same anchors and wall-delay hypotheses")

    @property
    def num_hypotheses(self) -> int:
        return len(self.bands)

    @property
    def num_anchors(self) -> int:
        return self.bands[0].num_anchors

    @property
    def walls(self) -> WallDelayMaps:
        """The stated bandwidth's wall-delay hypotheses (where a track starts)."""
        return self.bands[self.start]

    def hypothesis(self, index: int) -> WallDelayMaps:
        """The wall-delay hypotheses of bandwidth ``index``."""
        return self.bands[int(index)]

    # The seam's protocols, as the starting hypotheses have them.
    def log_pdf(self, xy: np.ndarray, residual_s: np.ndarray, anchors: np.ndarray) -> np.ndarray:
        return self.walls.log_pdf(xy, residual_s, anchors)

    def at_noise_scale(self, scale: float):  # noqa: ANN201
        return self.walls.at_noise_scale(scale)

    def los_and_bias(self, xy: np.ndarray):  # noqa: ANN201
        return self.walls.los_and_bias(xy)

    def detection_probability(self, xy: np.ndarray) -> np.ndarray:
        return self.walls.detection_probability(xy)


@dataclass(frozen=True, eq=False)
class BandMixedMultipath:
    """A multipath term per receiver bandwidth, mixed by the filter's bandwidth share (module doc).

    A :class:`~raytrack.tracking.likelihood.MultipathTerm`. Hard-form terms that share their
    geometry (:meth:`~raytrack.tracking.mpc_likelihood.MultipathLikelihood.shares_geometry`:
    :func:`~raytrack.tracking.reflection_term.at_bandwidth` builds them so) find the visible
    virtual anchors once per epoch and score them in parallel threads (the kernel releases the
    GIL).

    Parameters
    ----------
    terms : tuple of MultipathLikelihood
        One per bandwidth of the filter's :class:`BandMaps`, in its order.
    start : int
        The stated bandwidth's term: the one used without a share.
    """

    terms: tuple["MultipathLikelihood", ...]
    start: int

    def __post_init__(self) -> None:
        if not self.terms:
            raise InputError("BandMixedMultipath needs a term per bandwidth")
        if not 0 <= int(self.start) < len(self.terms):
            raise InputError(f"start must index one of the {len(self.terms)} terms, got {self.start}")
        first = self.terms[self.start]
        shared = all(t.mode == "hard" and first.shares_geometry(t) for t in self.terms)
        object.__setattr__(self, "_shared", shared)

    def epoch_log_likelihood(self, xy: np.ndarray, components: "MultipathComponents", anchors: np.ndarray,
                             band_share: np.ndarray | None = None) -> np.ndarray:
        """``(n,)``: ``log Σ_b π_b p_b(Z | x)`` with ``π = band_share``; the stated term's without one."""
        if band_share is None:
            return self.terms[self.start].epoch_log_likelihood(xy, components, anchors)
        share = np.asarray(band_share, dtype=np.float64).reshape(-1)
        if len(share) != len(self.terms) or not (np.all(share >= 0) and share.sum() > 0):
            raise InputError(f"band_share must hold {len(self.terms)} shares >= 0 with a positive sum, "
                             f"got {share.tolist()}")
        share = share / share.sum()
        used = np.flatnonzero(share > 0)  # a bandwidth with no particle costs nothing
        terms = [self.terms[b] for b in used]
        if self._shared:  # type: ignore[attr-defined]
            geometry = self.terms[self.start].epoch_geometry(xy, anchors)
            if len(terms) == 1:
                ll = [terms[0].score_epoch(geometry, components)]
            else:
                pool = worker_pool("raytrack-bands", max(2, os.cpu_count() or 2))  # one thread per core
                ll = list(pool.map(lambda t: t.score_epoch(geometry, components), terms))
        else:
            ll = [t.epoch_log_likelihood(xy, components, anchors) for t in terms]
        return logsumexp(np.array(ll) + np.log(share[used])[:, None], axis=0)

