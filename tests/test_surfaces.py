"""Planar surfaces and the wall model (raytrack.geometry.surfaces via make_building)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import shapely
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from raytrack.errors import MapError, RaytrackWarning
from raytrack.geometry.building import make_building
from raytrack.geometry.surfaces import merge_surfaces
from raytrack.materials import itu_material

CONCRETE = itu_material("concrete", 0.2)


def box(lo, hi) -> trimesh.Trimesh:
    """Axis-aligned box with outward normals (12 triangles)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    b = trimesh.creation.box(extents=hi - lo)
    b.apply_translation((lo + hi) / 2)
    return b


def triangulate(poly: shapely.Polygon) -> tuple[np.ndarray, np.ndarray]:
    """Counter-clockwise triangles of a polygon (holes respected), vertices shared."""
    tris = shapely.get_parts(shapely.constrained_delaunay_triangles(poly))
    c = np.array([shapely.get_coordinates(t)[:3] for t in tris])
    e1, e2 = c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]
    cw = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    c[cw] = c[cw][:, ::-1]
    v, inv = np.unique(c.reshape(-1, 2), axis=0, return_inverse=True)
    return v, inv.reshape(-1, 3)


def extrude(poly: shapely.Polygon, z0: float, z1: float) -> trimesh.Trimesh:
    """Closed prism of a polygon (with holes) between z0 and z1, outward normals."""
    v2, f2 = triangulate(poly)
    n = len(v2)
    verts = np.vstack([np.column_stack([v2, np.full(n, z0)]), np.column_stack([v2, np.full(n, z1)])])
    faces = [f2[:, ::-1], f2 + n]
    index = {tuple(p): i for i, p in enumerate(v2)}
    for k, ring in enumerate([poly.exterior, *poly.interiors]):
        pts = [index[tuple(p)] for p in np.asarray(ring.coords)[:-1]]
        ccw = ring.is_ccw if k == 0 else not ring.is_ccw  # material on the left
        for a, b in zip(pts, pts[1:] + pts[:1]):
            if not ccw:
                a, b = b, a
            faces.append(np.array([[a, b, b + n], [a, b + n, a + n]]))
    return trimesh.Trimesh(verts, np.vstack(faces), process=False)


def building(parts: dict, **kw):
    """make_building from ``{name: (trimesh, material)}``."""
    v, f, fp, off = [], [], [], 0
    for i, (m, _) in enumerate(parts.values()):
        v.append(m.vertices)
        f.append(m.faces + off)
        fp.append(np.full(len(m.faces), i))
        off += len(m.vertices)
    return make_building(np.vstack(v), np.vstack(f), np.concatenate(fp), list(parts),
                         [m for _, m in parts.values()], name="test", **kw)


def shoebox_mesh(size=(5.0, 4.0, 3.0)) -> trimesh.Trimesh:
    m = box((0, 0, 0), size)
    m.invert()  # normals into the room
    return m


def test_shoebox_gives_six_thin_surfaces():
    # a closed shell is a room only as thin sheets ("auto" turns it outward into a solid block)
    b = building({"room": (shoebox_mesh(), CONCRETE)}, wall_model="thin")
    s = b.surfaces
    assert len(s) == 6, f"expected 6 surfaces, got {len(s)}"
    assert b.wall_model == "thin"
    assert s.two_sided.all() and len(np.unique(s.wall_index)) == 6
    np.testing.assert_allclose(s.thickness_m, 0.2, err_msg="thin surfaces take the material's thickness")
    np.testing.assert_allclose(sorted(s.area_m2), [12, 12, 15, 15, 20, 20], rtol=1e-12)
    centre = np.array([2.5, 2.0, 1.5])
    toward = np.einsum("ij,ij->i", s.normal, centre - s.origin_m)
    assert np.all(toward > 0), f"shoebox normals must face the room, got n·(c-o) = {toward}"
    assert np.all(b.face_surface >= 0) and np.bincount(b.face_surface).tolist() == [2] * 6


