"""Edge diffraction around the corner of the L corridor: received power and first-arrival bias.

    python benchmarks/bench_diffraction.py [--tx 10 1.25 2.5] [--step 0.25] [--draws 20] [--seed 0]
                                           [--max-order 2] [--png benchmarks/figures/diffraction_lcorridor.png]

The transmitter is anchor A2 of the bundled ``lcorridor`` (in the 20 m arm, 7.5 m before
the corner); the receivers stand on the 15 m arm's centre line x = 18.75 m at 1.2 m, from
the corner square (y = 0.75 m, in sight of the TX) to the arm's end (y = 14.25 m), so the
line passes from line of sight into the corner's shadow. Each receiver is traced at
``--max-order`` reflections (direct path through up to 2 walls, as ``raytrack simulate``
does) three ways: without diffraction ("off"), with the first-order diffracted paths only
(the specular trace and ``trace_diffraction`` joined: "edge"), and with
``TraceConfig(diffraction=True)``, which adds the paths with a reflection before or after
the edge ("on").

Per receiver:

* (a) the received power Σ|a|² (relative to the transmit power, isotropic antennas, the
  map's 6.5 GHz);
* (b) the first-arrival bias b = τ̂ − d/c in metres (× c) of the default receiver,
  ``raytrack.channel.toa.measure_toa`` at 500 MHz (threshold detector, raised cosine),
  noise-free; next to it the geometric first path's excess (the earliest traced path,
  detected or not) and, with the simulator's link budget (``RadioConfig()``: −14.3 dBm
  EIRP, 6 dB noise figure, 30 dB processing gain), the share of ``--draws`` noise draws in
  which anything is detected.

Prints the table (one row per receiver) and a summary; writes the two panels to ``--png``
(matplotlib; ``--no-png`` skips it). Then, for 1 TX (anchor A1) × ``--receivers`` random
free-space receivers at 1.2 m on ``lcorridor`` and the office (``--no-counts`` skips it):
the specular, first-order diffracted and reflection–diffraction path counts, and the
seconds each stage takes (median of 3 warm calls).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from raytrack.channel.metrics import first_delay_s, total_power
from raytrack.channel.toa import measure_toa
from raytrack.constants import SPEED_OF_LIGHT_M_S
from raytrack.em.interactions import DIFFRACTION
from raytrack.geometry.floorplan import floor_plan, free_space_points
from raytrack.io import load_building
from raytrack.simulation.measurements import RadioConfig
from raytrack.tracing import Tracer, TraceConfig
from raytrack.tracing.diffraction import trace_diffraction
from raytrack.tracing.edge_reflection import edge_reflection_paths, find_edge_reflections
from raytrack.tracing.paths import concatenate
from raytrack.tracing.wedges import wedges_of

FIGURE = Path(__file__).resolve().parent / "figures" / "diffraction_lcorridor.png"
BANDWIDTH_HZ = 500e6


def receivers(step_m: float) -> np.ndarray:
    """The line x = 18.75 m, z = 1.2 m, y from 0.75 to 14.25 m."""
    y = np.arange(0.75, 14.25 + 1e-9, step_m)
    return np.column_stack([np.full(len(y), 18.75), y, np.full(len(y), 1.2)])


def traced(tracer: Tracer, tx_m: np.ndarray, rx_m: np.ndarray, mode: str):
    """The paths of ``mode``: "off", "edge" (first-order diffraction only) or "on"."""
    if mode == "edge":
        return concatenate([tracer.trace(tx_m, rx_m), trace_diffraction(tracer.scene, tx_m, rx_m,
                                                                        config=tracer.config)])
    return tracer.trace(tx_m, rx_m, diffraction=mode == "on")


def link(paths, tx_m: np.ndarray, rx_m: np.ndarray, draws: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Power, noise-free bias, geometric first-path excess and detection share per receiver."""
    r = len(rx_m)
    d = np.linalg.norm(rx_m - tx_m, axis=1)
    with np.errstate(divide="ignore"):
        power_db = 10 * np.log10(total_power(paths, r))
    clean = measure_toa(paths, r, bandwidth_hz=BANDWIDTH_HZ, rng=None, snr_db=np.inf)
    radio = RadioConfig()
    noise = radio.noise_power_relative()
    detected = np.zeros(r)
    for _ in range(draws):
        noisy = measure_toa(paths, r, bandwidth_hz=BANDWIDTH_HZ, rng=rng, noise_power=noise,
                            threshold_db=radio.threshold_db)
        detected += noisy.detected
    first = np.full(r, -1)
    order = np.lexsort((paths.delay_s, paths.rx_index))
    rows, at = np.unique(paths.rx_index[order], return_index=True)
    first[rows] = order[at]
    first_is_edge = np.zeros(r, dtype=bool)
    first_is_edge[rows] = np.any(paths.interaction[first[rows]] == DIFFRACTION, axis=1)
    return {
        "paths": np.bincount(paths.rx_index, minlength=r),
        "diffracted": np.bincount(paths.rx_index[np.any(paths.interaction == DIFFRACTION, axis=1)], minlength=r),
        "power_db": power_db,
        "bias_m": clean.nlos_bias_s * SPEED_OF_LIGHT_M_S,
        "excess_m": first_delay_s(paths, r) * SPEED_OF_LIGHT_M_S - d,
        "first_is_edge": first_is_edge,
        "detected": detected / max(draws, 1),
    }


