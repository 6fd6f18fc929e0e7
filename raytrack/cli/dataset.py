"""``raytrack dataset``: simulated episodes as Parquet tables, here or on a Dask cluster."""

from __future__ import annotations

import argparse
import sys

from raytrack.cli.arguments import add_allow_outside, add_diffraction, add_scattering, add_wall_model, scattering_fields

HELP = "generate a dataset of simulated episodes (Parquet) for other trackers and models"
DESCRIPTION = """\
Generate a dataset of simulated tracking episodes for other people's trackers and
models. An episode is a map, its anchors, a trajectory that a person could walk
(inside free space, never through a wall, within --v-max-m-s and --a-max-m-s2) and,
per epoch and anchor: TOA, RSS, the LOS/NLOS label, the true distance, the first-path
excess delay, the walls crossed and every traced path (delay, gain, order, angles,
Doppler shift, surfaces, materials); with --with-cir also the band-limited CIR.
The edge-diffracted paths (interaction code 8) are traced to the receivers in a wall's
shadow (--diffraction shadow, the default; on: to every receiver; off: none);
--scattering adds the diffusely scattered paths (code 2); dataset.json's radio records
both.

Output in DIR (readable with pandas, polars, DuckDB or Hugging Face datasets, no
raytrack needed):
  TABLE/SPLIT-KKKKK-of-NNNNN.parquet
                   tables episodes, anchors, truth, measurements, paths, cir, in
                   shards of up to --episodes-per-shard consecutive episodes (one
                   row group per episode); splits train, validation and test (the
                   last 2 x N//10 episodes, N//10 each)
  dataset.json     schema version, full configuration, versions, map file digests,
                   the surfaces of each map, episode seeds and splits, the shards
  README.md        the dataset card: YAML front matter (licence, one config per
                   table), every column with its meaning and unit

Episode i uses map i mod (number of maps) and draws everything from
numpy.random.SeedSequence(--seed, spawn_key=(i,)): the same command gives
byte-identical files whatever the number of workers.

Each episode is staged atomically (its tables into DIR/.tmp, fsynced, the folder then
renamed into DIR/.parts); when all episodes of a shard are staged, the shard is written
table by table (temporary file, fsync, rename; the episodes table last) and its staged
episodes removed. A killed run leaves no partial file; rerunning the same command (or
adding --resume) checks what is there, redoes any shard that is not whole and computes
only the missing episodes. A worker that dies mid-run has its tasks rescheduled (and
failed tasks are retried --retries times).

Scale-out: by default a local Dask cluster with one worker process per core
(--workers 1 runs in this process); --scheduler tcp://HOST:PORT uses an existing
dask.distributed cluster, whose workers need raytrack, the same maps and access to DIR.
"""

EPILOG = """\
examples:
  raytrack dataset office --out data/office --episodes 100
  raytrack dataset office mall lcorridor --out data/mix --episodes 1000 --with-cir --seed 7
  raytrack dataset office --out data/office --episodes 100 --resume
  raytrack dataset mall --out /shared/mall --episodes 10000 --scheduler tcp://10.0.0.5:8786
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dataset", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("maps", metavar="MAP", nargs="+", help="bundled map names (`raytrack maps list`) or mesh files")
    p.add_argument("--out", metavar="DIR", required=True, help="dataset folder (new, empty, or the same dataset)")
    p.add_argument("--episodes", type=int, required=True, metavar="N", help="number of episodes")
    e = p.add_argument_group("episodes")
    e.add_argument("--seconds", type=float, default=20.0, metavar="T", help="duration of an episode (default 20)")
    e.add_argument("--rate-hz", type=float, default=10.0, metavar="R", help="epochs per second (default 10)")
    e.add_argument("--trajectory", choices=("mixed", "random-walk", "waypoints"), default="mixed",
                   help="random walks, the map's named walks (random start, direction and speed), or either "
                        "(default mixed)")
    e.add_argument("--v-max-m-s", type=float, default=1.5, metavar="V", help="largest truth speed (default 1.5)")
    e.add_argument("--a-max-m-s2", type=float, default=2.0, metavar="A",
                   help="largest truth acceleration (default 2.0)")
    e.add_argument("--min-anchors", type=int, default=None, metavar="K",
                   help="use a random subset of at least K of the map's anchors per episode (default: all)")
    e.add_argument("--seed", type=int, default=0, metavar="S", help="dataset seed (default 0)")
    r = p.add_argument_group("radio")
    r.add_argument("--max-order", type=int, default=2, metavar="K", help="reflections traced (default 2)")
    r.add_argument("--frequency-hz", type=float, default=None, metavar="F", help="carrier (default: the map's)")
    r.add_argument("--bandwidth-hz", type=float, default=500e6, metavar="B", help="receiver bandwidth (default 500e6)")
    add_diffraction(r, default="shadow", help_tail="default shadow")
    add_scattering(r)
    r.add_argument("--with-cir", action="store_true", help="also write the band-limited CIR of every link")
    add_wall_model(r)
    add_allow_outside(r)
    o = p.add_argument_group("files")
    o.add_argument("--episodes-per-shard", type=int, default=100, metavar="K",
                   help="most episodes in one file of a table (default 100)")
    o.add_argument("--license", default="cc-by-4.0", metavar="ID",
                   help="licence of the data, for the card's front matter (default cc-by-4.0)")
    x = p.add_argument_group("execution")
    where = x.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="K",
                       help="local worker processes (default: one per core; 1 = in this process)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS", help="use an existing Dask scheduler")
    x.add_argument("--retries", type=int, default=3, metavar="N", help="retries of a failed episode (default 3)")
    again = x.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true", help="finish the dataset already in DIR")
    again.add_argument("--overwrite", action="store_true", help="delete the dataset in DIR and start again")
    x.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from raytrack.cli.plural import plural
    from raytrack.datasets.config import DatasetConfig
    from raytrack.datasets.runner import run_dataset
    from raytrack.simulation.measurements import RadioConfig

    radio = replace(RadioConfig(), max_order=args.max_order, frequency_hz=args.frequency_hz,
                    bandwidth_hz=args.bandwidth_hz, diffraction=args.diffraction, **scattering_fields(args))
    cfg = DatasetConfig(maps=tuple(args.maps), episodes=args.episodes, seconds=args.seconds, rate_hz=args.rate_hz,
                        trajectory=args.trajectory, v_max_m_s=args.v_max_m_s, a_max_m_s2=args.a_max_m_s2,
                        min_anchors=args.min_anchors, radio=radio, with_cir=args.with_cir, seed=args.seed,
                        episodes_per_shard=args.episodes_per_shard, license=args.license,
                        wall_model=args.wall_model, allow_outside=args.allow_outside)

    def log(msg: str) -> None:
        if not args.quiet:
            print(msg, file=sys.stderr)

    s = run_dataset(cfg, args.out, workers=args.workers, scheduler=args.scheduler, resume=args.resume,
                    overwrite=args.overwrite, retries=args.retries, progress=not args.quiet, log=log)
    if not args.quiet:
        rows = sum(s.rows.values())
        rate = f": {s.episodes_per_s:.2f} episodes/s, {s.rows_per_s:,.0f} rows/s" if s.written else ""
        print(f"{s.root}: wrote {plural(s.written, 'episode')} ({rows:,} {'row' if rows == 1 else 'rows'}) and "
              f"{plural(s.shards_written, 'shard')} per table in {s.seconds:.1f} s{rate}; "
              f"{s.already_done + s.written} of {s.episodes} complete")
    return 0
