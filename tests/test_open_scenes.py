"""Sionna RT's own small scenes from the command line: a closed metal box as a room, and open scenes.

The scenes in tests/data/sionna/{box,box_one_screen,simple_reflector,floor_wall,simple_wedge}
are Sionna RT 2.2's bundled ones, copied unchanged (the box with a screen traces with no
flag: ``auto`` takes the closed box for a room); reference_<scene>.json holds the specular paths
Sionna finds in them (make_reference.py there). ``raytrack trace`` with the documented
flags must find the same paths: the same count per (TX, RX, objects met), lengths within
1e-4 m (Sionna is float32), gains within 1e-3 relative for 95 % of the paths and 1e-2 for
all (Sionna's float32 interaction points move its gains by ~0.5 % on short legs, see
test_tracing_sionna.py).
"""

from __future__ import annotations

import json
import shutil
import tomllib
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import trimesh

from raytrack.cli import main
from raytrack.errors import GeometryError, MapError, RaytrackWarning
from raytrack.geometry.building import make_building
from raytrack.geometry.shells import ROOM_DEPTH_M, body_depths_m
from raytrack.geometry.surfaces import face_bodies, signed_volume, volume_tolerance_m3
from raytrack.io import load_building
from raytrack.io.sidecar import dump_sidecar, parse_sidecar
from raytrack.materials import itu_material
from raytrack.tracing import trace
from tests.scenes import box_quads, quads_building

DATA = Path(__file__).parent / "data" / "sionna"
CONCRETE = itu_material("concrete", 0.2)
# scene -> the flags its trace needs: the box is a closed shell holding TX and RX, the others are open
SCENES = {"box": ["--wall-model", "thin"], "box_one_screen": [], "simple_reflector": ["--allow-outside"],
          "floor_wall": ["--allow-outside"], "simple_wedge": ["--allow-outside"]}


def _reference(scene: str) -> dict:
    return json.loads((DATA / f"reference_{scene}.json").read_text())


def _cli_paths(capsys, xml: Path, header: dict, flags: list[str]) -> dict:
    """Per TX, the ``trace --json`` document of all receivers."""
    out = {}
    for t, tx in enumerate(header["tx_positions_m"]):
        argv = ["trace", str(xml), "--tx", *map(repr, tx), "--max-order", str(header["solver"]["max_depth"]),
                "--transmission", "none", "--json", *flags]
        for p in header["rx_positions_m"]:
            argv += ["--rx", *map(repr, p)]
        code = main(argv)
        captured = capsys.readouterr()
        assert code == 0, captured.err
        out[t] = json.loads(captured.out)
    return out


def _compare(scene: str, docs: dict, building, ref: dict) -> None:
    part_of_surface = [building.part_names[int(p)] for p in building.surfaces.part_index]
    expected, got = defaultdict(list), defaultdict(list)
    for p in ref["paths"]:
        expected[(p["tx"], p["rx"], tuple(p["objects"]))].append(p)
    for t, doc in docs.items():
        for rec in doc["paths"]:
            got[(t, rec["rx_index"], tuple(part_of_surface[s] for s in rec["surfaces"]))].append(rec)
    assert sum(map(len, got.values())) == len(ref["paths"]), \
        f"{scene}: {sum(map(len, got.values()))} paths vs Sionna's {len(ref['paths'])}"
    assert set(got) == set(expected), f"{scene}: missing {sorted(set(expected) - set(got))[:4]}, " \
                                      f"extra {sorted(set(got) - set(expected))[:4]}"
    worst_len, gain_err = 0.0, []
    for key, refs in expected.items():
        mine = got[key]
        assert len(mine) == len(refs), f"{scene} {key}: {len(mine)} paths vs Sionna's {len(refs)}"
        for r, m in zip(sorted(refs, key=lambda p: p["length_m"]), sorted(mine, key=lambda p: p["length_m"])):
            worst_len = max(worst_len, abs(m["length_m"] - r["length_m"]))
            a_ref = complex(r["a_re"], r["a_im"])
            gain_err.append(abs(complex(m["gain_re"], m["gain_im"]) - a_ref) / abs(a_ref))
    gain_err = np.array(gain_err)
    assert worst_len < 1e-4, f"{scene}: max length error {worst_len:.2e} m"
    assert np.percentile(gain_err, 95) < 1e-3, f"{scene}: p95 relative gain error {np.percentile(gain_err, 95):.2e}"
    assert gain_err.max() < 1e-2, f"{scene}: max relative gain error {gain_err.max():.2e}"


@pytest.mark.parametrize("scene", list(SCENES))
def test_cli_trace_matches_sionna(scene, capsys):
    ref = _reference(scene)
    xml = DATA / ref["header"]["scene_xml"]
    docs = _cli_paths(capsys, xml, ref["header"], SCENES[scene])
    _compare(scene, docs, load_building(xml, wall_model="thin" if scene == "box" else None), ref)


