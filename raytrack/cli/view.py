"""``raytrack view``: open a recording in the Rerun viewer, or summarise it headlessly."""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path

from raytrack.cli.plural import plural

HELP = "open a .rrd recording in the Rerun viewer (or summarise it with --stats)"
DESCRIPTION = """\
Open FILE.rrd (written by `raytrack simulate --rrd` or `raytrack track --rrd`) in the
Rerun viewer that ships with rerun-sdk. Where no viewer can run (no display), print how
to inspect the file headlessly instead.

--stats prints, without a viewer, every entity path of the recording with its row
count, instance count (points, strips, ...) and timelines ("step": one row per epoch,
"time": seconds), read back with rerun.chunk.RrdReader.
"""

EPILOG = """\
examples:
  raytrack view run.rrd
  raytrack view run.rrd --stats
  raytrack view run.rrd --stats --json
"""

HEADLESS_HINT = """\
No viewer can run here (no DISPLAY/WAYLAND_DISPLAY, or no `rerun` binary). To inspect
{path} headlessly:
  raytrack view {path} --stats     entities, rows, instances and timelines
  rerun rrd verify {path}          check that the file loads
  rerun rrd stats {path}           chunk and row statistics
  rerun rrd print {path}           dump the chunks
  python -c "from rerun.chunk import RrdReader; print(RrdReader('{path}').stream().to_chunks())"
Or copy the file to a machine with a display and run `rerun {path}` there."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help=HELP, description=DESCRIPTION, epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("file", metavar="FILE.rrd", help="Rerun recording")
    p.add_argument("--stats", action="store_true", help="print the entity summary instead of opening a viewer")
    p.add_argument("--json", action="store_true", help="with --stats: print one JSON object")
    p.set_defaults(func=run)


def viewer_binary() -> str | None:
    """The ``rerun`` viewer of the running interpreter's rerun-sdk (beside ``python``),
    else the one on PATH, else None."""
    name = "rerun.exe" if sys.platform == "win32" else "rerun"
    beside = Path(sys.executable).parent / name
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    return shutil.which("rerun")


def can_display(environ: Mapping[str, str] | None = None, platform: str | None = None) -> bool:
    """True where a native window can open: macOS, Windows, or an X11/Wayland display."""
    env = os.environ if environ is None else environ
    plat = sys.platform if platform is None else platform
    return plat in ("darwin", "win32") or bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def format_summary(path: Path, summary: dict[str, dict]) -> str:
    """The ``--stats`` table."""
    rows = sum(e["rows"] for e in summary.values())
    lines = [f"{path}: {plural(len(summary), 'entity', 'entities')}, {plural(rows, 'row')}",
             f"  {'entity':<44} {'rows':>7} {'instances':>10}  timelines"]
    for name, e in summary.items():
        ranges = ", ".join(f"{t} {lo:g}..{hi:g}" for t, (lo, hi) in e["ranges"].items())
        lines.append(f"  {name:<44} {e['rows']:>7} {e['instances']:>10}  {'static' if e['static'] else ranges}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from raytrack.errors import InputError
    from raytrack.viz.inspect import recording_complete, summarize_rrd

    path = Path(args.file)
    if not path.is_file():
        raise InputError(f"{path}: no such recording file")
    complete = recording_complete(path)
    if not complete:
        print(f"raytrack view: warning: {path} is incomplete: it has no footer (its writer was killed before it "
              "finished); what follows is only the part written before", file=sys.stderr)
    if args.stats:
        summary = summarize_rrd(path)
        if args.json:
            json.dump({"file": str(path), "complete": complete, "entities": summary}, sys.stdout, indent=1)
            sys.stdout.write("\n")
        else:
            print(format_summary(path, summary))
        return 0
    viewer = viewer_binary()
    if viewer and can_display():
        return subprocess.call([viewer, str(path)])
    summary = summarize_rrd(path)  # at least say whether the file is sound
    what = "a valid recording" if complete else "an INCOMPLETE recording (no footer)"
    print(f"{path}: {what} of {plural(len(summary), 'entity', 'entities')}.")
    print(HEADLESS_HINT.format(path=path))
    return 0
