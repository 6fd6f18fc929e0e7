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

The multipath term and the filter around it have their own factory,
:func:`raytrack.simulation.mpcfilter.make_mpc_filter` (the term from
:func:`~raytrack.tracking.reflection_term.reflection_term`).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from raytrack.errors import InputError
from raytrack.tracking.constraints import WallMap
from raytrack.tracking.likelihood import MissedDetectionModel, NoiseScaleModel, OutlierModel
from raytrack.tracking.los import FloorPlanLos
from raytrack.tracking.measurement import MeasurementModel
from raytrack.tracking.noise import RssModel, ToaModel
from raytrack.tracking.tracedmap import TracedBiasMap
from raytrack.tracking.receiverband import BandMaps, BandwidthModel
from raytrack.tracking.tempering import EvidencePowerModel
from raytrack.tracking.walldelay import WallDelayMaps, WallDelayModel

LikelihoodKind = Literal["traced", "floorplan", "mixture"]
LIKELIHOODS: tuple[str, ...] = ("traced", "floorplan", "mixture")


def make_measurement_model(
    anchors_m: np.ndarray,
    height_m: float,
    toa: ToaModel,
    *,
    likelihood: LikelihoodKind = "mixture",
    traced_map: TracedBiasMap | WallDelayMaps | BandMaps | None = None,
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
    traced_map : TracedBiasMap, WallDelayMaps or BandMaps
        Required for ``"traced"``; built for the same anchors. Several wall-delay hypotheses
        (``WallDelayMaps``) or bandwidths (``BandMaps``, each with its wall-delay hypotheses)
        with ``robust``: the track chooses among them online (:mod:`raytrack.tracking.walldelay`,
        :mod:`raytrack.tracking.receiverband`).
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
        # several wall-delay hypotheses: with the robust terms the track chooses among them online
        wall = WallDelayModel() if robust and isinstance(traced_map, (WallDelayMaps, BandMaps)) else None
        band = BandwidthModel() if robust and isinstance(traced_map, BandMaps) else None
        return MeasurementModel(anchors, height_m, toa, rss, toa_likelihood=traced_map, los_prior=traced_map,
                                detection=traced_map if missed else None,
                                missed=(missed_model or MissedDetectionModel()) if missed else None, outlier=out,
                                noise=scale, wall=wall, band=band, evidence=EvidencePowerModel() if robust else None)
    if likelihood == "floorplan":
        if wall_map is None:
            raise InputError("likelihood 'floorplan' needs a wall map (a floor plan)")
        prior = FloorPlanLos(wall_map, anchors, nlos_bias_mean_s=toa.nlos_bias_mean_s, raster_m=los_raster_m)
        return MeasurementModel(anchors, height_m, toa, rss, los_prior=prior, outlier=out, noise=noise)
    return MeasurementModel(anchors, height_m, toa, rss, outlier=out, noise=noise)
