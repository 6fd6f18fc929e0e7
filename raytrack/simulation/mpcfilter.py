"""The one factory of the multipath-assisted particle filter (``pf-mpc``), for ``simulate``, ``track`` and benchmarks.

With several anchors the filter keeps ``pf``'s traced first-path density and adds each
CIR's reflections (:func:`~raytrack.tracking.reflection_term.reflection_term`,
``first_path="explained"``, epochs with ``first_paths="kept"``): the term can only
sharpen what the first paths say. With one anchor the first path alone cannot place the
tag, so the term scores the direct path too (``"scored"``, epochs ``"replaced"``; the
floor plan's LOS/NLOS mixture weighs anchors without components), under the lost-track
prior of :mod:`raytrack.tracking.reacquisition` (a lone anchor loses the tag whenever it
is out of sight). Missed-TOA evidence is off: the term pays for a CIR's missed paths
through its detection budget (:func:`~raytrack.tracking.reflection_term.building_budget`).
Where the first-path density carries the receiver's bandwidth as a particle state, the
reflections' term is built for each of its bandwidths and mixed by the particles' share
of them (:class:`~raytrack.tracking.receiverband.BandMixedMultipath`).
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Literal

import numpy as np

from raytrack.geometry.building import Building
from raytrack.simulation.measurements import RadioConfig
from raytrack.tracking.constraints import ConstraintSet
from raytrack.tracking.models import make_measurement_model
from raytrack.tracking.motion import MotionLimits
from raytrack.tracking.noise import ToaModel
from raytrack.tracking.reacquisition import ReacquiringFilter, ReacquisitionConfig
from raytrack.tracking.receiverband import BandMaps, BandMixedMultipath
from raytrack.tracking.reflection_term import TEMPERING, at_bandwidth, building_budget, reflection_term
from raytrack.tracking.reflectors import reflectors_of
from raytrack.tracking.runner import make_tracker

if TYPE_CHECKING:
    from raytrack.tracking.mpc_likelihood import MultipathLikelihood

LOST_PROBABILITY = 1e-4
"""One anchor: the per-epoch probability that the tag is anywhere (bench_mpc.py measured 0, 1e-4, 1e-2)."""

FirstPath = Literal["explained", "scored"]


def first_path_mode(num_anchors: int) -> FirstPath:
    """How the term treats each CIR's first arrival with ``num_anchors`` anchors (module doc)."""
    return "scored" if int(num_anchors) == 1 else "explained"


def epoch_mode(first_path: FirstPath) -> Literal["replaced", "kept"]:
    """The ``first_paths`` of :func:`~raytrack.tracking.multipath.split_epochs` that goes with ``first_path``."""
    return "replaced" if first_path == "scored" else "kept"


def mpc_term(building: Building, plan, anchors_m: np.ndarray, radio: RadioConfig, *, first_path: FirstPath,
             tempering: float = TEMPERING, vertical_mirrors_m: tuple[float, ...] = ()) -> "MultipathLikelihood":
    """The multipath term of :func:`make_mpc_filter` (also what a recording draws the virtual anchors from)."""
    anchors = np.asarray(anchors_m, dtype=np.float64).reshape(-1, 3)
    refl = reflectors_of(plan)
    budget = _budget(building, refl, radio, vertical_mirrors_m)
    return reflection_term(plan, anchors, building.tracking_height_m, radio.bandwidth_hz,
                           vertical_mirrors_m=vertical_mirrors_m, reflectors=refl, budget=budget, first_path=first_path,
                           tempering=tempering)


def _budget(building: Building, refl, radio: RadioConfig, vertical_mirrors_m: tuple[float, ...]):
    return building_budget(building, refl, vertical_mirrors_m, frequency_hz=radio.frequency_hz or building.frequency_hz,
                           bandwidth_hz=radio.bandwidth_hz, noise_power=radio.noise_power_relative())


def make_mpc_filter(building: Building, plan, anchors_m: np.ndarray, radio: RadioConfig, toa: ToaModel,
                    traced_map, *, limits: MotionLimits, num_particles: int, accel_psd_m2_s3: float,
                    constraints: ConstraintSet, rng: np.random.Generator, robust: bool = True,
                    first_path: FirstPath | None = None, lost_probability: float | None = None,
                    tempering: float = TEMPERING, vertical_mirrors_m: tuple[float, ...] = (), **tracker_options):
    """The ``pf-mpc`` filter of a building, its floor plan and anchors (module doc).

    Parameters
    ----------
    building : Building
        Its walls' materials give each expected component's detection budget.
    plan : FloorPlan
    anchors_m : (M, 3) float64
    radio : RadioConfig
        The receiver (bandwidth, link budget) the components were extracted with.
    toa : ToaModel
    traced_map : TracedBiasMap or None
        ``pf``'s first-path density (needed unless ``first_path="scored"``).
    first_path : {"explained", "scored"}, optional
        Default :func:`first_path_mode`.
    lost_probability : float, optional
        Default :data:`LOST_PROBABILITY` with one anchor, else 0 (no lost-track prior).
    vertical_mirrors_m : tuple of float
        Floor and ceiling heights (``raytrack.simulation.scenario.vertical_mirrors_m``).
    **tracker_options
        Passed to :func:`~raytrack.tracking.runner.make_tracker` (``wall_policy``, ...).
    """
    anchors = np.asarray(anchors_m, dtype=np.float64).reshape(-1, 3)
    mode = first_path or first_path_mode(len(anchors))
    height = building.tracking_height_m
    if mode == "scored":
        model = make_measurement_model(anchors, height, toa, likelihood="floorplan", wall_map=plan, robust=robust,
                                       missed=False)
    else:
        model = make_measurement_model(anchors, height, toa, likelihood="traced", traced_map=traced_map,
                                       robust=robust, missed=False)
    term = mpc_term(building, plan, anchors, radio, first_path=mode, tempering=tempering,
                    vertical_mirrors_m=vertical_mirrors_m)
    if isinstance(traced_map, BandMaps) and mode == "explained":  # the first paths' bandwidths: a term at each
        term = BandMixedMultipath(tuple(term if b == radio.bandwidth_hz else at_bandwidth(
            term, b, _budget(building, term.reflectors, replace(radio, bandwidth_hz=float(b)), vertical_mirrors_m))
            for b in traced_map.bandwidths_hz), traced_map.start)
    pf = make_tracker("pf", model, wall_map=plan, limits=limits, num_particles=num_particles,
                      accel_psd_m2_s3=accel_psd_m2_s3, rng=rng, constraints=constraints, multipath=term,
                      **tracker_options)
    lost = (LOST_PROBABILITY if len(anchors) == 1 else 0.0) if lost_probability is None else float(lost_probability)
    if lost <= 0:
        return pf
    return ReacquiringFilter(pf, ReacquisitionConfig(lost_probability=lost), rng)
