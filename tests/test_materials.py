"""ITU-R P.2040 materials: the Recommendation's formulas, ranges and errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from raytrack.constants import VACUUM_PERMITTIVITY_F_M
from raytrack.errors import FrequencyRangeError, MaterialError
from raytrack.materials import ITU_MATERIAL_NAMES, custom_material, is_itu_material, itu_material, material_table

# (a, b, c, d, f_lo GHz, f_hi GHz) typed in again from ITU-R P.2040-3 Table 3.
TABLE3 = {
    "concrete": (5.24, 0, 0.0462, 0.7822, 1, 100),
    "brick": (3.91, 0, 0.0238, 0.16, 1, 40),
    "plasterboard": (2.73, 0, 0.0085, 0.9395, 1, 100),
    "wood": (1.99, 0, 0.0047, 1.0718, 0.001, 100),
    "glass": (6.31, 0, 0.0036, 1.3394, 0.1, 100),
    "ceiling_board": (1.48, 0, 0.0011, 1.0750, 1, 100),
    "chipboard": (2.58, 0, 0.0217, 0.7800, 1, 100),
    "plywood": (2.71, 0, 0.33, 0, 1, 40),
    "marble": (7.074, 0, 0.0055, 0.9262, 1, 60),
    "floorboard": (3.66, 0, 0.0044, 1.3515, 50, 100),
    "metal": (1, 0, 1e7, 0, 1, 100),
    "very_dry_ground": (3, 0, 0.00015, 2.52, 1, 10),
    "medium_dry_ground": (15, -0.1, 0.035, 1.63, 1, 10),
    "wet_ground": (30, -0.4, 0.15, 1.30, 1, 10),
}


def test_every_table3_material_is_known():
    assert set(TABLE3) == set(ITU_MATERIAL_NAMES)


@pytest.mark.parametrize("name", sorted(TABLE3))
def test_formulas_at_several_frequencies(name):
    a, b, c, d, lo, hi = TABLE3[name]
    m = itu_material(name)
    for f_ghz in np.geomspace(lo, hi, 5):
        f = f_ghz * 1e9
        eps = a * f_ghz**b  # ITU-R P.2040 eq. 28
        sigma = c * f_ghz**d  # eq. 29
        assert math.isclose(m.relative_permittivity(f), eps, rel_tol=1e-12), (name, f_ghz)
        assert math.isclose(m.conductivity_s_m(f), sigma, rel_tol=1e-12), (name, f_ghz)
        eta = m.complex_relative_permittivity(f)
        assert math.isclose(eta.real, eps, rel_tol=1e-12)
        assert math.isclose(-eta.imag, sigma / (VACUUM_PERMITTIVITY_F_M * 2 * math.pi * f), rel_tol=1e-12)


def test_reference_values():
    concrete = itu_material("concrete")
    assert math.isclose(concrete.relative_permittivity(3.5e9), 5.24)
    assert math.isclose(concrete.conductivity_s_m(3.5e9), 0.1231, rel_tol=1e-3)  # 0.0462 · 3.5^0.7822


def test_sionna_spellings():
    for spelling in ("concrete", "itu_concrete", "mat-itu_concrete", "ITU Concrete"):
        assert is_itu_material(spelling)
        assert itu_material(spelling).name == "concrete"


def test_out_of_range_frequency_names_material_and_range():
    with pytest.raises(FrequencyRangeError, match=r"'floorboard'.*50 GHz.*100 GHz.*6\.5 GHz"):
        itu_material("floorboard").relative_permittivity(6.5e9)
    with pytest.raises(FrequencyRangeError, match="'brick'"):
        itu_material("brick").conductivity_s_m(41e9)
    with pytest.raises(FrequencyRangeError, match="positive"):
        itu_material("glass").relative_permittivity(-1.0)


def test_unknown_material_lists_the_known_ones():
    with pytest.raises(MaterialError, match="unknown material 'unobtainium'.*concrete.*wet_ground"):
        itu_material("unobtainium")


def test_custom_material_and_table():
    door = custom_material("door", relative_permittivity=2.0, conductivity_s_m=0.01, thickness_m=0.04)
    assert door.relative_permittivity(2.4e9) == 2.0 and door.conductivity_s_m(60e9) == 0.01
    table = material_table([door, itu_material("metal", 0.002)], 6.5e9)
    np.testing.assert_allclose(table["thickness_m"], [0.04, 0.002])
    assert table["eta"].shape == (2,) and np.all(table["eta"].imag < 0)


@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True),
       st.floats(min_value=-1.0, max_value=1.0))
def test_invalid_custom_parameters_are_material_errors(eps, sigma, thickness):
    valid = all(map(math.isfinite, (eps, sigma))) and eps >= 1 and sigma >= 0 and thickness >= 1e-4
    if valid:
        custom_material("x", eps, sigma, thickness)
    else:
        with pytest.raises(MaterialError):
            custom_material("x", eps, sigma, thickness)


@pytest.mark.parametrize("thickness", [0.0, 1e-6, -0.1])
def test_degenerate_thickness_is_refused(thickness):
    with pytest.raises(MaterialError, match="thickness"):
        custom_material("wall", relative_permittivity=4.0, conductivity_s_m=0.01, thickness_m=thickness)
