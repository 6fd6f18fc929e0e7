"""Measurements a real receiver would report along a trajectory, from the ray tracer.

For each anchor the tracer finds every path to every truth position (one batch per
anchor: the image tree of the anchor is built once); the channel stage then detects
the first path on the noisy band-limited CIR (so the NLOS bias comes from the physics)
and sums the received power for the RSS. The link budget sets the noise:

    N = k T B F / G_p          (thermal noise, noise figure F, processing gain G_p)
    SNR of a path = P_tx |a|² / N

with the transmitter at ``tx_power_dbm``. Reciprocity lets the anchor act as the
transmitter in the trace.

With ``multipath=True`` every CIR is also made on its own (the traced paths of each epoch
and anchor, :func:`~raytrack.channel.cir.band_limited_cir`, the same raised-cosine pulse
and noise power as the first-path detector) and its multipath components extracted
(:func:`~raytrack.channel.mpc.extract_mpc`); the noise of that CIR is a draw of its own,
so the components and the first-path TOA of one link are not the same realisation.

Doppler (:func:`measure_doppler`): the receiver measures the shift of the path it
detected first, not of the direct path. Per link, that is the traced path whose delay is
nearest the detected TOA; its shift is :func:`raytrack.channel.doppler.doppler_hz` with
the walls' slabs for the tag's true velocity (the anchors are static), plus Gaussian
noise of ``sigma_hz``. A through-wall direct path keeps (nearly) the direct path's shift;
a reflection detected first gives its own, which a tracker's direct-path model must
treat as an outlier. No TOA detected: no shift (NaN).

:data:`DOPPLER_SIGMA_HZ` is the shift noise of a receiver that compares the phase of the
first-path tap between two frames Δt = 10 ms apart: with the phase noise of a tap at SNR
ρ, σ_φ = 1/√(2ρ) rad, per frame,

    σ_f = √2 σ_φ / (2π Δt) = 1 / (2π Δt √ρ),                                     (3)

2.8 Hz at ρ = 15 dB; it is unambiguous while |f_D| < 1/(2Δt) = 50 Hz, a radial speed of
2.3 m/s at 6.5 GHz (λ = 4.6 cm, 1 m/s ↔ 21.7 Hz).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from raytrack.channel.cir import band_limited_cir
from raytrack.channel.doppler import Slabs, doppler_hz
from raytrack.channel.mpc import MultipathComponents, add_receiver_noise, extract_mpc
from raytrack.channel.rss import rss_dbm
from raytrack.channel.toa import measure_toa, toa_labels
from raytrack.constants import BOLTZMANN_J_K
from raytrack.errors import InputError
from raytrack.geometry.building import Building
from raytrack.tracing import Paths, Tracer, TraceConfig
from raytrack.tracing.tracer import is_diffraction_mode

DOPPLER_SIGMA_HZ = 3.0
"""Doppler measurement noise (Hz): eq. (3) of the module doc at a first-path SNR of 15 dB, 10 ms apart."""


@dataclass(frozen=True, slots=True)
class RadioConfig:
    """The radio link: UWB channel 5 defaults (6.5 GHz, 500 MHz, −41.3 dBm/MHz).

    Parameters
    ----------
    frequency_hz : float or None
        Carrier (None: the map's).
    bandwidth_hz : float
    max_order : int
        Reflections traced.
    tx_power_dbm : float
        EIRP of the transmitter over the band.
    noise_figure_db : float
    processing_gain_db : float
        Coherent integration of the preamble (e.g. 1024 symbols ≈ 30 dB).
    temperature_k : float
    shadowing_sigma_db : float
        Log-normal shadowing added to RSS (not to TOA).
    detection : {"threshold", "leading_edge"}
    threshold_db : float
        First-path threshold below the strongest sample.
    transmission : {"direct", "all", "none"}
    toa_jitter_s : float
        Extra zero-mean Gaussian TOA noise (clock and processing jitter of a real
        receiver) added to every detected arrival.
    diffraction : bool or "shadow"
        Also trace the edge-diffracted paths (``TraceConfig.diffraction``), so that a
        first arrival around a corner may be a diffracted one; ``"shadow"`` (the default)
        only to the receivers in a wall's shadow (the direct path missing or 10 dB down),
        where it can be (``TraceConfig.diffraction``): on the bundled maps the detected
        first arrival then differs from a trace to every receiver at 0.6–2.3 % of links
        (1.9–8.4 % without diffraction) for a fifth to a half of the cost
        (``benchmarks/bench_diffraction_shadow.py``).
    scattering : bool
        Also trace the diffusely scattered paths off rough surfaces
        (``TraceConfig.scattering``: TX → surface tile → RX, interaction code 2, and
        √(1 − S²) of every reflection off a rough surface), so that the dense tail of
        the CIR, its RSS and a scattered first arrival come from the physics. Off by
        default.
    scattering_coefficient : float or None
        With ``scattering``, S in [0, 1] for every material instead of each material's
        own ``scattering_coefficient`` (None: the materials', 0 unless a map sets it).
    scattering_tile_m : float
        Side of the square tiles the rough surfaces are cut into (m), > 0.
    """

    frequency_hz: float | None = None
    bandwidth_hz: float = 500e6
    max_order: int = 2
    tx_power_dbm: float = -14.3
    noise_figure_db: float = 6.0
    processing_gain_db: float = 30.0
    temperature_k: float = 290.0
    shadowing_sigma_db: float = 2.0
    detection: str = "threshold"
    threshold_db: float = 12.0
    transmission: str = "direct"
    toa_jitter_s: float = 0.0
    diffraction: bool | str = "shadow"
    scattering: bool = False
    scattering_coefficient: float | None = None
    scattering_tile_m: float = 0.5

    def __post_init__(self) -> None:
        if not is_diffraction_mode(self.diffraction):
            raise InputError(f"radio diffraction must be True, False or 'shadow', got {self.diffraction!r}")
        if not isinstance(self.scattering, (bool, np.bool_)):
            raise InputError(f"radio scattering must be True or False, got {self.scattering!r}")
        s = self.scattering_coefficient
        if s is not None and (isinstance(s, bool) or not isinstance(s, (int, float, np.integer, np.floating))
                              or not 0.0 <= s <= 1.0):
            raise InputError(f"radio scattering_coefficient must be None or a number in [0, 1], got {s!r}")
        t = self.scattering_tile_m
        if isinstance(t, bool) or not isinstance(t, (int, float, np.integer, np.floating)) \
                or not (math.isfinite(t) and t > 0):
            raise InputError(f"radio scattering_tile_m must be a finite number of m > 0, got {t!r}")

    def trace_fields(self) -> dict:
        """The :class:`~raytrack.tracing.TraceConfig` fields this radio decides for every trace.

        Passed as per-call overrides too (``tracer.trace(..., **radio.trace_fields())``), so
        that a tracer handed in, built for another radio, still traces what this one asks.
        """
        return {"diffraction": self.diffraction, "scattering": self.scattering,
                "scattering_coefficient": self.scattering_coefficient, "scattering_tile_m": self.scattering_tile_m}

    def trace_config(self) -> TraceConfig:
        """A :class:`~raytrack.tracing.TraceConfig` of this radio's order, carrier and trace fields."""
        return TraceConfig(max_order=self.max_order, frequency_hz=self.frequency_hz,
                           transmission=self.transmission, **self.trace_fields())  # type: ignore[arg-type]

    def noise_power_relative(self) -> float:
        """Noise power per sample relative to the transmit power (the unit of |gain|²)."""
        n_w = BOLTZMANN_J_K * self.temperature_k * self.bandwidth_hz * 10 ** (self.noise_figure_db / 10)
        n_w /= 10 ** (self.processing_gain_db / 10)
        p_tx_w = 10 ** ((self.tx_power_dbm - 30.0) / 10)
        return n_w / p_tx_w


@dataclass(frozen=True)
class Measurements:
    """Per epoch and anchor: what the receiver reports and the ground truth behind it.

    Attributes
    ----------
    time_s : (T,) float64
    anchor_ids : tuple of str, length M
    anchors_m : (M, 3) float64
    toa_s : (T, M) float64, NaN where no first path was detected
    rss_dbm : (T, M) float64, NaN where no path arrives
    los : (T, M) bool — a line-of-sight path exists
    distance_m : (T, M) float64 — true anchor–target distance
    first_path_excess_delay_s : (T, M) float64 — earliest path delay − d/c
    walls_crossed : (T, M) int64 — walls on the direct segment (−1: no direct path)
    snr_db : (T, M) float64 — SNR of the detected first path
    paths : tuple of Paths, length M — every traced path (anchor as TX, epochs as RX)
    components : MultipathComponents or None — the multipath components of every CIR,
        ``cir_index = epoch × M + anchor`` (None unless asked for)
    doppler_hz : (T, M) float64 or None — measured Doppler shift of each link's first
        detected path, NaN where no TOA was detected (None unless :func:`measure_doppler`
        added it)
    """

    time_s: np.ndarray
    anchor_ids: tuple
    anchors_m: np.ndarray
    toa_s: np.ndarray
    rss_dbm: np.ndarray
    los: np.ndarray
    distance_m: np.ndarray
    first_path_excess_delay_s: np.ndarray
    walls_crossed: np.ndarray
    snr_db: np.ndarray
    paths: tuple = field(repr=False)
    components: MultipathComponents | None = field(default=None, repr=False)
    doppler_hz: np.ndarray | None = field(default=None, repr=False)

    @property
    def num_epochs(self) -> int:
        return len(self.time_s)

    @property
    def nlos_bias_s(self) -> np.ndarray:
        from raytrack.constants import SPEED_OF_LIGHT_M_S

        return self.toa_s - self.distance_m / SPEED_OF_LIGHT_M_S


def simulate_measurements(
    building: Building,
    time_s: np.ndarray,
    positions_m: np.ndarray,
    rng: np.random.Generator,
    *,
    radio: RadioConfig | None = None,
    anchors: tuple | None = None,
    tracers: dict | None = None,
    multipath: bool = False,
) -> Measurements:
    """TOA and RSS of every anchor at every truth position.

    Parameters
    ----------
    building : Building
    time_s : (T,) float64
    positions_m : (T, 3) float64
        Target antenna positions.
    rng : numpy.random.Generator
        Receiver noise and shadowing.
    radio : RadioConfig
    anchors : tuple of Anchor, optional
        Default: the building's.
    tracers : dict, optional
        ``{anchor_id: Tracer}`` to reuse (their image trees are cached per anchor).
    multipath : bool
        Also extract the multipath components of every CIR (``Measurements.components``).
    """
    radio = radio or RadioConfig()
    anchors = tuple(anchors if anchors is not None else building.anchors)
    if not anchors:
        raise InputError(f"{building.name}: no anchors to measure from (add [[anchors]] to its sidecar)")
    pos = np.asarray(positions_m, dtype=np.float64)
    T, M = len(time_s), len(anchors)
    if pos.shape != (T, 3):
        raise InputError(f"positions_m must be ({T}, 3), got {pos.shape}")
    cfg = radio.trace_config()
    noise = radio.noise_power_relative()
    out = {k: np.zeros((T, M)) for k in ("toa", "rss", "dist", "excess", "snr")}
    los = np.zeros((T, M), dtype=bool)
    walls = np.zeros((T, M), dtype=np.int64)
    all_paths: list[Paths] = []
    found: list[MultipathComponents] = []
    for m, anchor in enumerate(anchors):
        tracer = (tracers or {}).get(anchor.id) or Tracer(building, cfg)
        paths = tracer.trace(anchor.position_m, pos, **radio.trace_fields())  # the radio decides, not the tracer
        all_paths.append(paths)
        toa = measure_toa(paths, T, bandwidth_hz=radio.bandwidth_hz, rng=rng, noise_power=noise,
                          method=radio.detection, threshold_db=radio.threshold_db)  # type: ignore[arg-type]
        labels = toa_labels(paths)
        rss = rss_dbm(paths, T, radio.tx_power_dbm, shadowing_sigma_db=radio.shadowing_sigma_db, rng=rng)
        jitter = rng.normal(0.0, radio.toa_jitter_s, T) if radio.toa_jitter_s > 0 else 0.0
        out["toa"][:, m] = toa.toa_s + jitter
        out["rss"][:, m] = np.where(np.isfinite(rss), rss, np.nan)
        out["dist"][:, m] = labels.distance_m
        out["excess"][:, m] = labels.first_path_excess_delay_s
        out["snr"][:, m] = toa.first_path_snr_db
        los[:, m] = labels.los
        walls[:, m] = labels.walls_crossed
        if multipath:
            found.append(link_components(paths, T, radio, noise, rng))
    components = None
    if multipath:  # epoch-major CIR numbering, as in an MPC file
        cir = np.concatenate([c.cir_index * M + m for m, c in enumerate(found)])
        order = np.argsort(cir, kind="stable")
        cat = {k: np.concatenate([getattr(c, k) for c in found])[order]
               for k in ("delay_s", "amplitude", "delay_sigma_s", "snr_db")}
        components = MultipathComponents(cir_index=cir[order], num_cirs=T * M, **cat)
    return Measurements(
        time_s=np.asarray(time_s, dtype=np.float64), anchor_ids=tuple(a.id for a in anchors),
        anchors_m=np.stack([a.position_m for a in anchors]), toa_s=out["toa"], rss_dbm=out["rss"], los=los,
        distance_m=out["dist"], first_path_excess_delay_s=out["excess"], walls_crossed=walls, snr_db=out["snr"],
        paths=tuple(all_paths), components=components,
    )


def first_path_doppler_hz(paths: Paths, toa_s: np.ndarray, velocity_m_s: np.ndarray,
                          slabs: Slabs | None = None) -> np.ndarray:
    """The noise-free Doppler shift of the path each receiver detected first (module doc).

    Parameters
    ----------
    paths : Paths
        One anchor's trace (anchor as the static transmitter, epochs as receivers).
    toa_s : (R,) float64
        Detected TOA per receiver, NaN = none.
    velocity_m_s : (R, 3) float64
        The tag's velocity at each receiver position.
    slabs : Slabs, optional
        The walls' slabs (the exact shift of a through-wall path, eq. 2 of
        :mod:`raytrack.channel.doppler`).

    Returns
    -------
    (R,) float64
        Hz, positive when the path shortens; NaN where nothing was detected or no path arrives.
    """
    toa = np.asarray(toa_s, dtype=np.float64).reshape(-1)
    r = paths.num_rx
    if len(toa) != r:
        raise InputError(f"toa_s must have one entry per receiver ({r}), got {len(toa)}")
    shift = doppler_hz(paths, np.zeros(3), velocity_m_s, slabs=slabs)
    out = np.full(r, np.nan)
    if len(paths) == 0:
        return out
    # per receiver, the path nearest the detected TOA: sort by (receiver, |delay − toa|), take each first
    gap = np.abs(paths.delay_s - toa[paths.rx_index])
    order = np.lexsort((gap, paths.rx_index))
    rx_sorted = paths.rx_index[order]
    first = order[np.r_[True, rx_sorted[1:] != rx_sorted[:-1]]]
    seen = np.isfinite(toa[paths.rx_index[first]])
    out[paths.rx_index[first[seen]]] = shift[first[seen]]
    return out


def measure_doppler(meas: Measurements, building: Building, velocity_m_s: np.ndarray, sigma_hz: float,
                    rng: np.random.Generator) -> np.ndarray:
    """``(T, M)`` measured Doppler shift of each link's first detected path, plus N(0, σ²) noise (module doc).

    Parameters
    ----------
    meas : Measurements
        Its traced paths and detected TOAs.
    building : Building
        The walls the paths were traced through (their slabs).
    velocity_m_s : (T, 3) float64
        The tag's true velocity per epoch.
    sigma_hz : float
        Standard deviation of the measurement noise (e.g. :data:`DOPPLER_SIGMA_HZ`).
    rng : numpy.random.Generator
        The noise; one ``(T, M)`` draw whatever is detected.

    Returns
    -------
    (T, M) float64
        Hz, NaN where no TOA was detected.
    """
    if not (np.isfinite(sigma_hz) and sigma_hz > 0):
        raise InputError(f"sigma_hz must be a finite number > 0, got {sigma_hz!r}")
    vel = np.asarray(velocity_m_s, dtype=np.float64)
    if vel.shape != (meas.num_epochs, 3):
        raise InputError(f"velocity_m_s must be ({meas.num_epochs}, 3), got {vel.shape}")
    slabs = {f: Slabs.of_building(building, f) for f in {p.frequency_hz for p in meas.paths}}
    clean = np.column_stack([first_path_doppler_hz(p, meas.toa_s[:, m], vel, slabs[p.frequency_hz])
                             for m, p in enumerate(meas.paths)])
    return clean + rng.normal(0.0, sigma_hz, clean.shape)


def link_components(paths: Paths, num_rx: int, radio: RadioConfig, noise_power: float,
                    rng: np.random.Generator) -> MultipathComponents:
    """The multipath components of each receiver's noisy band-limited CIR (``cir_index`` = receiver).

    The CIR is the first-path detector's (raised cosine, roll-off 0.5, sampled at 2B) with
    in-band noise of ``noise_power`` per sample, extracted with the default false-alarm rule;
    components before time zero are dropped.
    """
    cir = band_limited_cir(paths, bandwidth_hz=radio.bandwidth_hz, pulse="raised_cosine", rolloff=0.5,
                           num_rx=num_rx)
    found = extract_mpc(add_receiver_noise(cir, noise_power, rng), noise_power)
    # the record starts a pulse tail before time zero: a component there is noise, as a
    # receiver that knows the transmit time would discard it
    keep = found.delay_s >= 0.0
    return MultipathComponents(found.cir_index[keep], found.delay_s[keep], found.amplitude[keep],
                               found.delay_sigma_s[keep], found.snr_db[keep], found.num_cirs)
