"""Trackers on logs from another simulator: NVIDIA Sionna RT 2.2's channel, raytrack's map.

    python benchmarks/bench_sionna_logs.py [--maps office lcorridor shoebox] [--seconds 60]
                                           [--particles 4000] [--seeds 0 1 2] [--cli] [--json]

The propagation paths come from Sionna RT (``benchmarks/data/sionna/<map>.npz``, made once
by ``make_logs.py`` there; Sionna is not needed here): its own path search, slab
coefficients and UTD diffraction, and no delay inside walls. Per seed, a receiver turns
each anchor's paths into a TOA — the band-limited CIR of Sionna's delays and amplitudes,
thermal noise at the link budget of :class:`~raytrack.simulation.measurements.RadioConfig`,
the threshold detector of :func:`raytrack.channel.toa.measure_toa`. Cases:

* ``sionna``           the receiver the trackers assume (500 MHz, noise figure 6 dB);
* ``sionna-receiver``  another receiver: 250 MHz, noise figure 12 dB, 0.3 ns clock jitter;
* ``sionna-receiver-known``  the same log, with ``pf``'s map traced for that receiver (what
  ``raytrack track --bandwidth-hz --noise-figure-db`` does when the user knows it).

Trackers, all with the same information (anchors, the assumed receiver, TOA σ) and the
settings of ``raytrack simulate``, as in ``bench_mismatch.py``: ``pf`` (raytrack's traced
map of raytrack's *own* mesh), ``pf-free``, ``ekf`` and the Stone Soup peer when it
imports; no post-processing for any. With ``--cli`` the logs are also written as CSV and
tracked by ``raytrack track --map MAP`` and by ``raytrack track`` without a map, with the
command's defaults, as a user would.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from raytrack.channel.toa import measure_toa
from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.geometry.floorplan import floor_plan
from raytrack.io import load_building
from raytrack.simulation.scenario import ScenarioConfig, scenario_bias_map
from raytrack.simulation.trajectory import TruthTrajectory
from raytrack.tracing.paths import Paths

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_mismatch import TRACKERS, print_table, track_case  # noqa: E402

DATA = Path(__file__).resolve().parent / "data" / "sionna"


def load_log(name: str, seconds: float | None = None, data: Path = DATA) -> dict:
    """The fixture of map ``name`` in ``data``, cut to its first ``seconds``."""
    with np.load(data / f"{name}.npz") as f:
        log = {k: f[k] for k in f.files}
    log["header"] = json.loads(str(log["header"]))
    if seconds is not None:
        t = log["time_s"]
        keep_t = int(np.searchsorted(t, t[0] + seconds - 1e-9))
        for k in ("time_s", "position_m", "velocity_m_s"):
            log[k] = log[k][:keep_t]
        keep = log["epoch"] < keep_t
        for k in ("epoch", "anchor", "tau_s", "a_re", "a_im", "num_reflections", "num_refractions",
                  "num_diffractions"):
            log[k] = log[k][keep]
    return log


def sionna_paths(log: dict, anchor: int, frequency_hz: float) -> Paths:
    """One anchor's Sionna paths to every walk position, as a :class:`Paths` (no geometry).

    Only what a receiver sees is filled in: delay, complex amplitude, receiver, and
    interaction counts (``order`` = reflections + diffractions). Interaction points,
    angles and transfer matrices are not in the log (NaN / zero).
    """
    sel = np.flatnonzero(log["anchor"] == anchor)
    sel = sel[np.lexsort((log["tau_s"][sel], log["epoch"][sel]))]
    n = len(sel)
    tau = log["tau_s"][sel].astype(np.float64)
    refl, refr, diff = (log[k][sel].astype(np.int64) for k in ("num_reflections", "num_refractions",
                                                                 "num_diffractions"))
    z, nan3 = np.zeros(n), np.full((n, 3), np.nan)
    return Paths(
        tx_m=np.asarray(log["anchors_m"][anchor], dtype=np.float64), rx_m=np.asarray(log["position_m"], np.float64),
        frequency_hz=float(frequency_hz), rx_index=log["epoch"][sel].astype(np.int64), order=refl + diff,
        interaction=np.zeros((n, 1), np.int8), surface=np.full((n, 1), -1, np.int64),
        material=np.full((n, 1), -1, np.int64), vertices_m=np.full((n, 1, 3), np.nan),
        length_m=tau * SPEED_OF_LIGHT_M_S, delay_s=tau, excess_delay_s=z,
        gain=log["a_re"][sel].astype(np.float64) + 1j * log["a_im"][sel].astype(np.float64),
        transfer=np.zeros((n, 2, 2), np.complex128), aod_theta_rad=z, aod_phi_rad=z, aoa_theta_rad=z,
        aoa_phi_rad=z, los=(refl + refr + diff) == 0, num_transmissions=refr, virtual_tx_m=nan3,
        delay_gradient_s_m=np.zeros((n, 3)), reflection_residual_rad=z,
    )


def receive(log: dict, radio, frequency_hz: float, rng: np.random.Generator) -> np.ndarray:
    """``(T, M)`` TOA of every anchor at every epoch through ``radio`` (NaN: not detected)."""
    T, M = len(log["time_s"]), len(log["anchor_ids"])
    toa = np.full((T, M), np.nan)
    for m in range(M):
        got = measure_toa(sionna_paths(log, m, frequency_hz), T, bandwidth_hz=radio.bandwidth_hz, rng=rng,
                          noise_power=radio.noise_power_relative(), method=radio.detection,
                          threshold_db=radio.threshold_db)
        jitter = rng.normal(0.0, radio.toa_jitter_s, T) if radio.toa_jitter_s > 0 else 0.0
        toa[:, m] = got.toa_s + jitter
    return toa


def truth_of(log: dict) -> TruthTrajectory:
    """The walk the log was traced along."""
    return TruthTrajectory(time_s=log["time_s"], position_m=log["position_m"], velocity_m_s=log["velocity_m_s"],
                           name=str(log["header"]["trajectory"]))


def run_map(name: str, seconds: float | None, particles: int, seed: int, cli_dir: Path | None,
            data: Path = DATA) -> list[dict]:
    building = load_building(name)
    plan = floor_plan(building)
    log = load_log(name, seconds, data)
    ids = [str(a) for a in log["anchor_ids"]]
    if ids != [a.id for a in building.anchors]:
        raise SystemExit(f"{name}: the log's anchors {ids} are not the map's")
    truth = truth_of(log)
    cfg = ScenarioConfig(seconds=float(truth.time_s[-1] - truth.time_s[0]), particles=particles, seed=seed)
    traced = scenario_bias_map(building, plan, cfg, np.random.default_rng([seed, 8]))
    assumed = cfg.radio
    other_rx = replace(assumed, bandwidth_hz=250e6, noise_figure_db=assumed.noise_figure_db + 6, toa_jitter_s=0.3e-9)
    rng = np.random.default_rng([seed, 7])
    f = float(log["header"]["frequency_hz"])
    rows = []
    for case, radio in (("sionna", assumed), ("sionna-receiver", other_rx)):
        toa = receive(log, radio, f, rng)
        rows += track_case(name, case, seed, building, truth, toa, plan, traced, plan, cfg, particles)
        if cli_dir is not None:
            rows += cli_rows(name, case, seed, building, truth, toa, cli_dir, particles)
    told = scenario_bias_map(building, plan, replace(cfg, radio=other_rx), np.random.default_rng([seed, 8]))
    rows += [r for r in track_case(name, "sionna-receiver-known", seed, building, truth, toa, plan, told, plan, cfg,
                                   particles) if r["tracker"] in ("pf", "pf-free")]
    return rows


def cli_rows(name, case, seed, building, truth, toa, work: Path, particles: int) -> list[dict]:
    """``raytrack track --map`` and map-free ``raytrack track`` on the log written as CSV."""
    from bench_track_datasets import _table, _track

    from raytrack.tracking.metrics import track_metrics

    folder = work / f"{name}-{case}-{seed}"
    folder.mkdir(parents=True, exist_ok=True)
    anchors, meas = folder / "ANCHORS.csv", folder / "MEAS.csv"
    anchors.write_text("anchor_id,x_m,y_m,z_m\n" + "".join(
        f"{a.id},{float(a.position_m[0])!r},{float(a.position_m[1])!r},{float(a.position_m[2])!r}\n" for a in building.anchors))
    lines = ["time_s,anchor_id,toa_s\n"]
    for t, row in zip(truth.time_s, toa):
        lines += [f"{float(t)!r},{a.id},{'' if not np.isfinite(v) else repr(float(v))}\n" for a, v in zip(building.anchors, row)]
    meas.write_text("".join(lines))
    out = []
    for tracker, extra in (("track --map", ["--map", name, "--cache-dir", str(work / "cache")]), ("track", [])):
        est = folder / ("est_map.csv" if extra else "est_free.csv")
        _track([*extra, "--anchors", str(anchors), "--measurements", str(meas), "--particles", str(particles),
                "--seed", str(seed), "--out", str(est)])
        e = _table(est)
        states = np.column_stack([e["x_m"], e["y_m"], e["vx_m_s"], e["vy_m_s"]])
        m = track_metrics(states, truth.state, truth.time_s)
        out.append({"map": name, "case": case, "seed": seed, "tracker": tracker, "rmse_m": m.rmse_m, "p95_m": m.p95_m,
                    "over_v_max": m.frac_over_speed, "wall_crossings": float("nan"), "coverage_95": float("nan"),
                    "missing": float(np.mean(~np.isfinite(toa)))})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", nargs="+", default=["office", "lcorridor", "shoebox"])
    ap.add_argument("--seconds", type=float, help="track only the first SECONDS of each log (default: all)")
    ap.add_argument("--particles", type=int, default=4000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--data", type=Path, default=DATA, help="folder of the <map>.npz logs (default: %(default)s)")
    ap.add_argument("--cli", action="store_true", help="also track the logs through `raytrack track`")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="raytrack-sionna-logs-") as tmp:
        cli_dir = Path(tmp) if args.cli else None
        rows = [r for name in args.maps for seed in args.seeds
                for r in run_map(name, args.seconds, args.particles, seed, cli_dir, args.data)]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"Sionna RT 2.2 channels along raytrack's walks, {args.particles} particles, seeds {args.seeds}; "
          "no post-processing for any tracker")
    trackers = TRACKERS + (("track --map", "track") if args.cli else ())
    print_table(rows, args.maps, trackers)


if __name__ == "__main__":
    main()
