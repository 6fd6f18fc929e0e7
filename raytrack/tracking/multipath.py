"""One epoch of multipath components, as a filter takes it, and the split of a run into epochs.

A :class:`MultipathEpoch` is the components of the CIRs one epoch reported and the anchor
of each CIR; the filter's :class:`~raytrack.tracking.likelihood.MultipathTerm` scores them.
Which of the two weighs the direct path is the epoch's ``first_paths``: ``"replaced"`` —
the term covers it and the first-path TOA of those anchors is left out for that epoch;
``"kept"`` — the filter's first-path density keeps it and the term adds the reflections
only (:class:`~raytrack.tracking.mpc_likelihood.MultipathLikelihood` with
``first_path="explained"``). :func:`split_epochs` cuts a run's components, flat with
``cir_index = epoch × M + anchor`` (an MPC file, :func:`raytrack.channel.mpc.read_mpc`,
and the simulator's :class:`~raytrack.simulation.measurements.Measurements` both use this),
into epochs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from raytrack.errors import InputError

if TYPE_CHECKING:  # importing raytrack.channel loads the tracer: the trackers need only the type
    from raytrack.channel.mpc import MultipathComponents


@dataclass(frozen=True, slots=True)
class MultipathEpoch:
    """The multipath components of one epoch.

    Attributes
    ----------
    components : MultipathComponents
        ``cir_index`` 0..C−1, one CIR per entry of ``anchors``.
    anchors : (C,) int64
        The anchor (index into the filter's anchors) of each CIR; each at most once.
    first_paths : {"replaced", "kept"}
        Whether the term replaces these anchors' first-path TOA or adds to it (module doc).
    """

    components: MultipathComponents
    anchors: np.ndarray
    first_paths: Literal["replaced", "kept"] = "replaced"

    def __post_init__(self) -> None:
        idx = np.asarray(self.anchors, dtype=np.int64).reshape(-1)
        if len(idx) != self.components.num_cirs:
            raise InputError(f"MultipathEpoch: {len(idx)} anchors for {self.components.num_cirs} CIRs")
        if len(idx) and (idx.min() < 0 or len(np.unique(idx)) != len(idx)):
            raise InputError(f"MultipathEpoch: anchors must be distinct indices >= 0, got {idx.tolist()}")
        if self.first_paths not in ("replaced", "kept"):
            raise InputError(f"MultipathEpoch: first_paths must be 'replaced' or 'kept', got {self.first_paths!r}")
        object.__setattr__(self, "anchors", idx)

    def without_first_paths(self, toa_s: np.ndarray) -> np.ndarray:
        """The TOAs the filter's first-path density still weighs (a copy of ``toa_s (M,)``): NaN for the
        anchors whose CIRs this epoch carries when the term replaces them, all of them when ``"kept"``."""
        toa = np.array(toa_s, dtype=np.float64).reshape(-1)
        if len(self.anchors) and self.anchors.max() >= len(toa):
            raise InputError(f"MultipathEpoch names anchor {int(self.anchors.max())} of {len(toa)}")
        if self.first_paths == "replaced":
            toa[self.anchors] = np.nan
        return toa


def split_epochs(components: MultipathComponents, num_epochs: int, num_anchors: int,
                 first_paths: Literal["replaced", "kept"] = "replaced") -> list[MultipathEpoch]:
    """Cut flat components with ``cir_index = epoch × M + anchor`` into one :class:`MultipathEpoch` per epoch.

    Every anchor has a CIR in every epoch (one with no component: all its expected
    components missed).

    Parameters
    ----------
    components : MultipathComponents
        ``num_cirs = num_epochs × num_anchors``.
    num_epochs, num_anchors : int
    first_paths : {"replaced", "kept"}
        Of every epoch (:class:`MultipathEpoch`).
    """
    from raytrack.channel.mpc import MultipathComponents

    e, m = int(num_epochs), int(num_anchors)
    if components.num_cirs != e * m:
        raise InputError(f"components cover {components.num_cirs} CIRs, not {e} epochs x {m} anchors")
    order = np.argsort(components.cir_index, kind="stable")
    cir = components.cir_index[order]
    bounds = np.searchsorted(cir, np.arange(e + 1) * m)
    anchors = np.arange(m, dtype=np.int64)
    out = []
    for k in range(e):
        sl = order[bounds[k]:bounds[k + 1]]
        out.append(MultipathEpoch(
            MultipathComponents(components.cir_index[sl] - k * m, components.delay_s[sl], components.amplitude[sl],
                                components.delay_sigma_s[sl], components.snr_db[sl], m), anchors, first_paths))
    return out
