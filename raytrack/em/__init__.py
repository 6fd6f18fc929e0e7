"""raytrack.em — the electromagnetics of path gains.

* :mod:`raytrack.em.fresnel` — ITU-R P.2040 half-space and single-layer slab coefficients,
  Brewster angle, through-wall excess delay;
* :mod:`raytrack.em.antenna` — antenna patterns (C_θ, C_φ) and spherical frames;
* :mod:`raytrack.em.jones` — the polarimetric transfer matrix of a polyline path and its
  complex gain, in NVIDIA Sionna RT's conventions;
* :mod:`raytrack.em.interactions` — ``InteractionType``, the interaction codes (Sionna RT's).
"""

from __future__ import annotations

from raytrack.em.antenna import (
    AntennaPattern,
    direction_to_angles,
    get_pattern,
    half_wave_dipole,
    isotropic,
    short_dipole,
    spherical_unit_vectors,
)
from raytrack.em.fresnel import (
    brewster_angle_rad,
    half_space_coefficients,
    single_pass_transmission,
    slab_coefficients,
    slab_excess_delay_s,
)
from raytrack.em.interactions import InteractionType
from raytrack.em.jones import path_directions, path_gain, path_transfer

__all__ = [
    "AntennaPattern",
    "InteractionType",
    "brewster_angle_rad",
    "direction_to_angles",
    "get_pattern",
    "half_space_coefficients",
    "half_wave_dipole",
    "isotropic",
    "path_directions",
    "path_gain",
    "path_transfer",
    "short_dipole",
    "single_pass_transmission",
    "slab_coefficients",
    "slab_excess_delay_s",
    "spherical_unit_vectors",
]
