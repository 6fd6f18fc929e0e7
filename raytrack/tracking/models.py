"""The one factory of measurement models: which likelihood a tracker weighs hypotheses with.

``likelihood`` names the TOA density:

* ``"traced"`` — the traced first-arrival density of the map
  (:class:`~raytrack.tracking.tracedmap.TracedBiasMap`): per hypothesis, the bias the
  receiver itself would report there; also the LOS prior and, with ``missed=True``, the
  detection prior that makes a missing TOA evidence.
* ``"floorplan"`` — the LOS/NLOS mixture with the floor plan's geometric line of sight
  per hypothesis (:class:`~raytrack.tracking.los.FloorPlanLos`).
* ``"mixture"`` — the map-free LOS/NLOS mixture.

``robust=True`` mixes the adaptive uniform outlier component into the density (any
kind; it needs no map), so a world that differs from the map costs a bounded amount. With
the traced density it also lets the timing noise's scale adapt
(:class:`~raytrack.tracking.likelihood.NoiseScaleModel`), so a receiver noisier or quieter
than the map assumed keeps the filter's spread honest. The map-free mixtures keep their σ:
with a fixed LOS share their NLOS part explains the spread of positive residuals, so the
likelihood's best σ is narrower than the LOS noise and the spread would be overconfident
(measured: 95 % coverage 0.92 → 0.60 on the office, RMSE unchanged).

:func:`make_multipath_likelihood` is the factory of the multipath term
(:class:`~raytrack.tracking.mpc_likelihood.MultipathLikelihood`): the floor plan's
reflectors and order-1 virtual anchors of the tracker's anchors, built once, with the
receiver's bandwidth setting the model's delay error.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

import numpy as np

from raytrack.errors import InputError
from raytrack.tracking.constraints import WallMap
from raytrack.tracking.likelihood import MissedDetectionModel, NoiseScaleModel, OutlierModel
from raytrack.tracking.los import FloorPlanLos
from raytrack.tracking.measurement import MeasurementModel
from raytrack.tracking.noise import RssModel, ToaModel
from raytrack.tracking.tracedmap import TracedBiasMap

if TYPE_CHECKING:
    from raytrack.geometry.floorplan import FloorPlan
    from raytrack.tracking.mpc_likelihood import MultipathLikelihood

LikelihoodKind = Literal["traced", "floorplan", "mixture"]
LIKELIHOODS: tuple[str, ...] = ("traced", "floorplan", "mixture")


def make_measurement_model(
    anchors_m: np.ndarray,
    height_m: float,
    toa: ToaModel,
    *,
    likelihood: LikelihoodKind = "mixture",
    traced_map: TracedBiasMap | None = None,
    wall_map: WallMap | None = None,
    rss: RssModel | None = None,
    robust: bool = True,
    missed: bool = True,
    outlier: OutlierModel | None = None,
    missed_model: MissedDetectionModel | None = None,
    noise: NoiseScaleModel | None = None,
    los_raster_m: float | None = 0.05,
) -> MeasurementModel:
    """A :class:`MeasurementModel` with the named likelihood (see the module doc).

    Parameters
    ----------
    anchors_m : (M, 3) float64
    height_m : float
    toa : ToaModel
    likelihood : {"traced", "floorplan", "mixture"}
    traced_map : TracedBiasMap
        Required for ``"traced"``; built for the same anchors.
    wall_map : WallMap
        Required for ``"floorplan"``.
    rss : RssModel or None
    robust : bool
        Mix in the adaptive outlier component (``outlier``, default :class:`OutlierModel()`)
        and, for ``"traced"``, adapt the noise scale (``noise``, default :class:`NoiseScaleModel()`).
    missed : bool
        ``"traced"`` only: missing TOAs as evidence (``missed_model``, default
        :class:`MissedDetectionModel()`).
    noise : NoiseScaleModel, optional
        The noise-scale model (``"traced"`` with ``robust``: default :class:`NoiseScaleModel()`;
        the mixtures adapt only with one given).
    los_raster_m : float or None
        ``"floorplan"``: raster of the line-of-sight test (None: exact).
    """
    if likelihood not in LIKELIHOODS:
        raise InputError(f"unknown likelihood {likelihood!r}; choose one of {', '.join(LIKELIHOODS)}")
    anchors = np.asarray(anchors_m, dtype=np.float64)
    out = (outlier or OutlierModel()) if robust else None
    scale = (noise or NoiseScaleModel()) if robust else noise
    if likelihood == "traced":
        if traced_map is None:
            raise InputError("likelihood 'traced' needs a traced map (traced_bias_map)")
        if traced_map.num_anchors != len(anchors):
            raise InputError(f"the traced map has {traced_map.num_anchors} anchors, the model {len(anchors)}")
        return MeasurementModel(anchors, height_m, toa, rss, toa_likelihood=traced_map, los_prior=traced_map,
                                detection=traced_map if missed else None,
                                missed=(missed_model or MissedDetectionModel()) if missed else None, outlier=out,
                                noise=scale)
    if likelihood == "floorplan":
        if wall_map is None:
            raise InputError("likelihood 'floorplan' needs a wall map (a floor plan)")
        prior = FloorPlanLos(wall_map, anchors, nlos_bias_mean_s=toa.nlos_bias_mean_s, raster_m=los_raster_m)
        return MeasurementModel(anchors, height_m, toa, rss, los_prior=prior, outlier=out, noise=noise)
    return MeasurementModel(anchors, height_m, toa, rss, outlier=out, noise=noise)


MAP_SIGMA_PERIODS = 0.4
"""The multipath term's model delay error in units of ``1 / bandwidth``: paths closer than
about a pulse period merge into one component whose delay lies between them, an error the
single-pulse Cramér–Rao σ of :func:`~raytrack.channel.mpc.extract_mpc` does not include."""


CLUTTER_PER_CIR = 1.0
"""False components expected per CIR by the multipath term (the order-2 reflections it does not
model, the extractor's ghosts of merged pairs). 2 lowered pf-mpc's RMSE with all anchors
(lcorridor, 500 MHz, 60 s: 0.43 → 0.39 m) but lost the single-anchor office track
(A1, 1 GHz: 0.99 → 2.95 m); benchmarks/bench_mpc.py."""


def make_multipath_likelihood(
    plan: "FloorPlan",
    anchors_m: np.ndarray,
    height_m: float,
    bandwidth_hz: float,
    *,
    vertical_mirrors_m: tuple[float, ...] = (),
    los_raster_m: float | None = 0.05,
    **options: float,
) -> "MultipathLikelihood":
    """The multipath term of a floor plan and anchors (order-1 virtual anchors, hard form).

    Parameters
    ----------
    plan : FloorPlan
        Walls (reflectors, occluders) at the tracking height.
    anchors_m : (M, 3) float64
    height_m : float
        The tag's height (3-D delays).
    bandwidth_hz : float
        The receiver's; sets ``map_sigma_s = MAP_SIGMA_PERIODS / bandwidth_hz``, the
        delay σ of a component that reports none and ``resolution_s`` (the raised-cosine
        pulse period, ``1.5 / bandwidth_hz``), unless ``options`` give them; the clutter
        rate is :data:`CLUTTER_PER_CIR`.
    vertical_mirrors_m : tuple of float
        Floor and ceiling heights (their reflections are expected components).
    los_raster_m : float or None
        Raster of the direct path's line of sight (None: exact segment tests, slower).
    **options
        Further :class:`~raytrack.tracking.mpc_likelihood.MultipathLikelihood` fields.
    """
    from raytrack.channel.cir import pulse_period_s
    from raytrack.tracking.mpc_likelihood import MultipathLikelihood
    from raytrack.tracking.reflectors import reflectors_of
    from raytrack.tracking.virtual_anchors import virtual_anchors

    if not (np.isfinite(bandwidth_hz) and bandwidth_hz > 0):
        raise InputError(f"bandwidth_hz must be a finite number > 0, got {bandwidth_hz}")
    anchors = np.asarray(anchors_m, dtype=np.float64).reshape(-1, 3)
    refl = reflectors_of(plan)
    los = FloorPlanLos(plan, anchors, raster_m=los_raster_m)
    # the receiver's pulse (the simulator's and extract_mpc's raised cosine) resolves paths a period apart
    settings = {"map_sigma_s": MAP_SIGMA_PERIODS / bandwidth_hz, "sigma_s": MAP_SIGMA_PERIODS / bandwidth_hz,
                "resolution_s": pulse_period_s(bandwidth_hz, "raised_cosine", 0.5), "clutter_rate": CLUTTER_PER_CIR,
                **options}
    return MultipathLikelihood(virtual_anchors(refl, anchors), refl, plan, tag_height_m=float(height_m),
                               vertical_mirrors_m=tuple(vertical_mirrors_m), line_of_sight=los, **settings)
