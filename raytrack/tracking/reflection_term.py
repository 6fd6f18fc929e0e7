"""The multipath term a first-path filter adds: the reflections of each CIR, its first arrival left to the TOA density.

:func:`reflection_term` builds a :class:`~raytrack.tracking.mpc_likelihood.MultipathLikelihood`
with ``first_path="explained"`` for a floor plan and anchors: the filter keeps its own
first-path density (the traced map's, say) and this term adds only what the later
arrivals say, so with every anchor in sight it can only sharpen that density, and with
one anchor it supplies the ranges the first path lacks. Pair it with epochs whose
``first_paths="kept"`` (:func:`~raytrack.tracking.multipath.split_epochs`).

Its settings are the extractor's (:func:`raytrack.channel.mpc.extract_mpc`), measured
against the traced paths of the bundled maps (order-1 reflections and floor and
ceiling images at the true position, 20 s at 5 Hz, 500 MHz and 1 GHz):

* a component's delay error is about ``0.3 / B`` rms (office 0.31 ns at 1 GHz, 0.62 ns at
  500 MHz; lcorridor 0.53, mall 0.62 ns at 500 MHz), ten to forty times the single-pulse
  Cramér–Rao σ the extractor reports: unresolved neighbours and the order-2 paths under
  a pulse pull it. The model σ is ``√(σ_CRLB² + (REFLECTION_SIGMA_PERIODS / B)²)``, never
  below the sampling bin's ``1 / (2B √12)``;
* consecutive epochs see the same map error: the term is tempered (:data:`TEMPERING`);
* components that none of the modelled paths explains number 0.8–2.0 per CIR
  (:data:`CLUTTER_PER_CIR`), spread over the first few tens of ns after the direct path
  (95 % within 31 ns in the office, 70 ns in the mall): uniform over the plan's diagonal
  in light time.

:func:`building_budget` is the detection budget
(:class:`~raytrack.tracking.mpc_budget.DetectionBudget`) of a building's walls, floor and
ceiling for a receiver: each expected component's detection probability from its path.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.errors import InputError
from raytrack.tracking.los import FloorPlanLos

from raytrack.tracking.mpc_budget import BLOCKED_COS, DetectionBudget, power_table, snr_1m, transmission_power
from raytrack.tracking.reflectors import Reflectors

if TYPE_CHECKING:
    from raytrack.geometry.building import Building
    from raytrack.geometry.floorplan import FloorPlan
    from raytrack.tracking.mpc_likelihood import MultipathLikelihood

REFLECTION_SIGMA_PERIODS = 0.3
"""Model delay error of a component, in units of ``1 / bandwidth`` (measured; module doc)."""

CLUTTER_PER_CIR = 1.5
"""Components per CIR that no modelled path explains (measured 0.8–2.0; module doc)."""

TEMPERING = 0.5
"""The term's log-likelihood weight (``MultipathLikelihood.tempering``): its delay error is the
map's, the same at a place epoch after epoch. L-corridor, all anchors, 500 MHz, 60 s, seeds
0-2: RMSE 0.281 m at 1 (the first-path PF 0.202 m), 0.181 m at 0.5, 0.187 m at 0.25; NEES
21 -> 1.8."""

FADING_DB = 3.5
"""σ of a component's SNR around its link budget, dB (measured 3.3 dB: office, six anchors, 20 s, 1 GHz)."""

MAX_DETECTION_PROBABILITY = 0.95
"""Detection probability of a strong component (isolated ones 10 dB over the threshold: 0.98-1.0 found)."""

FALSE_ALARM_PROBABILITY = 1e-2
"""The extractor's noise-only false-alarm probability per CIR (``extract_mpc``'s default)."""


def reflection_term(
    plan: "FloorPlan",
    anchors_m: np.ndarray,
    height_m: float,
    bandwidth_hz: float,
    *,
    vertical_mirrors_m: tuple[float, ...] = (),
    los_raster_m: float | None = 0.05,
    reflectors: Reflectors | None = None,
    **options: object,
) -> "MultipathLikelihood":
    """The reflections' term of a floor plan's order-1 virtual anchors (``first_path="explained"``).

    Parameters
    ----------
    plan : FloorPlan
        Walls (reflectors, occluders) at the tracking height.
    anchors_m : (M, 3) float64
    height_m : float
        The tag's height (3-D delays).
    bandwidth_hz : float
        The receiver's: the model σ, the merge distance (the raised-cosine pulse period,
        ``1.5 / B``) and the sampling floor of σ.
    vertical_mirrors_m : tuple of float
        Floor and ceiling heights.
    los_raster_m : float or None
        Raster of the direct path's line of sight.
    reflectors : Reflectors, optional
        ``reflectors_of(plan)`` already built (that of a ``budget=`` option).
    **options
        Further :class:`~raytrack.tracking.mpc_likelihood.MultipathLikelihood` fields.
    """
    from raytrack.tracking.mpc_likelihood import MultipathLikelihood
    from raytrack.tracking.reflectors import reflectors_of
    from raytrack.tracking.virtual_anchors import virtual_anchors

    anchors = np.asarray(anchors_m, dtype=np.float64).reshape(-1, 3)
    refl = reflectors_of(plan) if reflectors is None else reflectors
    walls = plan.walls_m.reshape(-1, 2)
    diagonal_m = float(np.linalg.norm(walls.max(axis=0) - walls.min(axis=0))) if len(walls) else 50.0
    settings = {**_bandwidth_settings(bandwidth_hz), "clutter_rate": CLUTTER_PER_CIR,
                "max_delay_s": diagonal_m / SPEED_OF_LIGHT_M_S, "first_path": "explained", "tempering": TEMPERING,
                **options}
    los = FloorPlanLos(plan, anchors, raster_m=los_raster_m)
    return MultipathLikelihood(virtual_anchors(refl, anchors), refl, plan, tag_height_m=float(height_m),
                               vertical_mirrors_m=tuple(vertical_mirrors_m), line_of_sight=los, **settings)


