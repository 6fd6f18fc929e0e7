"""The walls' excess delay as a parameter of the building, chosen online among a few traced densities.

A penetrated wall delays the first path by its slab's excess group delay; how much depends
on ``√ε_r`` and the thickness, which a map knows to tens of per cent, and a thin-wall
simulator leaves it out. It is one static property of a building, shared by every
through-wall link, so the data identify it: the traced map is built for a few hypotheses
— no wall delay, the marginal over ``f ~ U(0, 1.5)``, the nominal slab
(:data:`~raytrack.simulation.biasmap.WALL_DELAY_HYPOTHESES`) — and the filter starts from
the humble one (the marginal) and moves to a neighbour when that explains a window of
epochs better: the windowed maximum likelihood of :class:`~raytrack.tracking.likelihood.NoiseScaleModel`,
on the hypothesis index (:func:`~raytrack.tracking.adaptation.adapt_wall_index`).

:class:`WallDelayMaps` is the density the measurement model holds; the hypothesis in force
lives in the track's :class:`~raytrack.tracking.measurement.AdaptiveState`. Its LOS and
detection priors are those of the starting hypothesis (the delays barely change which
paths are detected).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raytrack.errors import InputError


@dataclass(frozen=True, slots=True)
class WallDelayModel:
    """How the wall-delay hypothesis moves: windowed maximum likelihood, one step at a time.

    Parameters
    ----------
    forgetting : float
        Step of the scores' moving average, in (0, 1]: 0.02, a window of about 50 epochs,
        twice the noise scale's. The hypothesis is confounded with a drifting estimate over
        a short window; with 0.05 and a dwell of 20 a track on raytrack's own mall moved to
        "no wall delay" while its error grew (RMSE 0.176 m against 0.101 m now) and one on
        Sionna RT's office wandered between all three (0.096 against 0.072 m).
    dwell : int
        Epochs at a hypothesis before the next move (>= 1).
    subsample : int
        Prior particles scored per hypothesis (>= 1).
    margin : float
        A neighbour must beat the hypothesis in force by this much (nats per epoch, in the
        moving average) to take over. 0.1 was tried on Sionna RT's office and did worse
        (0.102 against 0.096 m): the hypothesis is confounded with a drifting estimate, and a
        margin keeps a wrong one as well as a right one.
    """

    forgetting: float = 0.02
    dwell: int = 40
    subsample: int = 512
    margin: float = 0.0

    def __post_init__(self) -> None:
        if not 0.0 < self.forgetting <= 1.0:
            raise InputError(f"wall-delay forgetting must be in (0, 1], got {self.forgetting}")
        if not (np.isfinite(self.margin) and self.margin >= 0.0):
            raise InputError(f"wall-delay margin must be finite and >= 0, got {self.margin}")
        if int(self.dwell) < 1 or int(self.subsample) < 1:
            raise InputError(f"wall-delay dwell and subsample must be >= 1, got {self.dwell}, {self.subsample}")


@dataclass(frozen=True, slots=True)
class WallDelayMaps:
    """Traced densities of one building and set of anchors, one per wall-delay hypothesis.

    Parameters
    ----------
    maps : tuple of TracedBiasMap
        In hypothesis order (neighbours are one step apart).
    factors : tuple of (float, float)
        Each map's uniform wall-delay factor range (``(1, 1)``: the nominal slab).
    start : int
        The hypothesis a track starts from.
    """

    maps: tuple
    factors: tuple
    start: int

    def __post_init__(self) -> None:
        if not self.maps or len(self.maps) != len(self.factors):
            raise InputError(f"{len(self.maps)} maps for {len(self.factors)} wall-delay hypotheses")
        if not 0 <= int(self.start) < len(self.maps):
            raise InputError(f"start must index one of the {len(self.maps)} hypotheses, got {self.start}")
        if len({m.num_anchors for m in self.maps}) != 1:
            raise InputError("every wall-delay hypothesis needs the same anchors")

    @property
    def num_hypotheses(self) -> int:
        return len(self.maps)

    @property
    def num_anchors(self) -> int:
        return int(self.maps[0].num_anchors)

    def hypothesis(self, index: int):  # noqa: ANN201 - a TracedBiasMap
        """The traced density of hypothesis ``index``."""
        return self.maps[int(index)]

    # The seam's protocols, as the starting hypothesis has them.
    def log_pdf(self, xy: np.ndarray, residual_s: np.ndarray, anchors: np.ndarray) -> np.ndarray:
        return self.maps[self.start].log_pdf(xy, residual_s, anchors)

    def at_noise_scale(self, scale: float):  # noqa: ANN201
        return self.maps[self.start].at_noise_scale(scale)

    def los_and_bias(self, xy: np.ndarray):  # noqa: ANN201
        return self.maps[self.start].los_and_bias(xy)

    def detection_probability(self, xy: np.ndarray) -> np.ndarray:
        return self.maps[self.start].detection_probability(xy)