def table(rx_m: np.ndarray, off: dict, edge: dict, on: dict) -> str:
    head = ("| y m | power off / edge / on dB | bias off / edge / on m | first-path excess off / on m "
            "| first path on | detected off / on |")
    lines = [head, "|---" * (head.count("|") - 1) + "|"]
    for i, y in enumerate(rx_m[:, 1]):
        lines.append(
            f"| {y:.2f} | {off['power_db'][i]:.1f} / {edge['power_db'][i]:.1f} / {on['power_db'][i]:.1f} "
            f"| {off['bias_m'][i]:.2f} / {edge['bias_m'][i]:.2f} / {on['bias_m'][i]:.2f} "
            f"| {off['excess_m'][i]:.2f} / {on['excess_m'][i]:.2f} | {'edge' if on['first_is_edge'][i] else 'specular'} "
            f"| {off['detected'][i]:.2f} / {on['detected'][i]:.2f} |")
    return "\n".join(lines)


def summary(rx_m: np.ndarray, off: dict, edge: dict, on: dict, shadow_from_m: float) -> str:
    y = rx_m[:, 1]
    deep = y >= shadow_from_m
    first = on["first_is_edge"]

    def span(x: np.ndarray) -> str:
        return f"{np.nanmin(x):.2f} .. {np.nanmax(x):.2f}"

    return "\n".join([
        f"receivers with y >= {shadow_from_m:g} m (no reflection reaches them, only the direct path through "
        f"two walls; {deep.sum()} receivers):",
        f"  power off {off['power_db'][deep].max():.1f} .. {off['power_db'][deep].min():.1f} dB, "
        f"edge {edge['power_db'][deep].max():.1f} .. {edge['power_db'][deep].min():.1f} dB, "
        f"on {on['power_db'][deep].max():.1f} .. {on['power_db'][deep].min():.1f} dB",
        f"  over off: edge adds {span(edge['power_db'][deep] - off['power_db'][deep])} dB, "
        f"on adds {span(on['power_db'][deep] - off['power_db'][deep])} dB "
        f"(the reflections at the edge: {span(on['power_db'][deep] - edge['power_db'][deep])} dB over edge)",
        f"  noise-free bias off {span(off['bias_m'][deep])} m, edge {span(edge['bias_m'][deep])} m, "
        f"on {span(on['bias_m'][deep])} m",
        f"  detected with the link budget: {off['detected'][deep].mean():.2f} off, {on['detected'][deep].mean():.2f} on "
        f"(noise {10 * np.log10(RadioConfig().noise_power_relative()):.1f} dB per sample, relative to the TX power)",
        f"first path is the edge's at {first.sum()} of {len(y)} receivers (y = {y[first].min():g} .. "
        f"{y[first].max():g} m); there the power changes by at most "
        f"{np.abs(on['power_db'] - off['power_db'])[first].max():.1f} dB and the bias by "
        f"{span((on['bias_m'] - off['bias_m'])[first])} m (on − off)",
        f"in sight of the TX (y <= 2.5 m) the power changes by at most "
        f"{np.abs(on['power_db'] - off['power_db'])[y <= 2.5].max():.1f} dB",
    ])