def test_solid_box_wall_shares_wall_index_and_measures_depth():
    b = building({"wall": (box((0, 0, 0), (4.0, 0.3, 3.0)), CONCRETE)})
    s = b.surfaces
    assert len(s) == 6 and b.wall_model == "solid"
    assert not s.two_sided.any()
    assert len(np.unique(s.wall_index)) == 1, f"one box is one wall, got wall_index {s.wall_index}"
    big = s.area_m2 > 10
    assert big.sum() == 2
    np.testing.assert_allclose(s.thickness_m[big], 0.3, atol=1e-6, err_msg="thickness = box depth")
    np.testing.assert_allclose(s.normal[big] @ [0, 1, 0], [-1, 1] if s.normal[big][0, 1] < 0 else [1, -1])
    # outward: the plane offset puts each big face at y = 0 or y = 0.3 with the normal leaving the box
    centre = np.array([2.0, 0.15, 1.5])
    assert np.all(np.einsum("ij,ij->i", s.normal, s.origin_m - centre) > 0), "solid normals point out"
    caps = np.isclose(s.area_m2, 0.9)
    np.testing.assert_allclose(s.thickness_m[caps], 4.0, atol=1e-6)


def test_wall_with_door_and_window_polygon():
    """A 4 × 3 m wall, 0.2 m thick, door 1 × 2.1 m (a notch) and window 1 × 1 m (a hole)."""
    profile = shapely.box(0, 0, 4, 3).difference(shapely.box(0.5, 0, 1.5, 2.1)).difference(
        shapely.box(2.5, 1, 3.5, 2))
    m = extrude(profile, 0.0, 0.2)  # profile in (x, y), thickness along z ...
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))  # ... then stand it up
    b = building({"wall": (m, CONCRETE)})
    s = b.surfaces
    big = np.flatnonzero(s.area_m2 > 5)
    assert len(big) == 2, f"the two wall faces are single surfaces, got areas {np.round(s.area_m2, 3)}"
    expected = 12 - 2.1 - 1.0
    for i in big:
        poly = s.polygons[i]
        assert isinstance(poly, shapely.Polygon) and len(poly.interiors) == 1, "window hole kept"
        assert poly.area == pytest.approx(expected, abs=1e-9)
        np.testing.assert_allclose(s.area_m2[i], expected, rtol=1e-12)
        world = s.to_world(i, np.asarray(poly.exterior.coords))
        xz = shapely.Polygon(world[:, [0, 2]])
        notch = shapely.box(0.5, 0, 1.5, 2.1)
        assert xz.intersection(notch).area < 1e-9, "the door notch is outside the surface"
        assert xz.buffer(0).area == pytest.approx(12 - 2.1, abs=1e-9)
    np.testing.assert_allclose(s.thickness_m[big], 0.2, atol=1e-6)
    assert b.wall_model == "solid" and len(np.unique(s.wall_index)) == 1, \
        f"jambs and sill join the wall they bound, got wall_index {s.wall_index}"


def test_l_shaped_floor_is_one_polygon():
    floor = shapely.box(0, 0, 6, 6).difference(shapely.box(3, 3, 6, 6))
    v2, f = triangulate(floor)
    m = trimesh.Trimesh(np.column_stack([v2, np.zeros(len(v2))]), f, process=False)
    b = building({"floor": (m, CONCRETE)})
    s = b.surfaces
    assert len(s) == 1 and len(f) >= 4
    np.testing.assert_allclose(s.area_m2[0], 27.0, rtol=1e-12)
    world = s.to_world(0, np.asarray(s.polygons[0].exterior.coords))
    assert shapely.Polygon(world[:, :2]).symmetric_difference(floor).area < 1e-9
    np.testing.assert_allclose(s.normal[0], [0, 0, 1])
    np.testing.assert_allclose(np.cross(s.u_axis[0], s.v_axis[0]), s.normal[0], atol=1e-12)