def _bandwidth_settings(bandwidth_hz: float) -> dict[str, float]:
    """The term's settings that follow the receiver's bandwidth B: the model σ, the merge distance."""
    b = float(bandwidth_hz)
    if not (math.isfinite(b) and b > 0):
        raise InputError(f"bandwidth_hz must be a finite number > 0, got {bandwidth_hz}")
    model_sigma_s = max(REFLECTION_SIGMA_PERIODS / b, 1.0 / (2.0 * b * math.sqrt(12.0)))
    return {"map_sigma_s": model_sigma_s, "sigma_s": model_sigma_s, "resolution_s": 1.5 / b}


def at_bandwidth(term: "MultipathLikelihood", bandwidth_hz: float,
                 budget: DetectionBudget | None = None) -> "MultipathLikelihood":
    """:func:`reflection_term`'s ``term`` for a receiver of another bandwidth (with that receiver's detection
    ``budget``, if the term has one): the same virtual anchors, walls and line of sight, so the two
    share their epoch geometry (:meth:`~raytrack.tracking.mpc_likelihood.MultipathLikelihood.shares_geometry`)."""
    if (term.budget is None) != (budget is None):
        raise InputError("at_bandwidth: give a detection budget exactly when the term has one")
    return replace(term, budget=budget, **_bandwidth_settings(bandwidth_hz))


def building_budget(building: "Building", refl: Reflectors, vertical_mirrors_m: tuple[float, ...], *,
                    frequency_hz: float, bandwidth_hz: float, noise_power: float, max_delay_s: float = 200e-9,
                    fading_db: float = FADING_DB, max_probability: float = MAX_DETECTION_PROBABILITY,
                    false_alarm_probability: float = FALSE_ALARM_PROBABILITY) -> DetectionBudget:
    """The detection budget of ``building``'s walls, floor and ceiling, for :func:`reflection_term`'s ``budget=``.

    Walls are matched to their surfaces' materials and thicknesses through the floor
    plan's reflector ids (surfaces); each horizontal mirror is the largest horizontal
    surface at its height (within 5 cm).

    Parameters
    ----------
    building : Building
    refl : Reflectors
        The term's (``reflectors_of`` the floor plan): the budget's wall rows are theirs.
    vertical_mirrors_m : tuple of float
        As given to :func:`reflection_term`.
    frequency_hz, bandwidth_hz : float
    noise_power : float
        Noise power per CIR sample relative to the transmit power (e.g.
        ``RadioConfig.noise_power_relative()``).
    max_delay_s : float
        Latest arrival: the record length behind the extractor's threshold.
    fading_db, max_probability, false_alarm_probability : float
    """
    from raytrack.channel.mpc import detection_threshold, rms_bandwidth_hz
    from raytrack.materials import material_table

    b = float(bandwidth_hz)
    eta = material_table(building.materials, float(frequency_hz))["eta"]
    surf = building.surfaces
    flat = np.abs(surf.normal[:, 2]) > 0.99
    height = surf.offset_m * np.sign(surf.normal[:, 2])
    mirror_rows = []
    for z in vertical_mirrors_m:
        at = np.flatnonzero(flat & (np.abs(height - z) < 0.05))
        if not len(at):
            raise InputError(f"no horizontal surface at the mirror height {z} m")
        k = at[np.argmax(surf.area_m2[at])]
        mirror_rows.append(power_table(eta[[surf.material_index[k]]], surf.thickness_m[[k]], frequency_hz, "TM")[0])
    period = 1.5 / b  # the receiver's raised cosine, roll-off 0.5
    kappa = detection_threshold(false_alarm_probability, max_delay_s + 16 * period, rms_bandwidth_hz(b))

    mat, thick = surf.material_index[refl.wall_id], surf.thickness_m[refl.wall_id]
    common = int(np.bincount(mat).argmax())  # a blocked direct path crosses the commonest wall
    wall_power = power_table(eta[mat], thick, frequency_hz, "TE")
    return DetectionBudget(
        snr_1m=snr_1m(frequency_hz, b, noise_power), threshold=kappa, fading_db=fading_db,
        max_probability=max_probability, wall_power=wall_power,
        # no mirror (a filter without floor and ceiling images): no rows, each as wide as a wall's
        mirror_power=np.array(mirror_rows).reshape(len(mirror_rows), wall_power.shape[1]),
        blocked_power=transmission_power(eta[common], float(np.median(thick[mat == common])), frequency_hz,
                                         BLOCKED_COS))
