"""One simulation run: map → ground truth → traced measurements → trackers → metrics.

:func:`run_scenario` is the pure core of ``raytrack simulate``: it takes a frozen
:class:`ScenarioConfig`, draws every random number from one seed (split per stage with
``numpy.random.SeedSequence``), and returns a :class:`ScenarioResult` that the CLI
prints, plots and records to Rerun.

With ``doppler_sigma_hz`` the receiver also measures the Doppler shift of each link's
first detected path (:func:`~raytrack.simulation.measurements.measure_doppler`), and
``pf-doppler`` is ``pf`` weighing those shifts with the robust direct-path model
(:func:`~raytrack.tracking.doppler.doppler_model_for`). Their random numbers come from
seed children a run without Doppler never spawns, so every other draw (truth, TOA,
bias map, the other trackers) is what it is without Doppler.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from raytrack.errors import InputError
from raytrack.geometry.building import Building
from raytrack.geometry.floorplan import FloorPlan, floor_plan
from raytrack.simulation.biasmap import BandMaps, TracedBiasMap, WallDelayMaps, traced_band_maps
from raytrack.simulation.measurements import Measurements, RadioConfig, measure_doppler, simulate_measurements
from raytrack.simulation.trajectory import (
    TruthTrajectory,
    along_waypoints,
    check_trajectory,
    circle,
    largest_circle,
)
from raytrack.simulation.walk import bounded_walk
from raytrack.tracing import Tracer
from raytrack.channel.toa import causality_margin_s
from raytrack.tracking.constraints import ConstraintSet
from raytrack.tracking.doppler import doppler_model_for
from raytrack.tracking.metrics import TrackMetrics, track_metrics
from raytrack.simulation.mpcfilter import epoch_mode, first_path_mode, make_mpc_filter
from raytrack.tracking.models import make_measurement_model
from raytrack.tracking.multipath import split_epochs
from raytrack.tracking.motion import MotionLimits
from raytrack.tracking.noise import ToaModel
from raytrack.tracking.postprocess import project_track
from raytrack.tracking.results import TrackResult
from raytrack.tracking.runner import make_tracker

FILTERS = {
    "pf": "map-aware constrained particle filter (traced TOA density, missed detections, walls, motion)",
    "pf-mpc": "multipath-assisted particle filter: each CIR's multipath components against the map's virtual "
              "anchors (direct path, wall, floor and ceiling reflections) instead of the first path; walls, motion",
    "pf-doppler": "pf with each anchor's measured Doppler shift weighed against its direct path's (robust: a "
                  "reflection detected first is an outlier); needs doppler_sigma_hz",
    "pf-free": "map-free robust particle filter (LOS/NLOS mixture, motion constraints, no walls)",
    "ekf": "robust extended Kalman filter (TOA Jacobian, innovation gating)",
    "ukf": "unscented Kalman filter",
    "kf": "linear Kalman filter on least-squares position fixes",
}


@dataclass(frozen=True, slots=True)
class ScenarioConfig:
    """What to simulate (every field has a documented default).

    Parameters
    ----------
    trajectory : str or None
        None: the map's default trajectory (else a circle); "circle"; "random-walk";
        "waypoints" (the map's default); or the name of one of the map's trajectories.
    seconds : float or None
        Duration; None: one traversal of the map's trajectory (capped at 60 s), 30 s
        for the circle and the random walk.
    rate_hz : float
        Measurement epochs per second.
    filters : tuple of str
        Keys of :data:`FILTERS`.
    particles : int
    toa_sigma_s : float
        TOA noise the trackers assume for line-of-sight arrivals.
    speed_m_s : float or None
        Walking speed on the trajectory (None: the trajectory's own).
    limits : MotionLimits
        v_max / a_max for the constraints and the metrics (pedestrian preset).
    bias_map_cell_m : float
        Raster resolution of the traced LOS/bias map used by ``pf``.
    accel_psd_m2_s3 : float
        Process-noise density of the trackers' constant-velocity model (eq. 13).
    robust : bool
        The particle filters mix an adaptive outlier component into their TOA density
        (:class:`~raytrack.tracking.likelihood.OutlierModel`), and ``pf`` takes missing
        TOAs as evidence.
    project : bool
        Report every tracker's track projected onto v_max and the walls
        (:func:`~raytrack.tracking.postprocess.project_track`); False: as estimated.
    measurements : {"toa", "mpc"}
        "mpc": also the multipath components of every CIR (needed by ``pf-mpc``).
    anchors : tuple of str or None
        Ids of the map's anchors to simulate and track with (None: all of them).
    seed : int
    doppler_sigma_hz : float or None
        The receiver also measures each first detected path's Doppler shift with this noise
        (e.g. :data:`~raytrack.simulation.measurements.DOPPLER_SIGMA_HZ`), which
        ``pf-doppler`` assumes too; None: no Doppler measurements.
    """

    trajectory: str | None = None
    seconds: float | None = None
    rate_hz: float = 10.0
    filters: tuple = ("pf", "pf-free", "ekf")
    particles: int = 4000
    toa_sigma_s: float = 0.5e-9
    speed_m_s: float | None = None
    limits: MotionLimits = MotionLimits(v_max_m_s=2.0, a_max_m_s2=3.0)
    radio: RadioConfig = RadioConfig()
    bias_map_cell_m: float = 0.5
    accel_psd_m2_s3: float = 1.5
    robust: bool = True
    project: bool = False
    measurements: str = "toa"
    anchors: tuple[str, ...] | None = None
    seed: int = 0
    doppler_sigma_hz: float | None = None

    def __post_init__(self) -> None:
        unknown = [f for f in self.filters if f not in FILTERS]
        if unknown:
            raise InputError(f"unknown filter(s) {unknown}; choose from {', '.join(FILTERS)}")
        if self.measurements not in ("toa", "mpc"):
            raise InputError(f"measurements must be 'toa' or 'mpc', got {self.measurements!r}")
        if "pf-mpc" in self.filters and self.measurements != "mpc":
            raise InputError("filter 'pf-mpc' needs the multipath components: measurements='mpc'")
        if self.doppler_sigma_hz is not None and not 0 < self.doppler_sigma_hz < float("inf"):
            raise InputError(f"doppler_sigma_hz must be a finite number > 0, got {self.doppler_sigma_hz}")
        if "pf-doppler" in self.filters and self.doppler_sigma_hz is None:
            raise InputError("filter 'pf-doppler' needs Doppler measurements: doppler_sigma_hz")
        if self.anchors is not None:
            ids = tuple(self.anchors)
            if not ids or not all(isinstance(a, str) and a for a in ids) or len(set(ids)) != len(ids):
                raise InputError(f"anchors must be a non-empty tuple of distinct anchor ids, got {self.anchors!r}")
            object.__setattr__(self, "anchors", ids)
        if not 0 < self.rate_hz < float("inf"):
            raise InputError(f"rate_hz must be a finite number > 0, got {self.rate_hz}")
        if self.seconds is not None and not (0 < self.seconds < float("inf") and self.seconds * self.rate_hz <= 1e8):
            raise InputError(f"seconds must be finite, > 0 and give at most 1e8 epochs, got {self.seconds}")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class TrackerRun:
    """One tracker's output on the scenario.

    ``particles_xy`` (T, N, 2) float32 and ``particle_log_weights`` (T, N) float32 are
    the particle filter's cloud after each epoch, when kept (for recordings).
    """

    name: str
    result: TrackResult
    metrics: TrackMetrics
    ms_per_step: float
    particles_xy: np.ndarray | None = None
    particle_log_weights: np.ndarray | None = None


@dataclass(frozen=True)
class ScenarioResult:
    building: Building
    floor_plan: FloorPlan
    config: ScenarioConfig
    truth: TruthTrajectory
    measurements: Measurements
    runs: dict = field(default_factory=dict)
    bias_map: TracedBiasMap | WallDelayMaps | BandMaps | None = None

    def table(self) -> list[dict]:
        """Metrics per tracker as rows (the CLI's table, the report's JSON)."""
        rows = []
        for name, run in self.runs.items():
            m = run.metrics
            rows.append({
                "tracker": name, "rmse_m": m.rmse_m, "median_m": m.median_m, "p95_m": m.p95_m, "max_m": m.max_m,
                "max_jump_m": m.max_jump_m, "over_v_max": m.frac_over_speed, "wall_crossings": m.wall_crossings,
                "coverage_95": m.coverage_95, "nees": m.nees_mean, "ms_per_step": run.ms_per_step,
            })
        return rows


def scenario_building(building: Building, cfg: ScenarioConfig) -> Building:
    """The building with only the anchors ``cfg.anchors`` names (in the map's order), or itself."""
    if cfg.anchors is None:
        return building
    known = [a.id for a in building.anchors]
    unknown = [a for a in cfg.anchors if a not in known]
    if unknown:
        raise InputError(f"unknown anchor id(s) {', '.join(map(repr, unknown))} for map {building.name!r}; "
                         f"its anchors are {', '.join(known) or 'none'}")
    return replace(building, anchors=tuple(a for a in building.anchors if a.id in cfg.anchors))


def vertical_mirrors_m(building: Building) -> tuple[float, float]:
    """Heights of the floor and the ceiling (the mesh's top): the horizontal mirrors of ``pf-mpc``."""
    return float(building.floor_height_m), float(building.bounds_m[1, 2])


def make_truth(building: Building, plan: FloorPlan, cfg: ScenarioConfig, rng: np.random.Generator) -> TruthTrajectory:
    """The ground truth the config asks for, checked against the floor plan."""
    h = building.tracking_height_m
    kind = cfg.trajectory
    if kind in (None, "waypoints"):
        kind = building.default_trajectory or (next(iter(building.trajectories), None) if building.trajectories else None)
        if kind is None:
            kind = "circle"
    if kind == "circle":
        centre, radius = largest_circle(plan)
        radius = min(radius, 6.0)
        truth = circle(centre, radius, speed_m_s=cfg.speed_m_s or 1.2, rate_hz=cfg.rate_hz,
                       seconds=cfg.seconds or 30.0, height_m=h)
    elif kind == "random-walk":
        truth = bounded_walk(plan, rng, rate_hz=cfg.rate_hz, seconds=cfg.seconds or 30.0, height_m=h,
                             speed_m_s=cfg.speed_m_s or 1.0, v_max_m_s=min(1.5, cfg.limits.v_max_m_s),
                             a_max_m_s2=min(2.0, cfg.limits.a_max_m_s2))
    elif kind in building.trajectories:
        tr = building.trajectories[kind]
        speed = cfg.speed_m_s or tr.speed_m_s
        seconds = cfg.seconds
        if seconds is None:
            length = np.linalg.norm(np.diff(tr.waypoints_m[:, :2], axis=0), axis=1).sum()
            seconds = min(length / speed, 60.0)
        truth = along_waypoints(tr.waypoints_m, speed_m_s=speed, rate_hz=cfg.rate_hz, seconds=seconds,
                                loop=tr.loop, height_m=h, name=kind)
    else:
        known = ["circle", "random-walk", "waypoints", *building.trajectories]
        raise InputError(f"unknown trajectory {kind!r} for map {building.name!r}; choose one of {', '.join(known)}")
    check_trajectory(truth, plan, v_max_m_s=cfg.limits.v_max_m_s)
    return truth


def receiver_constraints(radio: RadioConfig, toa_sigma_s: float) -> ConstraintSet:
    """The particle filters' constraints for a receiver: the speed-of-light slack allows what its detector can do.

    A noise lobe may precede the first path by up to the detector's causality margin
    (:func:`~raytrack.channel.toa.causality_margin_s`), plus three jitter σ.
    """
    margin_s = causality_margin_s(radio.bandwidth_hz) + 3 * radio.toa_jitter_s
    return ConstraintSet(sol_slack_sigma=max(4.0, margin_s / toa_sigma_s))


def scenario_tracker(name: str, cfg: ScenarioConfig, anchors_m: np.ndarray, height_m: float, plan: FloorPlan,
                     bias_map: TracedBiasMap | WallDelayMaps | BandMaps | None, rng: np.random.Generator,
                     mirrors_m: tuple[float, ...] = (), building: Building | None = None):
    """The tracker ``name`` of :data:`FILTERS` exactly as ``raytrack simulate`` runs it.

    ``"pf"`` weighs with the traced map (and the floor plan's walls), ``"pf-free"`` with
    the map-free mixture; with ``cfg.robust`` both mix in the adaptive outlier component
    and ``pf`` takes missing TOAs as evidence. ``"pf-mpc"`` is
    :func:`~raytrack.simulation.mpcfilter.make_mpc_filter`: ``pf``'s filter with each CIR's
    reflections scored against the floor plan's virtual anchors and the horizontal mirrors
    ``mirrors_m``; it needs the ``building`` (its walls' detection budget). ``"pf-doppler"`` is
    ``pf``'s filter with the Doppler model of ``cfg.doppler_sigma_hz`` at the ``building``'s
    carrier (unless the radio names one).
    """
    doppler = None
    if name == "pf-doppler":
        if building is None or cfg.doppler_sigma_hz is None:
            raise InputError("tracker 'pf-doppler' needs the building (its carrier) and cfg.doppler_sigma_hz")
        carrier_hz = cfg.radio.frequency_hz or building.frequency_hz
        doppler = doppler_model_for(carrier_hz, cfg.doppler_sigma_hz, cfg.limits.v_max_m_s)
        name = "pf"  # pf's filter, weighing the shifts too
    constraints = receiver_constraints(cfg.radio, cfg.toa_sigma_s)
    if name == "pf-mpc":
        if building is None:
            raise InputError("tracker 'pf-mpc' needs the building (its walls' detection budget)")
        return make_mpc_filter(building, plan, anchors_m, cfg.radio, ToaModel(sigma_s=cfg.toa_sigma_s), bias_map,
                               limits=cfg.limits, num_particles=cfg.particles, accel_psd_m2_s3=cfg.accel_psd_m2_s3,
                               constraints=constraints, rng=rng, robust=cfg.robust, vertical_mirrors_m=mirrors_m)
    kind = "pf" if name.startswith("pf") else name
    model = make_measurement_model(
        anchors_m, height_m, ToaModel(sigma_s=cfg.toa_sigma_s),
        likelihood="traced" if name == "pf" else "mixture", traced_map=bias_map,
        robust=cfg.robust and kind == "pf", missed=cfg.robust,
    )
    return make_tracker(kind, model, wall_map=plan if name == "pf" else None, limits=cfg.limits,
                        num_particles=cfg.particles, accel_psd_m2_s3=cfg.accel_psd_m2_s3, rng=rng,
                        constraints=constraints, doppler=doppler)


def scenario_bias_map(building: Building, plan: FloorPlan, cfg: ScenarioConfig, rng: np.random.Generator,
                      tracers: dict | None = None) -> BandMaps:
    """The traced bias maps ``pf`` uses: the scenario's radio and detector, the trackers' σ as kernel, one per
    wall-delay hypothesis (:data:`~raytrack.simulation.biasmap.WALL_DELAY_HYPOTHESES`) and receiver bandwidth
    (:data:`~raytrack.tracking.receiverband.BANDWIDTH_FACTORS` × the radio's)."""
    return traced_band_maps(building, plan, rng, radio=cfg.radio, cell_m=cfg.bias_map_cell_m,
                            kernel_sigma_s=cfg.toa_sigma_s, tracers=tracers)


def run_scenario(building: Building, cfg: ScenarioConfig, *,
                 progress: Callable[[str, float], None] | None = None, keep_particles: bool = False,
                 bias_map: TracedBiasMap | WallDelayMaps | BandMaps | None = None) -> ScenarioResult:
    """Simulate, track and score (see module doc).

    ``progress(stage, fraction)`` is called as stages complete (for a progress bar);
    ``keep_particles`` stores each particle filter's cloud per epoch (timing excludes it);
    ``bias_map`` reuses a :func:`scenario_bias_map` of the same building and config
    (it depends on neither the trajectory nor the measurement noise).
    """
    report = progress or (lambda stage, frac: None)
    building = scenario_building(building, cfg)
    # pf-doppler and the Doppler noise take the two children after the bias map's: the
    # first 4 + len(others) children are those of a run without Doppler
    others = tuple(f for f in cfg.filters if f != "pf-doppler")
    seeds = np.random.SeedSequence(cfg.seed).spawn(6 + len(others))
    tracker_seeds = {name: seeds[3 + i] for i, name in enumerate(others)} | {"pf-doppler": seeds[5 + len(others)]}
    rng_truth, rng_meas, rng_pf = (np.random.default_rng(s) for s in seeds[:3])
    plan = floor_plan(building)
    truth = make_truth(building, plan, cfg, rng_truth)
    report("trajectory", 0.05)
    tcfg = cfg.radio.trace_config()
    tracers = {a.id: Tracer(building, tcfg) for a in building.anchors}
    meas = simulate_measurements(building, truth.time_s, truth.position_m, rng_meas, radio=cfg.radio, tracers=tracers,
                                 multipath=cfg.measurements == "mpc")
    epochs = None if meas.components is None else split_epochs(
        meas.components, meas.num_epochs, len(meas.anchor_ids), first_paths=epoch_mode(first_path_mode(len(meas.anchor_ids))))
    if cfg.doppler_sigma_hz is not None:
        meas = replace(meas, doppler_hz=measure_doppler(meas, building, truth.velocity_m_s, cfg.doppler_sigma_hz,
                                                        np.random.default_rng(seeds[4 + len(others)])))
    report("measurements", 0.3)
    if {"pf", "pf-mpc", "pf-doppler"} & set(cfg.filters) and bias_map is None:  # pf-mpc adds to pf's density
        bias_map = scenario_bias_map(building, plan, cfg, np.random.default_rng(seeds[3 + len(others)]), tracers)
        report("bias map", 0.5)
    runs = {}
    for i, name in enumerate(cfg.filters):
        kind = "pf" if name.startswith("pf") else name
        tracker = scenario_tracker(name, cfg, meas.anchors_m, building.tracking_height_m, plan, bias_map,
                                   np.random.default_rng(tracker_seeds[name]), mirrors_m=vertical_mirrors_m(building),
                                   building=building)
        clouds, weights, steps, elapsed = [], [], [], 0.0
        for k in range(meas.num_epochs):
            t0 = time.perf_counter()
            if name == "pf-mpc":
                assert epochs is not None
                steps.append(tracker.step(float(meas.time_s[k]), meas.toa_s[k], components=epochs[k]))
            elif name == "pf-doppler":
                assert meas.doppler_hz is not None
                steps.append(tracker.step(float(meas.time_s[k]), meas.toa_s[k], doppler_hz=meas.doppler_hz[k]))
            else:
                steps.append(tracker.step(float(meas.time_s[k]), meas.toa_s[k]))
            elapsed += time.perf_counter() - t0
            if keep_particles and kind == "pf":
                clouds.append(tracker.particles[:, :2].astype(np.float32))
                weights.append(tracker.log_weights.astype(np.float32))
        result = TrackResult.from_steps(steps)
        if cfg.project:
            result = project_track(result, cfg.limits, plan)
        metrics = track_metrics(result.states, truth.state, truth.time_s, v_max_m_s=cfg.limits.v_max_m_s,
                                wall_map=plan, covariances=result.covariances)
        runs[name] = TrackerRun(name, result, metrics, 1e3 * elapsed / max(meas.num_epochs, 1),
                                particles_xy=np.stack(clouds) if clouds else None,
                                particle_log_weights=np.stack(weights) if weights else None)
        report(f"tracker {name}", 0.5 + 0.5 * (i + 1) / len(cfg.filters))
    return ScenarioResult(building=building, floor_plan=plan, config=cfg, truth=truth, measurements=meas,
                          runs=runs, bias_map=bias_map)