def test_coplanar_faces_of_different_materials_or_parts_stay_apart():
    quad = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [2, 1, 0]],
                           [[0, 1, 2], [0, 2, 3], [1, 4, 5], [1, 5, 2]], process=False)
    face_part = np.array([0, 0, 1, 1])
    one = make_building(quad.vertices, quad.faces, np.zeros(4, int), ["a"], [CONCRETE], name="one")
    two = make_building(quad.vertices, quad.faces, face_part, ["a", "b"], [CONCRETE, CONCRETE], name="two")
    glass = make_building(quad.vertices, quad.faces, face_part, ["a", "b"], [CONCRETE, itu_material("glass")],
                          name="glass")
    assert (len(one.surfaces), len(two.surfaces), len(glass.surfaces)) == (1, 2, 2)
    np.testing.assert_allclose(one.surfaces.area_m2, [2.0])


def test_triangles_touching_at_a_vertex_are_separate_surfaces():
    bowtie = trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [1, 1, 0], [2, 1, 0], [2, 2, 0]],
                             [[0, 1, 2], [2, 3, 4]], process=False)
    b = make_building(bowtie.vertices, bowtie.faces, np.zeros(2, int), ["p"], [CONCRETE], name="bowtie")
    assert len(b.surfaces) == 2
    assert all(isinstance(p, shapely.Polygon) for p in b.surfaces.polygons)
    np.testing.assert_allclose(b.surfaces.area_m2, [0.5, 0.5])


def test_l_shaped_solid_wall_has_one_wall_per_leg():
    footprint = shapely.box(0, 0, 4, 0.2).union(shapely.box(0, 0, 0.2, 3))
    b = building({"wall": (extrude(shapely.normalize(footprint), 0.0, 3.0), CONCRETE)})
    s = b.surfaces
    assert b.wall_model == "solid"
    assert len(np.unique(s.wall_index)) == 2, f"two legs, two walls: wall_index {s.wall_index}"
    vertical = np.abs(s.normal[:, 2]) < 0.5
    long_faces = vertical & (s.area_m2 > 5)
    np.testing.assert_allclose(s.thickness_m[long_faces], 0.2, atol=1e-6)
    # the inner and outer faces of one leg share its index; the legs differ
    leg_x = long_faces & (np.abs(s.normal[:, 1]) > 0.9)
    leg_y = long_faces & (np.abs(s.normal[:, 0]) > 0.9)
    assert len(np.unique(s.wall_index[leg_x])) == 1 and len(np.unique(s.wall_index[leg_y])) == 1
    assert s.wall_index[leg_x][0] != s.wall_index[leg_y][0]


def test_wall_model_forcing_and_mixed():
    wall = box((0, 0, 0), (4, 0.3, 3))
    thin = building({"wall": (wall, CONCRETE)}, wall_model="thin")
    assert thin.wall_model == "thin" and thin.surfaces.two_sided.all()
    np.testing.assert_allclose(thin.surfaces.thickness_m, 0.2)
    floor = trimesh.Trimesh([[-1, -1, 0], [5, -1, 0], [5, 5, 0], [-1, 5, 0]], [[0, 1, 2], [0, 2, 3]], process=False)
    mixed = building({"wall": (box((0, 0, 0.5), (4, 0.3, 3)), CONCRETE), "floor": (floor, CONCRETE)})
    assert mixed.wall_model == "mixed"
    with pytest.raises(MapError, match="'floor'.*not closed"):
        building({"wall": (box((0, 0, 0.5), (4, 0.3, 3)), CONCRETE), "floor": (floor, CONCRETE)},
                 wall_model="solid")
    with pytest.warns(RaytrackWarning, match="'room' is a closed body wound inward.*repaired"):
        inward = building({"room": (shoebox_mesh(), CONCRETE)}, wall_model="solid")
    assert inward.wall_model == "solid" and not inward.surfaces.two_sided.any()
    with pytest.raises(MapError, match="wall_model"):
        merge_surfaces(wall, np.zeros(12, int), np.zeros(12, int), [CONCRETE], wall_model="thick")


