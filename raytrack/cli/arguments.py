"""argparse types shared by the commands: a bad value is argparse's one-line error naming the flag."""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path

from raytrack.errors import InputError, RaytrackError


def positive_finite(what: str) -> Callable[[str], float]:
    """An argparse type: a finite number > 0 (``inf`` and ``nan`` parse as floats but are no ``what``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number of {what}") from None
        if not 0 < value < math.inf:
            raise argparse.ArgumentTypeError(f"must be a finite number of {what} > 0, got {text!r}")
        return value

    return parse


MIN_PARTICLES = 100
"""Fewer particles give no usable spread (one particle reports a covariance of zero)."""
MAX_PARTICLES = 2_000_000
"""About 350 bytes of working memory per particle and step: 2 M is ≈ 0.7 GB."""


def particle_count(text: str) -> int:
    """An argparse type: an integer number of particles in ``[MIN_PARTICLES, MAX_PARTICLES]``."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number of particles") from None
    if not MIN_PARTICLES <= value <= MAX_PARTICLES:
        raise argparse.ArgumentTypeError(
            f"must be between {MIN_PARTICLES} and {MAX_PARTICLES:,} particles (about 350 bytes each per step), "
            f"got {value:,}")
    return value


def same_file(a: Path, b: Path) -> bool:
    """Whether two paths name one file (through links too); paths that do not exist compare resolved."""
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
        return a.resolve() == b.resolve()
    except OSError:
        return False


def check_output(out: str | os.PathLike, inputs: Sequence[tuple[str, str | os.PathLike | None]]) -> Path:
    """Refuse, before any work, an ``--out`` that cannot be written or is one of ``inputs`` (one line, naming --out).

    Parameters
    ----------
    out : path
    inputs : sequence of (label, path or None)
        What the run reads or writes besides ``out`` (``("--measurements", path)``, the
        files of the map, ``("--rrd", path)``); None entries are skipped.

    Returns
    -------
    Path
        ``out`` with ``~`` expanded.
    """
    target = Path(out).expanduser()
    folder = target.parent
    if target.is_dir():
        raise InputError(f"--out {out} is a folder; give a file name")
    if target.exists() and not target.is_file():
        raise InputError(f"--out {out} exists and is not a regular file; refusing to replace it")
    if not folder.is_dir():
        raise InputError(f"--out {out}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise InputError(f"--out {out}: folder {folder} is not writable")
    for label, path in inputs:
        if path is not None and same_file(target, Path(path).expanduser()):
            raise InputError(f"--out {out} is the same file as {label} {path}; refusing to overwrite it")
    return target


def map_inputs(map_arg: str | None) -> list[tuple[str, Path]]:
    """``("an input of the map", file)`` for the mesh, sidecar and files a map reads (none for an unknown map)."""
    if not map_arg:
        return []
    from raytrack.catalog import map_files, resolve_map

    try:
        return [("an input of the map", f) for f in map_files(resolve_map(map_arg))]
    except RaytrackError:
        return []  # loading the map reports it


WALL_MODEL_HELP = ("how closed bodies are read: auto (default: the sidecar's, else per body: a closed body is a "
                   "solid unless it is a room shell at least 2 m deep from every face), thin (every surface a "
                   "two-sided sheet of its material's thickness, as Sionna RT), solid (every body closed and solid); "
                   "overrides the sidecar's wall_model and [wall_models]")


def add_wall_model(parser: argparse.ArgumentParser) -> None:
    """``--wall-model auto|thin|solid``: ``load_building(..., wall_model=...)`` (None: the sidecar's)."""
    parser.add_argument("--wall-model", choices=("auto", "thin", "solid"), default=None, help=WALL_MODEL_HELP)


def add_allow_outside(parser: argparse.ArgumentParser) -> None:
    """``--allow-outside``: ``TraceConfig(allow_outside=True)``, for open scenes."""
    parser.add_argument("--allow-outside", action="store_true",
                        help="accept a TX/RX outside the map's bounding box (an open scene: a reflector, a floor "
                             "and a wall, a wedge, a street); a map's sidecar may say allow_outside = true")



def add_diffraction(parser, default: object = False, help_tail: str = "off by default") -> None:
    """``--diffraction [on|shadow|off]``: ``TraceConfig.diffraction`` (bare: on)."""
    parser.add_argument("--diffraction", nargs="?", const=True, default=default, type=diffraction_mode,
                        metavar="on|shadow|off",
                        help="also trace the edge-diffracted paths TX -> edge -> RX (UTD; walls are opaque to "
                             "them) and, with reflections traced, those with one reflection before or after the "
                             "edge; 'shadow' only to the receivers whose direct path a wall takes 10 dB or more "
                             f"from, where a diffracted path can arrive first; bare --diffraction is on; {help_tail}")


def diffraction_mode(text: str) -> bool | str:
    """An argparse type: ``on``/``off``/``shadow`` → True/False/"shadow"."""
    modes = {"on": True, "off": False, "shadow": "shadow"}
    if text not in modes:
        raise argparse.ArgumentTypeError(f"{text!r} is not a diffraction mode (on, shadow or off)")
    return modes[text]


def unit_interval(what: str) -> Callable[[str], float]:
    """An argparse type: a number in ``[0, 1]`` (``nan`` parses as a float but is no ``what``)."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number (a {what} in [0, 1])") from None
        if not 0.0 <= value <= 1.0:
            raise argparse.ArgumentTypeError(f"must be a {what} in [0, 1], got {text!r}")
        return value

    return parse


SCATTERING_TILE_M = 0.5
"""Default side of the tiles of a rough wall (m), as ``TraceConfig.scattering_tile_m``."""


def add_scattering(parser, *, unset: bool = False) -> None:  # noqa: ANN001 - a parser or an argument group
    """``--scattering``, ``--scattering-tile-m M``, ``--scattering-coefficient S``: the diffusely scattered paths.

    The three map onto the fields of the same names of ``TraceConfig`` and ``RadioConfig``;
    a tile side or a coefficient out of range is argparse's error naming its flag. With
    ``unset`` every flag defaults to None, so that a radio read from elsewhere (``raytrack
    track --radio-from``) keeps its own values unless a flag is given.
    """
    parser.add_argument("--scattering", action="store_true", default=None if unset else False,
                        help="also trace the paths scattered diffusely off rough walls (materials with a "
                             "scattering_coefficient > 0, or all with --scattering-coefficient); off by default")
    parser.add_argument("--scattering-tile-m", type=positive_finite("metres"),
                        default=None if unset else SCATTERING_TILE_M, metavar="M",
                        help=f"side of the square tiles rough walls are cut into, m (default {SCATTERING_TILE_M:g})")
    parser.add_argument("--scattering-coefficient", type=unit_interval("scattering coefficient"), default=None,
                        metavar="S",
                        help="with --scattering: S in [0, 1] for every material instead of each material's own")


def scattering_fields(args: argparse.Namespace) -> dict:
    """The ``scattering``, ``scattering_tile_m`` and ``scattering_coefficient`` of :func:`add_scattering`'s flags."""
    return {"scattering": bool(args.scattering), "scattering_tile_m": float(args.scattering_tile_m),
            "scattering_coefficient": args.scattering_coefficient}