def plot(path: Path, rx_m: np.ndarray, off: dict, edge: dict, on: dict, tx_m: np.ndarray) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    y = rx_m[:, 1]
    fig, (a, b) = plt.subplots(2, 1, figsize=(7.0, 6.4), sharex=True)
    a.plot(y, off["power_db"], "o-", ms=3, color="tab:gray", label="specular + through-wall")
    a.plot(y, edge["power_db"], "-", lw=1, color="tab:purple", label="+ first-order edge diffraction")
    a.plot(y, on["power_db"], "o-", ms=3, color="tab:cyan", label="+ reflections before/after the edge")
    a.set_ylabel("received power Σ|a|² (dB)")
    a.set_title(f"lcorridor, TX {tx_m.tolist()} m, receivers x = 18.75 m, z = 1.2 m")
    a.legend(loc="upper right")
    a.grid(alpha=0.3)
    b.plot(y, off["bias_m"], "o-", ms=3, color="tab:gray", label="detected − d, without diffraction")
    b.plot(y, edge["bias_m"], "-", lw=1, color="tab:purple", label="detected − d, first-order diffraction")
    b.plot(y, on["bias_m"], "o-", ms=3, color="tab:cyan", label="detected − d, diffraction=True (both)")
    b.plot(y, on["excess_m"], "--", color="tab:blue", lw=1, label="earliest path − d, with diffraction")
    b.set_ylabel("first-arrival bias × c (m)")
    b.set_xlabel("receiver y (m); the corner's edge is at y = 2.5 m")
    b.set_ylim(-1.6, None)  # room below the curves for the legend
    b.legend(loc="lower right", fontsize=8)
    b.grid(alpha=0.3)
    for ax in (a, b):
        ax.axvline(2.5, color="k", lw=0.8, ls=":")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def counts(name: str, num_rx: int, seed: int) -> str:
    """Path counts and stage times for 1 TX × ``num_rx`` receivers on map ``name``."""
    building = load_building(name)
    xy = free_space_points(floor_plan(building), num_rx, np.random.default_rng(seed))
    rx = np.column_stack([xy, np.full(len(xy), 1.2)])
    tx = building.anchors[0].position_m
    tracer = Tracer(building, TraceConfig(max_order=2))
    scene, w = tracer.scene, wedges_of(tracer.scene)

    def timed(f):
        f()
        runs = []
        for _ in range(3):
            t0 = time.perf_counter()
            out = f()
            runs.append(time.perf_counter() - t0)
        return out, float(np.median(runs))

    spec, t_spec = timed(lambda: tracer.trace(tx, rx))
    first, t_first = timed(lambda: trace_diffraction(scene, tx, rx, config=tracer.config))
    pts, t_find = timed(lambda: find_edge_reflections(scene, w, tx, rx))
    both, t_field = timed(lambda: edge_reflection_paths(scene, w, pts, tx, rx, building.frequency_hz, tracer.config))
    return (f"| {name} | {scene.num_surfaces} | {len(w)} | {len(spec):,} | {len(first):,} | {len(both):,} "
            f"| {t_spec:.3f} | {t_first:.3f} | {t_find:.3f} | {t_field:.3f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tx", nargs=3, type=float, default=[10.0, 1.25, 2.5], metavar=("X", "Y", "Z"))
    ap.add_argument("--step", type=float, default=0.25, help="receiver spacing, m")
    ap.add_argument("--draws", type=int, default=20, help="noise draws per receiver for the detection share")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-order", type=int, default=2)
    ap.add_argument("--png", type=Path, default=FIGURE)
    ap.add_argument("--no-png", action="store_true")
    ap.add_argument("--receivers", type=int, default=1000, help="receivers of the path counts")
    ap.add_argument("--no-counts", action="store_true")
    args = ap.parse_args()

    building = load_building("lcorridor")
    tx = np.array(args.tx)
    rx = receivers(args.step)
    tracer = Tracer(building, TraceConfig(max_order=args.max_order))
    t0 = time.perf_counter()
    rng = np.random.default_rng(args.seed)
    off, edge, on = (link(traced(tracer, tx, rx, mode), tx, rx, args.draws, rng) for mode in ("off", "edge", "on"))
    print(table(rx, off, edge, on))
    no_specular = rx[:, 1][(off["paths"] - off["diffracted"]) <= 1]  # at most the through-wall direct path
    print()
    print(summary(rx, off, edge, on, float(no_specular.min()) if len(no_specular) else float(rx[-1, 1])))
    print(f"({len(rx)} receivers, order {args.max_order}, three traces and {3 * args.draws} noise draws each in "
          f"{time.perf_counter() - t0:.2f} s)")
    if not args.no_png:
        plot(args.png, rx, off, edge, on, tx)
        print(f"wrote {args.png}")
    if not args.no_counts:
        print(f"\n1 TX (A1) x {args.receivers} receivers, order 2; seconds: median of 3 warm calls")
        print("| map | surfaces | wedges | specular | first-order diffracted | reflection-diffraction "
              "| s specular | s first-order | s find refl.-diffr. | s their field |")
        print("|---" * 10 + "|")
        for name in ("lcorridor", "office"):
            print(counts(name, args.receivers, args.seed))


if __name__ == "__main__":
    main()