def test_degenerate_and_duplicate_faces_are_dropped_with_a_warning():
    m = box((0, 0, 0), (4, 0.3, 3))
    v = np.vstack([m.vertices, [[9, 9, 9]]])
    extra = np.array([[0, 1, 1], [m.faces[4][0], m.faces[4][0], len(m.vertices)]])  # repeated vertices
    faces = np.vstack([m.faces[:5], extra[:1], m.faces[5:], m.faces[3:4], extra[1:]])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        b = make_building(v, faces, np.zeros(len(faces), int), ["wall"], [CONCRETE], name="w")
    msgs = [str(w.message) for w in caught if issubclass(w.category, RaytrackWarning)]
    assert any("2 degenerate" in t and "index 5" in t for t in msgs), msgs
    assert any("1 exactly duplicate" in t and "index 13" in t for t in msgs), msgs
    assert len(b.mesh.faces) == 12 and len(b.face_part) == 12
    assert b.wall_model == "solid" and len(b.surfaces) == 6


def test_many_boxes_scale():
    rng = np.random.default_rng(7)
    n = 400
    meshes = []
    for _ in range(n):
        lo = rng.uniform(0, 60, 3)
        size = rng.uniform(0.1, 3.0, 3)
        size[rng.integers(3)] = rng.uniform(0.1, 1.9)  # thinner than a room one way: a solid block
        meshes.append((box(lo, lo + size), CONCRETE))
    b = building({f"box_{i}": m for i, m in enumerate(meshes)})
    s = b.surfaces
    assert len(s) == 6 * n and len(np.unique(s.wall_index)) == n and b.wall_model == "solid"
    assert np.all(np.bincount(s.wall_index) == 6)


def _rotation(q: np.ndarray) -> np.ndarray:
    q = q / np.linalg.norm(q)
    return trimesh.transformations.quaternion_matrix(q)


@settings(max_examples=25, deadline=None)
@given(
    q=st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1),
    t=st.lists(st.floats(-100, 100), min_size=3, max_size=3),
    inward=st.booleans(),
)
def test_surfaces_invariant_under_rigid_motion(q, t, inward):
    m = box((0, 0, 0), (3.0, 0.25, 2.5))
    if inward:
        m.invert()  # turned outward again on the way in: a solid either way
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RaytrackWarning)
        ref = building({"b": (m.copy(), CONCRETE)})
        T = _rotation(np.asarray(q))
        T[:3, 3] = t
        m.apply_transform(T)
        b = building({"b": (m, CONCRETE)})
    s = b.surfaces
    assert len(s) == 6, f"surface count changed under a rigid motion: {len(s)}"
    assert b.wall_model == "solid"
    np.testing.assert_allclose(sorted(s.area_m2), sorted(ref.surfaces.area_m2), rtol=1e-9)
    np.testing.assert_allclose(sorted(s.thickness_m), sorted(ref.surfaces.thickness_m), atol=1e-5)
    # every vertex of every face lies on its surface's plane: n·x = offset
    tri = b.mesh.vertices[b.mesh.faces]
    n, d = s.normal[b.face_surface], s.offset_m[b.face_surface]
    resid = np.einsum("fj,fkj->fk", n, tri) - d[:, None]
    assert np.abs(resid).max() < 1e-9, f"max |n·x - offset| = {np.abs(resid).max():.3g} m"
    np.testing.assert_allclose(np.linalg.norm(s.normal, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", s.u_axis, s.normal), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.cross(s.u_axis, s.v_axis), s.normal, atol=1e-12)
    np.testing.assert_allclose([p.area for p in s.polygons], s.area_m2, rtol=1e-9)