def test_box_is_a_room_without_any_flag(capsys):
    """``auto`` takes the closed 10 x 10 x 5 m metal box for a room: the same paths as ``--wall-model thin``."""
    ref = _reference("box")
    xml = DATA / ref["header"]["scene_xml"]
    b = load_building(xml)
    assert b.wall_model == "thin" and b.surfaces.two_sided.all()
    docs = _cli_paths(capsys, xml, ref["header"], [])
    _compare("box", docs, b, ref)
    assert main(["trace", str(xml), "--wall-model", "solid", "--tx", "1.3", "-2.1", "1.7", "--rx", "3.6", "2.7",
                 "1.1"]) == 2
    err = capsys.readouterr().err
    assert "inside a wall or solid" in err and "part 'box'" in err and "--wall-model thin" in err, err


@pytest.mark.parametrize("scene", ["simple_reflector", "simple_wedge"])
def test_open_scene_needs_allow_outside(scene, capsys):
    ref = _reference(scene)
    xml = DATA / ref["header"]["scene_xml"]
    tx, rx = ref["header"]["tx_positions_m"][0], ref["header"]["rx_positions_m"][0]
    assert main(["trace", str(xml), "--tx", *map(repr, tx), "--rx", *map(repr, rx)]) == 2
    err = capsys.readouterr().err
    assert "outside the building" in err and "--allow-outside" in err and err.count("\n") == 1, err


