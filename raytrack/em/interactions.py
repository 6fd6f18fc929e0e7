"""Kinds of interaction along a path, coded as NVIDIA Sionna RT 2.x codes them.

:class:`InteractionType` has the names and values of Sionna RT 2.2's
``sionna.rt.constants.InteractionType`` (bit flags: NONE 0, SPECULAR 1, DIFFUSE 2,
REFRACTION 4, DIFFRACTION 8), so ``Paths.interaction`` reads like Sionna's
``Paths.interactions``. raytrack produces three of them: ``NONE`` (padding after a
path's last interaction), ``SPECULAR`` (a specular reflection) and ``REFRACTION`` (a
transmission straight through a wall: like Sionna's thin-wall refraction it bends no
ray). ``DIFFUSE`` and ``DIFFRACTION`` are named so that Sionna data can be read; the
field functions reject them.

Text outputs (``raytrack trace`` JSON/NDJSON/Parquet, the CLI table) name the kinds by
:data:`INTERACTION_NAMES` ("reflection", "transmission"), not by code.
"""

from __future__ import annotations

from enum import IntEnum


class InteractionType(IntEnum):
    """Interaction codes, equal to Sionna RT 2.2's ``InteractionType``."""

    NONE = 0
    SPECULAR = 1
    DIFFUSE = 2
    REFRACTION = 4
    DIFFRACTION = 8


NONE = InteractionType.NONE
REFLECTION = InteractionType.SPECULAR
"""raytrack's name for a specular reflection (the same member)."""
TRANSMISSION = InteractionType.REFRACTION
"""raytrack's name for a transmission through a wall (the same member)."""
DIFFRACTION = InteractionType.DIFFRACTION
"""An edge diffraction (:mod:`raytrack.tracing.diffraction`, UTD)."""

TRACED = (InteractionType.SPECULAR, InteractionType.REFRACTION)
"""The kinds raytrack traces and computes fields for."""

INTERACTION_NAMES = {NONE: "none", REFLECTION: "reflection", TRANSMISSION: "transmission"}
"""Code → the name text outputs use."""

ALL_INTERACTION_NAMES = {**INTERACTION_NAMES, DIFFRACTION: "diffraction"}
"""Code → name of every kind raytrack computes, edge diffraction included. The specular
tracer's outputs use :data:`INTERACTION_NAMES`; diffracted paths come from
:func:`raytrack.tracing.diffraction.trace_diffraction`, outside the main trace so far."""

CODES_HELP = "codes are 0 (NONE, padding), 1 (SPECULAR: reflection), 4 (REFRACTION: transmission)"


def bad_code_message(i: int, j: int, code: int) -> str:
    """The error for an interaction code the field functions do not take."""
    try:
        what = f" ({InteractionType(int(code)).name}, not traced by raytrack)"
    except ValueError:
        what = ""
    return f"interaction[{i}, {j}] = {int(code)}{what}: {CODES_HELP}"
