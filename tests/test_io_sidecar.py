"""The TOML sidecar: schema, material rules, strict validation, write → read identity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from raytrack.errors import MapError, MaterialError
from raytrack.io.sidecar import TOP_KEYS, dump_sidecar, parse_sidecar, read_sidecar, tomllib
from raytrack.materials import custom_material, itu_material

EXAMPLE = """
name = "office"
frequency_hz = 6.5e9
wall_model = "auto"
default_material = "concrete"
floor_height_m = 0.0
tracking_height_m = 1.2
default_trajectory = "tour"
[materials]
"outer*" = "concrete"
"partition*" = { itu = "plasterboard", thickness_m = 0.1 }
"door*" = { name = "door_wood", relative_permittivity = 2.0, conductivity_s_m = 0.01, thickness_m = 0.04 }
"Door_main" = "metal"
[[anchors]]
id = "A1"
position_m = [1.0, 1.0, 2.5]
[[anchors]]
id = "A2"
position_m = [5, 1, 2.5]
[trajectories.tour]
waypoints_m = [[1, 1, 1.2], [5, 1, 1.2]]
speed_m_s = 1.2
loop = true
"""


def test_schema_example_parses():
    s = parse_sidecar(tomllib.loads(EXAMPLE), "office.toml")
    assert (s.name, s.frequency_hz, s.wall_model, s.tracking_height_m) == ("office", 6.5e9, "auto", 1.2)
    assert s.default_material.material == itu_material("concrete")
    assert [a.id for a in s.anchors] == ["A1", "A2"]
    np.testing.assert_array_equal(s.anchors[1].position_m, [5.0, 1.0, 2.5])
    t = s.trajectories["tour"]
    assert t.loop and t.speed_m_s == 1.2 and t.waypoints_m.shape == (2, 3)
    assert s.default_trajectory == "tour"


def test_rule_order_exact_name_then_first_glob_case_insensitive():
    s = parse_sidecar(tomllib.loads(EXAMPLE))
    assert s.rule_for("OUTER_wall_3").material == itu_material("concrete")
    assert s.rule_for("partition_1").material == itu_material("plasterboard", 0.1)
    assert s.rule_for("door_7").material == custom_material("door_wood", 2.0, 0.01, 0.04)
    # "door*" comes first in the file, but an exact name wins over any glob
    assert s.rule_for("door_main").material == itu_material("metal")
    assert s.rule_for("ceiling") is None
    assert s.rule_for("outer*").pattern == "outer*"
    # without an exact match, the first glob in file order wins
    s2 = parse_sidecar({"materials": {"wall*": "brick", "wall_a*": "wood"}})
    assert s2.rule_for("wall_a1").material.name == "brick"


def test_dump_then_parse_is_identity():
    s = parse_sidecar(tomllib.loads(EXAMPLE), "x.toml")
    text = dump_sidecar(s, comment="two lines\nof comment")
    assert text.startswith("# two lines\n# of comment\n")
    back = parse_sidecar(tomllib.loads(text), "x.toml")
    for key in ("name", "frequency_hz", "wall_model", "floor_height_m", "tracking_height_m", "default_trajectory",
                "materials", "default_material"):
        assert getattr(back, key) == getattr(s, key), key
    assert [(a.id, a.position_m.tolist()) for a in back.anchors] == [(a.id, a.position_m.tolist()) for a in s.anchors]
    np.testing.assert_array_equal(back.trajectories["tour"].waypoints_m, s.trajectories["tour"].waypoints_m)


def test_custom_material_frequency_range_round_trips():
    s = parse_sidecar({"materials": {"x": {"relative_permittivity": 3.0, "conductivity_s_m": 0.1,
                                           "frequency_range_hz": [1e9, math.inf]}}})
    m = s.materials[0].material
    assert m.frequency_range_hz == (1e9, math.inf) and m.name == "x"
    back = parse_sidecar(tomllib.loads(dump_sidecar(s)))
    assert back.materials[0].material == m


@pytest.mark.parametrize("data,match", [
    ({"nmae": "typo"}, r"unknown key\(s\) 'nmae'; allowed: name, frequency_hz"),
    ({"materials": {"a": {"itu": "concrete", "thicknes_m": 1}}}, r"materials.a: unknown key\(s\) 'thicknes_m'"),
    ({"anchors": [{"id": "A", "position_m": [1, 2]}]}, r"anchors\[0\].position_m must be 3 numbers"),
    ({"anchors": [{"id": "A", "position_m": [1, 2, "x"]}]}, r"anchors\[0\].position_m must be a number"),
    ({"anchors": [{"id": "A", "position_m": [1, 2, 3]}, {"id": "A", "position_m": [1, 2, 3]}]}, "duplicate id"),
    ({"anchors": {"id": "A"}}, r"anchors must be an array of tables"),
    ({"frequency_hz": -1.0}, "frequency_hz must be > 0"),
    ({"frequency_hz": True}, "frequency_hz must be a number"),
    ({"tracking_height_m": math.nan}, "tracking_height_m must be finite"),
    ({"wall_model": "solidish"}, "wall_model must be one of auto, thin, solid"),
    ({"default_trajectory": "nope"}, "default_trajectory 'nope' is not defined"),
    ({"trajectories": {"t": {"waypoints_m": [[0, 0, 1]]}}}, r"trajectories.t.waypoints_m must be a list of at least 2"),
    ({"trajectories": {"t": {"waypoints_m": [[0, 0, 1], [1, 1]]}}}, "mixes 2- and 3-number"),
    ({"trajectories": {"t": {"waypoints_m": [[0, 0], [1, 1]], "loop": 1}}}, "loop must be true or false"),
    ({"materials": {"a": {"itu": "glass", "relative_permittivity": 2}}}, "'itu' takes only thickness_m"),
    ({"materials": {"a": {"relative_permittivity": 2}}}, "missing conductivity_s_m"),
    ({"materials": {"a": {"itu": "glass", "thickness_m": -0.1}}}, r"materials.a.thickness_m must be >= 0"),
    ({"materials": ["concrete"]}, "materials must be a table"),
])
def test_bad_values_name_the_key(data, match):
    with pytest.raises(MapError, match=match):
        parse_sidecar(data, "plan.toml")


def test_unknown_material_is_a_material_error_naming_file_and_key():
    with pytest.raises(MaterialError, match=r"plan.toml: materials.\"wall\*\": unknown material 'unobtainium'"):
        parse_sidecar({"materials": {"wall*": "unobtainium"}}, "plan.toml")
    with pytest.raises(MaterialError, match=r"relative permittivity a=0.5 must be >= 1"):
        parse_sidecar({"materials": {"x": {"relative_permittivity": 0.5, "conductivity_s_m": 0}}}, "plan.toml")


def test_read_sidecar_file_errors(tmp_path):
    with pytest.raises(MapError, match="sidecar not found"):
        read_sidecar(tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(MapError, match=r"bad.toml: invalid TOML"):
        read_sidecar(bad)
    bad.write_bytes(b"\xff\xfe\x00name")
    with pytest.raises(MapError, match=r"bad.toml: not a UTF-8 text file"):
        read_sidecar(bad)


HUGE = "9" * 400  # an integer TOML reads exactly and float() cannot hold


@pytest.mark.parametrize("text,where", [
    (f"frequency_hz = {HUGE}", "frequency_hz"),
    (f"floor_height_m = -{HUGE}", "floor_height_m"),
    (f"tracking_height_m = {HUGE}", "tracking_height_m"),
    (f'[materials]\n"w*" = {{ itu = "glass", thickness_m = {HUGE} }}', r'materials."w\*".thickness_m'),
    (f'[materials]\nw = {{ relative_permittivity = {HUGE}, conductivity_s_m = 0 }}', "materials.w.relative_permittivity"),
    (f'[materials]\nw = {{ relative_permittivity = 2, conductivity_s_m = {HUGE} }}', "materials.w.conductivity_s_m"),
    (f'[materials]\nw = {{ relative_permittivity = 2, conductivity_s_m = 0, frequency_range_hz = [0, {HUGE}] }}',
     "materials.w.frequency_range_hz"),
    (f'[[anchors]]\nid = "A"\nposition_m = [0, {HUGE}, 1]', r"anchors\[0\].position_m"),
    (f"[trajectories.t]\nwaypoints_m = [[0, 0], [{HUGE}, 1]]", r"trajectories.t.waypoints_m\[1\]"),
    (f"[trajectories.t]\nwaypoints_m = [[0, 0], [1, 1]]\nspeed_m_s = {HUGE}", "trajectories.t.speed_m_s"),
])
def test_a_number_too_large_for_a_float_names_file_and_key(tmp_path, text, where):
    path = tmp_path / "plan.toml"
    path.write_text(text + "\n")
    with pytest.raises(MapError, match=rf"plan.toml: {where} is too large for a float, got an integer of \d+ hex"):
        read_sidecar(path)


@pytest.mark.parametrize("text,match", [
    ("x = " + "9" * 5000, r"plan.toml: invalid TOML: Exceeds the limit \(4300 digits\)"),  # tomllib's ValueError
    ("frequency_hz = 0x" + "f" * 5000, r"plan.toml: frequency_hz is too large for a float, got an integer of 5000 hex"),
    ("frequency_hz = [0x" + "f" * 5000 + "]", r"plan.toml: frequency_hz must be a number, got a list holding an integer"),
    ("frequency_hz = inf", r"plan.toml: frequency_hz must be finite, got inf"),
    ("frequency_hz = nan", r"plan.toml: frequency_hz must be finite, got nan"),
    ('[[anchors]]\nid = 0x' + "f" * 5000 + '\nposition_m = [0, 0, 1]', r"anchors\[0\].id must be a non-empty string"),
    ('name = ' + '"' + "n" * 10_000 + '"\nwall_model = "' + "w" * 10_000 + '"', r"wall_model must be one of .*\.\.\.'?$"),
])
def test_numbers_and_values_past_any_limit_are_one_line_errors(tmp_path, text, match):
    path = tmp_path / "plan.toml"
    path.write_text(text + "\n")
    with pytest.raises(MapError, match=match) as info:
        read_sidecar(path)
    assert len(str(info.value)) < 400


def test_read_sidecar_reads_only_a_regular_file_within_the_limit(tmp_path):
    with pytest.raises(MapError, match=r"is a directory, not a sidecar"):
        read_sidecar(tmp_path)
    path = tmp_path / "plan.toml"
    path.write_text('name = "x"\n')
    with pytest.raises(MapError, match=r"plan.toml: 11 bytes, over the 10 bytes limit of a sidecar"):
        read_sidecar(path, max_file_bytes=10)
    assert read_sidecar(path, max_file_bytes=11).name == "x"


# Random sidecar values: any TOML value under any key must give a Sidecar or a clear error.
toml_scalar = st.one_of(st.booleans(), st.integers(-10**6, 10**6), st.integers(), st.sampled_from([10**400, -(16**1000)]),
                        st.floats(allow_nan=True, allow_infinity=True),
                        st.text(max_size=12), st.sampled_from(["concrete", "glass", "floorboard", "auto", "thin"]))
toml_value = st.recursive(toml_scalar, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)), max_leaves=12)
key = st.one_of(st.sampled_from(TOP_KEYS), st.text(max_size=8))
material_spec = st.one_of(toml_value, st.fixed_dictionaries({}, optional={
    k: toml_value for k in ("itu", "name", "relative_permittivity", "conductivity_s_m", "thickness_m",
                            "frequency_range_hz")}))
anchor = st.fixed_dictionaries({}, optional={"id": toml_value, "position_m": toml_value, "height": toml_value})


@settings(max_examples=200, deadline=None)
@given(data=st.dictionaries(key, toml_value, max_size=6),
       materials=st.dictionaries(st.text(max_size=6), material_spec, max_size=3),
       anchors=st.lists(anchor, max_size=3))
def test_random_sidecar_values_raise_only_raytrack_errors(data, materials, anchors):
    data = dict(data)
    if materials:
        data["materials"] = materials
    if anchors:
        data["anchors"] = anchors
    try:
        parse_sidecar(data, "random.toml")
    except (MapError, MaterialError) as exc:
        assert "random.toml" in str(exc), f"error does not name the file: {exc}"


def test_plan_waypoints_walk_at_the_tracking_height():
    s = parse_sidecar({"tracking_height_m": 1.4, "trajectories": {"t": {"waypoints_m": [[0, 0], [3, 4]]}}})
    np.testing.assert_array_equal(s.trajectories["t"].waypoints_m, [[0, 0, 1.4], [3, 4, 1.4]])
    s = parse_sidecar({"trajectories": {"t": {"waypoints_m": [[0, 0], [3, 4]]}}})
    np.testing.assert_array_equal(s.trajectories["t"].waypoints_m[:, 2], [1.0, 1.0])
