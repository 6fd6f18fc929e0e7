"""The flat, ragged-free result of a trace: one row per propagation path.

Paths of all receivers of a batch are stacked; ``rx_index`` says whose a row is. Per-
interaction columns are padded to a fixed width (the trace's maximum number of
interactions) with ``-1`` / ``NaN``, so an empty result still has its trailing
dimensions, e.g. ``vertices_m.shape == (0, width, 3)``.

Gain convention (the same as NVIDIA Sionna RT's ``a``): ``gain`` is the complex baseband
amplitude of the path *without* the propagation phase ``exp(-j 2π f τ)``, i.e.
λ/(4π L) × the product of the interactions' Jones matrices × the antenna patterns. The
channel functions (``raytrack.channel``) apply ``exp(-j 2π f τ)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

# The codes of ``Paths.interaction`` (Sionna RT's InteractionType), re-exported here.
from raytrack.em.interactions import INTERACTION_NAMES, NONE, REFLECTION, TRANSMISSION, InteractionType

__all__ = ["INTERACTION_NAMES", "NONE", "REFLECTION", "TRANSMISSION", "InteractionType", "Paths", "concatenate"]


@dataclass(frozen=True, slots=True)
class Paths:
    """Specular (and transmitted) paths between one transmitter and a batch of receivers.

    Attributes
    ----------
    tx_m : (3,) float64
        Transmitter position.
    rx_m : (R, 3) float64
        Receiver positions.
    frequency_hz : float
        Carrier at which the gains were computed.
    rx_index : (N,) int64
        Receiver of each path.
    order : (N,) int64
        Number of specular reflections (0 for a direct path, through walls or not); a
        diffracted path counts its diffraction too: order 1 for TX → edge → RX
        (:mod:`raytrack.tracing.diffraction`), 2 with a reflection before or after the
        edge (:mod:`raytrack.tracing.edge_reflection`); a diffusely scattered path
        (:mod:`raytrack.tracing.scattering`) is order 1.
    interaction : (N, W) int8
        Per-interaction type along the path from TX to RX, as Sionna RT codes it
        (:class:`~raytrack.em.interactions.InteractionType`): ``SPECULAR`` (1, a
        reflection), ``REFRACTION`` (4, a transmission), ``DIFFRACTION`` (8, an edge
        diffraction; its point on the edge in ``vertices_m``), ``DIFFUSE`` (2, diffuse
        scattering off a surface tile; the tile's centre in ``vertices_m``) or ``NONE``
        (0, padding).
    surface : (N, W) int64
        Surface index of each interaction (``-1`` padding).
    material : (N, W) int64
        Material index of each interaction (``-1`` padding).
    vertices_m : (N, W, 3) float64
        Interaction points (``NaN`` padding). TX and RX are not included.
    length_m : (N,) float64
        Geometric length of the polyline TX → interactions → RX.
    delay_s : (N,) float64
        Propagation delay: ``length_m / c`` plus any excess group delay inside
        penetrated slabs (``excess_delay_s``).
    excess_delay_s : (N,) float64
        Delay beyond ``length_m / c`` from travelling slower inside walls (0 for
        paths that cross none).
    gain : (N,) complex128
        Complex amplitude for the trace's antennas and polarisations (see module doc).
    transfer : (N, 2, 2) complex128
        Polarimetric transfer matrix from the TX field in its (θ̂, φ̂) basis at departure
        to the RX field in the (θ̂, φ̂) basis at arrival, including λ/(4πL) (a scattered
        path's instead holds λ/(4π r_i) · S|Γ|√(f_s A cos θ_i)/r_s and its tile's phase,
        :mod:`raytrack.em.scattering`).
    aod_theta_rad, aod_phi_rad : (N,) float64
        Direction of departure at TX (zenith, azimuth).
    aoa_theta_rad, aoa_phi_rad : (N,) float64
        Direction of arrival at RX, pointing from RX back along the incoming ray.
    los : (N,) bool
        Direct path with no interaction at all.
    num_transmissions : (N,) int64
        Walls penetrated (each physical wall once, solid or thin).
    virtual_tx_m : (N, 3) float64
        The last image of the transmitter: for a path of pure reflections the last leg is
        the straight line from it, so ``length_m == |rx - virtual_tx_m|``.
    delay_gradient_s_m : (N, 3) float64
        ∂ delay / ∂ rx position (analytic: unit vector from the virtual TX, over c).
    reflection_residual_rad : (N,) float64
        Largest |angle of incidence − angle of reflection| over the path's reflections:
        zero by construction, reported as a check (0 for a scattered path: no law to check).
    """

    tx_m: np.ndarray
    rx_m: np.ndarray
    frequency_hz: float
    rx_index: np.ndarray
    order: np.ndarray
    interaction: np.ndarray
    surface: np.ndarray
    material: np.ndarray
    vertices_m: np.ndarray
    length_m: np.ndarray
    delay_s: np.ndarray
    excess_delay_s: np.ndarray
    gain: np.ndarray
    transfer: np.ndarray
    aod_theta_rad: np.ndarray
    aod_phi_rad: np.ndarray
    aoa_theta_rad: np.ndarray
    aoa_phi_rad: np.ndarray
    los: np.ndarray
    num_transmissions: np.ndarray
    virtual_tx_m: np.ndarray
    delay_gradient_s_m: np.ndarray
    reflection_residual_rad: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.rx_index)
        w = np.shape(self.interaction)[1] if np.ndim(self.interaction) == 2 else -1
        expected = {
            "order": (n,), "interaction": (n, w), "surface": (n, w), "material": (n, w),
            "vertices_m": (n, w, 3), "length_m": (n,), "delay_s": (n,), "excess_delay_s": (n,),
            "gain": (n,), "transfer": (n, 2, 2), "aod_theta_rad": (n,), "aod_phi_rad": (n,),
            "aoa_theta_rad": (n,), "aoa_phi_rad": (n,), "los": (n,), "num_transmissions": (n,),
            "virtual_tx_m": (n, 3), "delay_gradient_s_m": (n, 3), "reflection_residual_rad": (n,),
        }
        for name, shape in expected.items():
            if np.shape(getattr(self, name)) != shape:
                raise ValueError(f"Paths.{name} must have shape {shape}, got {np.shape(getattr(self, name))}")
        if np.shape(self.tx_m) != (3,) or np.ndim(self.rx_m) != 2 or np.shape(self.rx_m)[1] != 3:
            raise ValueError("Paths.tx_m must be (3,) and rx_m (R, 3)")

    def __len__(self) -> int:
        return len(self.rx_index)

    @property
    def num_rx(self) -> int:
        return int(len(self.rx_m))

    @property
    def width(self) -> int:
        """Padded number of interactions per path."""
        return int(self.interaction.shape[1])

    @property
    def power(self) -> np.ndarray:
        """``(N,)`` path power |gain|² (linear, relative to transmit power)."""
        return np.abs(self.gain) ** 2

    @property
    def peak_power(self) -> np.ndarray:
        """``(R,)`` each receiver's strongest path power |gain|² (0 where no path arrives)."""
        out = np.zeros(self.num_rx)
        np.maximum.at(out, self.rx_index, self.power)
        return out

    def select(self, mask: np.ndarray) -> "Paths":
        """The paths where ``mask`` (boolean or integer index over N) holds."""
        idx = np.asarray(mask)
        fields = {name: getattr(self, name) for name in self.__dataclass_fields__}
        for name in ("tx_m", "rx_m", "frequency_hz"):
            fields.pop(name)
        return Paths(
            tx_m=self.tx_m, rx_m=self.rx_m, frequency_hz=self.frequency_hz,
            **{name: value[idx] for name, value in fields.items()},
        )

    def receiver_rows(self, num_rx: int | None = None) -> list[np.ndarray]:
        """Each receiver's path indices (``num_rx`` receivers, default :attr:`num_rx`), in path order."""
        order = np.argsort(self.rx_index, kind="stable")
        bounds = np.searchsorted(self.rx_index[order], np.arange((self.num_rx if num_rx is None else int(num_rx)) + 1))
        return [order[a:b] for a, b in zip(bounds[:-1], bounds[1:])]

    def for_rx(self, rx: int) -> "Paths":
        """Paths of receiver ``rx`` only (``rx_m`` is kept whole)."""
        return self.select(self.rx_index == rx)

    def on_receivers(self, rx_m: np.ndarray, index: np.ndarray) -> "Paths":
        """These paths, traced to ``rx_m[index]``, as paths to all of ``rx_m`` (R, 3)."""
        return replace(self, rx_m=np.asarray(rx_m, dtype=np.float64),
                       rx_index=np.asarray(index, dtype=np.int64)[self.rx_index])

    def sorted(self) -> "Paths":
        """Sorted by receiver, then delay (a canonical order for comparisons)."""
        return self.select(np.lexsort((self.delay_s, self.rx_index)))

    def interaction_points(self, i: int) -> np.ndarray:
        """``(k + 2, 3)`` polyline of path ``i``: TX, its interaction points, RX."""
        valid = self.interaction[i] != NONE
        return np.vstack([self.tx_m, self.vertices_m[i][valid], self.rx_m[self.rx_index[i]]])

    @staticmethod
    def empty(tx_m: np.ndarray, rx_m: np.ndarray, frequency_hz: float, width: int) -> "Paths":
        """A result with no path that keeps every trailing dimension."""
        z = np.zeros(0)
        return Paths(
            tx_m=np.asarray(tx_m, dtype=np.float64), rx_m=np.asarray(rx_m, dtype=np.float64).reshape(-1, 3),
            frequency_hz=float(frequency_hz), rx_index=np.zeros(0, np.int64), order=np.zeros(0, np.int64),
            interaction=np.zeros((0, width), np.int8), surface=np.zeros((0, width), np.int64),
            material=np.zeros((0, width), np.int64), vertices_m=np.zeros((0, width, 3)),
            length_m=z, delay_s=z, excess_delay_s=z, gain=np.zeros(0, np.complex128),
            transfer=np.zeros((0, 2, 2), np.complex128), aod_theta_rad=z, aod_phi_rad=z,
            aoa_theta_rad=z, aoa_phi_rad=z, los=np.zeros(0, bool), num_transmissions=np.zeros(0, np.int64),
            virtual_tx_m=np.zeros((0, 3)), delay_gradient_s_m=np.zeros((0, 3)), reflection_residual_rad=z,
        )


def concatenate(parts: Sequence[Paths]) -> Paths:
    """One :class:`Paths` of several traces of the same TX, receivers and carrier.

    E.g. the specular paths of :func:`raytrack.tracing.trace` and the diffracted paths of
    :func:`raytrack.tracing.diffraction.trace_diffraction`. Interaction columns are padded
    to the widest part; the result is :meth:`Paths.sorted` (by receiver, then delay).

    Raises
    ------
    ValueError
        No parts, or parts of different transmitters, receivers or carriers.
    """
    parts = list(parts)
    if not parts:
        raise ValueError("concatenate needs at least one Paths")
    first = parts[0]
    for i, p in enumerate(parts[1:], start=1):
        if not (np.array_equal(p.tx_m, first.tx_m) and np.array_equal(p.rx_m, first.rx_m)
                and p.frequency_hz == first.frequency_hz):
            raise ValueError(f"concatenate: part {i} has another tx_m, rx_m or frequency_hz than part 0")
    w = max(p.width for p in parts)
    pad = {"interaction": 0, "surface": -1, "material": -1, "vertices_m": np.nan}
    fields = {}
    for name in first.__dataclass_fields__:
        if name in ("tx_m", "rx_m", "frequency_hz"):
            continue
        cols = []
        for p in parts:
            v = getattr(p, name)
            if name in pad and p.width < w:
                shape = (len(p), w - p.width) + v.shape[2:]
                v = np.concatenate([v, np.full(shape, pad[name], dtype=v.dtype)], axis=1)
            cols.append(v)
        fields[name] = np.concatenate(cols)
    return Paths(tx_m=first.tx_m, rx_m=first.rx_m, frequency_hz=first.frequency_hz, **fields).sorted()
