"""What a trace left out: per reflection order, whether the image budget cut it and where.

The image-source tree grows like S^k; past ``max_images`` the tracer keeps the images
whose paths could be shortest and cuts the rest (:mod:`raytrack.tracing.images`). A
cut order is then exact up to a path length: every path of that order shorter than
``complete_below_m`` is traced, and what may be missing is longer (so weaker, by at
least the free-space loss of that length). This record says so per order, for the
receivers of a trace, instead of a result silently lacking an order.

An order too large to enumerate at all (a city's) takes its candidate sequences from rays
shot from the transmitter (:mod:`raytrack.tracing.proposals`): its paths are exact, its
set sampled, and the record names it as such (``rays``), never as complete.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raytrack.tracing.images import ImageTree


@dataclass(frozen=True, slots=True)
class Completeness:
    """Per reflection order k = 1..K of one trace.

    Attributes
    ----------
    max_images : int
        The image budget of the trace.
    images : (K,) int64
        Images (candidate reflection sequences) traced.
    cut : (K,) int64
        Images generated and left out.
    unexpanded : (K,) int64
        Images of order k − 1 whose children were never generated (not in ``cut``).
    complete_below_m : (K,) float64
        Every path of order k shorter than this is in the result; ``inf`` where the
        order is complete.
    num_rx : int
        Receivers of the trace; the bound holds for each of them.
    rays : (K,) int64 or None
        Rays that proposed the order's sequences, 0 where it was enumerated (None: all
        enumerated). A proposed order's ``complete_below_m`` is 0: no length is guaranteed.
    """

    max_images: int
    images: np.ndarray
    cut: np.ndarray
    unexpanded: np.ndarray
    complete_below_m: np.ndarray
    num_rx: int
    rays: np.ndarray | None = None

    def __post_init__(self) -> None:
        k = len(self.images)
        if self.rays is None:
            object.__setattr__(self, "rays", np.zeros(k, dtype=np.int64))
        for name in ("cut", "unexpanded", "complete_below_m", "rays"):
            if len(getattr(self, name)) != k:
                raise ValueError(f"Completeness.{name} has {len(getattr(self, name))} orders, images has {k}")

    @property
    def complete(self) -> np.ndarray:
        """``(K,) bool``: nothing of that order was left out."""
        return np.isinf(self.complete_below_m)

    @property
    def is_complete(self) -> bool:
        return bool(self.complete.all())

    @property
    def incomplete_orders(self) -> tuple[int, ...]:
        return tuple(int(k) + 1 for k in np.flatnonzero(~self.complete))

    def rx_incomplete(self) -> np.ndarray:
        """``(num_rx, K) bool``: whether receiver r's order-k paths may be incomplete."""
        return np.broadcast_to(~self.complete, (self.num_rx, len(self.images))).copy()

    def describe(self) -> str:
        """One line per incomplete order, or that every order is complete."""
        if self.is_complete:
            return f"all {len(self.images)} reflection orders complete ({int(self.images.sum())} images)"
        lines = []
        for k in self.incomplete_orders:
            i = k - 1
            if self.rays[i]:
                lines.append(f"order {k} SAMPLED: {self.images[i]} surface sequences proposed by {self.rays[i]} "
                             f"rays from the transmitter (too many to enumerate), {self.cut[i]} cut; each path found "
                             "is exact, a path that no ray followed may be missing for any receiver")
                continue
            extra = f", {self.unexpanded[i]} order-{k - 1} images not expanded" if self.unexpanded[i] else ""
            lines.append(f"order {k} INCOMPLETE (max_images={self.max_images}): {self.images[i]} images traced, "
                         f"{self.cut[i]} cut{extra}; paths of order {k} longer than "
                         f"{self.complete_below_m[i]:.3f} m may be missing for every receiver")
        return "\n".join(lines)


def completeness_of(tree: ImageTree | None, max_images: int, num_rx: int) -> Completeness:
    """The record of a trace over ``tree`` (None: direct paths only, nothing to cut)."""
    if tree is None:
        empty = np.zeros(0, dtype=np.int64)
        return Completeness(int(max_images), empty, empty, empty, np.zeros(0), int(num_rx))
    return Completeness(
        max_images=int(max_images), images=np.array([len(i) for i in tree.images], dtype=np.int64),
        cut=tree.cut.copy(), unexpanded=tree.unexpanded.copy(), complete_below_m=tree.complete_below_m.copy(),
        num_rx=int(num_rx), rays=None if tree.rays is None else tree.rays.copy(),
    )
