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
* components that none of the modelled paths explains number 0.8–2.0 per CIR
  (:data:`CLUTTER_PER_CIR`), spread over the first few tens of ns after the direct path
  (95 % within 31 ns in the office, 70 ns in the mall): uniform over the plan's diagonal
  in light time.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.errors import InputError
from raytrack.tracking.los import FloorPlanLos

if TYPE_CHECKING:
    from raytrack.geometry.floorplan import FloorPlan
    from raytrack.tracking.mpc_likelihood import MultipathLikelihood

REFLECTION_SIGMA_PERIODS = 0.3
"""Model delay error of a component, in units of ``1 / bandwidth`` (measured; module doc)."""

CLUTTER_PER_CIR = 1.5
"""Components per CIR that no modelled path explains (measured 0.8–2.0; module doc)."""


def reflection_term(
    plan: "FloorPlan",
    anchors_m: np.ndarray,
    height_m: float,
    bandwidth_hz: float,
    *,
    vertical_mirrors_m: tuple[float, ...] = (),
    los_raster_m: float | None = 0.05,
    **options: float,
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
    **options
        Further :class:`~raytrack.tracking.mpc_likelihood.MultipathLikelihood` fields.
    """
    from raytrack.tracking.mpc_likelihood import MultipathLikelihood
    from raytrack.tracking.reflectors import reflectors_of
    from raytrack.tracking.virtual_anchors import virtual_anchors

    b = float(bandwidth_hz)
    if not (math.isfinite(b) and b > 0):
        raise InputError(f"bandwidth_hz must be a finite number > 0, got {bandwidth_hz}")
    anchors = np.asarray(anchors_m, dtype=np.float64).reshape(-1, 3)
    refl = reflectors_of(plan)
    walls = plan.walls_m.reshape(-1, 2)
    diagonal_m = float(np.linalg.norm(walls.max(axis=0) - walls.min(axis=0))) if len(walls) else 50.0
    model_sigma_s = max(REFLECTION_SIGMA_PERIODS / b, 1.0 / (2.0 * b * math.sqrt(12.0)))
    settings = {"map_sigma_s": model_sigma_s, "sigma_s": model_sigma_s, "resolution_s": 1.5 / b,
                "clutter_rate": CLUTTER_PER_CIR, "max_delay_s": diagonal_m / SPEED_OF_LIGHT_M_S,
                "first_path": "explained", **options}
    los = FloorPlanLos(plan, anchors, raster_m=los_raster_m)
    return MultipathLikelihood(virtual_anchors(refl, anchors), refl, plan, tag_height_m=float(height_m),
                               vertical_mirrors_m=tuple(vertical_mirrors_m), line_of_sight=los, **settings)