def test_sidecar_declares_the_open_scene_and_the_room(tmp_path, capsys):
    """``allow_outside = true`` and ``[wall_models]`` in NAME.toml do what the flags do."""
    for scene in ("simple_reflector", "box"):
        shutil.copytree(DATA / scene, tmp_path / scene)
    (tmp_path / "simple_reflector" / "simple_reflector.toml").write_text("allow_outside = true\n")
    (tmp_path / "box" / "box.toml").write_text('[wall_models]\n"bo*" = "solid"\n')
    ref = _reference("simple_reflector")
    xml = tmp_path / "simple_reflector" / "simple_reflector.xml"
    b = load_building(xml)
    assert b.allow_outside and b.summary()["allow_outside"] is True
    _compare("simple_reflector", _cli_paths(capsys, xml, ref["header"], []), b, ref)
    solid = load_building(tmp_path / "box" / "box.xml")  # the sidecar makes the shell a solid block
    assert solid.wall_model == "solid" and not solid.surfaces.two_sided.any()
    assert load_building(tmp_path / "box" / "box.xml", wall_model="auto").wall_model == "thin", \
        "an explicit wall model overrides the sidecar's [wall_models]"
    assert main(["maps", "show", str(tmp_path / "box" / "box.xml"), "--wall-model", "thin", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["wall_model"] == "thin"
    with pytest.raises(GeometryError, match="part 'box'"):
        trace(solid, [1.3, -2.1, 1.7], np.array([[3.6, 2.7, 1.1]]))


def test_sidecar_keys_parse_dump_and_refuse_bad_values():
    s = parse_sidecar({"allow_outside": True, "solid_thickness": "declared",
                       "wall_models": {"room*": "thin", "Room_big": "solid", "*": "auto"}}, "m.toml")
    assert s.allow_outside is True and s.solid_thickness == "declared"
    assert s.wall_model_for("ROOM_BIG") == "solid" and s.wall_model_for("room_2") == "thin"
    assert s.wall_model_for("pillar") == "auto" and parse_sidecar({}).wall_model_for("x") is None
    back = parse_sidecar(tomllib.loads(dump_sidecar(s)), "m.toml")
    assert (back.allow_outside, back.solid_thickness, back.wall_models) == (True, "declared", s.wall_models)
    for data, match in [({"allow_outside": 1}, "allow_outside must be true or false"),
                        ({"wall_models": {"a*": "thick"}}, r"wall_models\.\"a\*\" must be one of auto, thin, solid"),
                        ({"wall_models": ["a"]}, "wall_models must be a table"),
                        ({"solid_thickness": "nominal"}, "solid_thickness must be one of measured, declared")]:
        with pytest.raises(MapError, match=match):
            parse_sidecar(data, "m.toml")


# ------------------------------------------------------------------ the room-shell rule


def _boxes(sizes: dict[str, tuple], inward: bool = False, **kw):
    """Closed boxes (one part each) side by side along x, 1 m apart."""
    quads, parts, x = [], [], 0.0
    for i, size in enumerate(sizes.values()):
        quads += box_quads((x, 0, 0), (x + size[0], size[1], size[2]), inward=inward)
        parts += [i] * 6
        x += size[0] + 1.0
    return quads_building(quads, [CONCRETE] * len(sizes), names=list(sizes), parts=parts, **kw)


def test_a_box_deep_everywhere_is_a_room_and_a_thin_one_a_solid():
    sizes = {"room": (3.0, 2.5, ROOM_DEPTH_M), "closet": (3.0, 2.5, 0.95 * ROOM_DEPTH_M), "slab": (5.0, 4.0, 0.2)}
    for inward in (False, True):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            b = _boxes(sizes, inward=inward, wall_model="auto")
        flipped = [str(w.message) for w in caught if issubclass(w.category, RaytrackWarning)]
        s = b.surfaces
        two = {name: s.two_sided[s.part_index == i] for i, name in enumerate(sizes)}
        assert two["room"].all() and not two["closet"].any() and not two["slab"].any(), (inward, two)
        np.testing.assert_allclose(s.thickness_m[s.part_index == 0], 0.2)  # a room's walls: the material's
        # a room shell wound inward is left alone; the solids wound inward are turned outward, with a warning each
        assert len(flipped) == (2 if inward else 0) and not any("'room'" in m for m in flipped), flipped
        assert b.wall_model == "mixed"
    forced = _boxes(sizes, wall_model="solid")
    assert not forced.surfaces.two_sided.any(), "wall_model 'solid' makes the room a solid block"
    per_part = make_building(forced.mesh.vertices, forced.mesh.faces, forced.face_part, list(sizes),
                             [CONCRETE] * 3, name="p", part_wall_models=["solid", "thin", None])
    s = per_part.surfaces
    assert not s.two_sided[s.part_index == 0].any() and s.two_sided[s.part_index == 1].all()
    assert not s.two_sided[s.part_index == 2].any()


def test_depth_is_the_thinnest_inward_distance():
    quads = box_quads((0, 0, 0), (4.0, 3.0, 2.5), inward=False) + box_quads((6, 0, 0), (7, 0.3, 2), inward=False)
    b = quads_building(quads, [CONCRETE, CONCRETE], parts=[0] * 6 + [1] * 6, wall_model="thin")
    v, f, fp = b.mesh.vertices, b.mesh.faces, b.face_part
    body, closed, _ = face_bodies(f, fp)
    volume = signed_volume(v, f, body, len(closed))
    np.testing.assert_allclose(sorted(body_depths_m(v, f, body, closed, volume)), [0.3, 2.5], atol=1e-9)
    np.testing.assert_allclose(sorted(body_depths_m(v, f[:, ::-1], body, closed, -volume)), [0.3, 2.5], atol=1e-9)
    assert np.isinf(body_depths_m(v, f, body, closed, volume, np.array([False, True]))[0])


@pytest.mark.parametrize("name", ["office", "mall", "lcorridor", "shoebox"])
def test_bundled_maps_find_no_room_shell(name):
    """Detection unchanged: every closed, outward body of a bundled map is still a solid."""
    b = load_building(name)
    v, f, fp = b.mesh.vertices, b.mesh.faces, b.face_part
    body, closed, _ = face_bodies(f, fp)
    volume = signed_volume(v, f, body, len(closed))
    solid_body = closed & (volume > volume_tolerance_m3(v))  # the rule before room shells
    first = np.full(b.surfaces.two_sided.shape, len(f))
    np.minimum.at(first, b.face_surface, np.arange(len(f)))
    np.testing.assert_array_equal(b.surfaces.two_sided, ~solid_body[body[first]])
    depth = body_depths_m(v, f, body, closed, volume)
    assert np.all(depth[solid_body] < ROOM_DEPTH_M / 1.5), depth[solid_body].max()  # no solid near the threshold
    assert b.wall_model == ("thin" if name == "shoebox" else "mixed") and not b.allow_outside


def test_declared_thickness_for_solid_slabs(tmp_path):
    """``solid_thickness = "declared"``: a solid wall's slab is the sidecar's thickness_m, not its measured depth."""
    wall = trimesh.creation.box(extents=(4.0, 0.3, 2.5))
    path = tmp_path / "wall.stl"
    wall.export(path)
    (tmp_path / "wall.toml").write_text('default_material = { itu = "concrete", thickness_m = 0.2 }\n')
    measured = load_building(path)
    assert measured.wall_model == "solid"
    s = measured.surfaces
    big = np.abs(s.normal[:, 1]) > 0.9  # the two faces of the wall
    np.testing.assert_allclose(s.thickness_m[big], 0.3, atol=1e-9)
    np.testing.assert_allclose(sorted(s.thickness_m[~big]), [2.5, 2.5, 4.0, 4.0], atol=1e-9)
    (tmp_path / "wall.toml").write_text('solid_thickness = "declared"\n'
                                        'default_material = { itu = "concrete", thickness_m = 0.2 }\n')
    declared = load_building(path)
    assert declared.wall_model == "solid" and not declared.surfaces.two_sided.any()
    np.testing.assert_allclose(declared.surfaces.thickness_m, 0.2)
    tx, rx = np.array([0.0, -3.0, 0.2]), np.array([[0.3, 3.0, 0.1]])  # on either side of the wall
    through = [trace(b, tx, rx, max_order=0, allow_outside=True) for b in (measured, declared)]
    assert [int(p.num_transmissions[0]) for p in through] == [1, 1]
    assert abs(through[1].gain[0]) > abs(through[0].gain[0]), "0.2 m of concrete lets more through than 0.3 m"
    (tmp_path / "wall.toml").write_text('solid_thickness = "declared"\ndefault_material = "concrete"\n')
    np.testing.assert_allclose(load_building(path).surfaces.thickness_m[big], 0.3, atol=1e-9)  # nothing declared
