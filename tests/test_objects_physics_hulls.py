"""The simulator's hulls within a budget (objects.physics_hulls), checked against exact geometry
(scipy's hulls), MJX's own face processing, and every built-in mesh."""

import json
import warnings

import mujoco
import numpy as np
import pytest
import trimesh
from mujoco import mjx
from scipy.spatial import ConvexHull

from xhand_mjx.env.scene import PhysicsConfig, build_scene, object_bodies
from xhand_mjx.objects.decompose import Hulls, hull_volume, inside_union
from xhand_mjx.objects.physics_hulls import (
    MAX_FACE_VERTICES,
    HullBudget,
    largest_face,
    merge_hulls,
    physics_hulls,
    simplify_hull,
)
from xhand_mjx.objects.prepare import BUILTIN_DIR, PreparedObject
from xhand_mjx.objects.sdf import build_sdf


def cube(half, centre=(0.0, 0.0, 0.0)):
    return np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half + centre


def prism(r, hz, n):
    a = 2 * np.pi * np.arange(n) / n
    ring = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    return np.concatenate([np.c_[ring, -hz * np.ones(n)], np.c_[ring, hz * np.ones(n)]])


def test_largest_face_matches_geometry():
    assert largest_face(cube(0.01)) == 4
    assert largest_face(prism(0.02, 0.03, 12)) == 12  # the caps
    tetra = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    assert largest_face(tetra) == 3


def test_merge_takes_the_cheapest_pair_and_covers_its_inputs():
    """Two overlapping cubes merge (no added volume) before either joins the far one."""
    a, b, far = cube(0.01), cube(0.01, (0.005, 0, 0)), cube(0.01, (0.2, 0, 0))
    merged = merge_hulls([a, far, b], 2)
    assert len(merged) == 2
    volumes = sorted(hull_volume(h) for h in merged)
    assert volumes[0] == pytest.approx(8e-6)  # the far cube, untouched
    assert volumes[1] == pytest.approx(0.025 * 0.02 * 0.02)  # the box spanning a and b
    points = np.concatenate([(h - h.mean(0)) * (1 - 1e-6) + h.mean(0) for h in (a, b, far)])  # just inside
    assert inside_union(merged, points).all()  # every input hull is inside the merged ones
    assert len(merge_hulls([a, far, b], 5)) == 3  # within the budget already: unchanged count


def test_simplified_hull_keeps_volume_and_mjx_faces_within_cap():
    """A 64-gon prism has caps of 64 vertices (MJX would decimate them with a warning); its
    simplified hull has at most 32 vertices, the prism's volume, and faces MJX keeps whole."""
    cylinder = prism(0.03, 0.05, 64)
    assert largest_face(cylinder) == 64
    hull = simplify_hull(cylinder, 32)
    assert len(hull) <= 32
    assert hull_volume(hull) == pytest.approx(ConvexHull(cylinder).volume, rel=1e-6)
    assert largest_face(hull) <= MAX_FACE_VERTICES
    spec = mujoco.MjSpec()
    spec.add_mesh(name="m", uservert=hull.reshape(-1).tolist())
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])  # a pair: MJX builds the mesh
    body = spec.worldbody.add_body(pos=[0, 0, 0.1])
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="m")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # MJX's coplanar-face warning would raise
        convex = mjx.put_model(spec.compile(), impl="jax")._impl.mesh_convex[0]
    assert convex.face.shape[1] == largest_face(hull)  # MJX's polygon length is ours


def _chunk_hulls(vertices: np.ndarray, chunks: int) -> list[np.ndarray]:
    """Hulls of the mesh's vertices cut into slabs along its longest axis: many overlapping
    input hulls from any mesh, without a decomposition."""
    axis = np.argmax(np.ptp(vertices, axis=0))
    order = np.argsort(vertices[:, axis])
    out = []
    for part in np.array_split(order, chunks):
        pts = vertices[part]
        if len(pts) >= 4 and hull_volume(pts) > 0:
            out.append(pts)
    return out or [vertices]


def test_every_builtin_mesh_within_the_budget():
    budget = HullBudget(8, 32)
    entries = json.loads((BUILTIN_DIR / "manifest.json").read_text())["objects"]
    assert len(entries) > 50
    for e in entries:
        mesh = trimesh.load(BUILTIN_DIR / e["file"], force="mesh", process=False)
        vertices = np.asarray(mesh.vertices, float)
        inputs = _chunk_hulls(vertices, min(24, max(1, len(vertices) // 8)))
        hulls = physics_hulls(inputs, budget)
        assert 1 <= len(hulls) <= budget.max_hulls, e["name"]
        assert all(len(h) <= budget.max_vertices for h in hulls), e["name"]
        assert max(largest_face(h) for h in hulls) <= MAX_FACE_VERTICES, e["name"]
        # merging never loses volume: the union holds at least the largest input hull
        assert sum(hull_volume(h) for h in hulls) >= max(hull_volume(h) for h in inputs) * (1 - 1e-6), e["name"]


def _object(name: str, hulls: list[np.ndarray]) -> PreparedObject:
    """A prepared object made of `hulls` (their union's hull as its mesh), centred on that
    mesh's centre of mass (the object frame's origin)."""
    centre = trimesh.convex.convex_hull(np.concatenate(hulls)).center_mass
    hulls = [h - centre for h in hulls]
    mesh = trimesh.convex.convex_hull(np.concatenate(hulls))
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    padded = np.zeros((len(hulls), max(len(h) for h in hulls), 3))
    counts = np.array([len(h) for h in hulls])
    for k, h in enumerate(hulls):
        padded[k, : len(h)], padded[k, len(h) :] = h, h[0]
    return PreparedObject(
        name,
        "",
        v,
        f,
        Hulls(padded, counts, np.ones(len(hulls), bool)),
        build_sdf(v, f, 16, 0.01),
        float(mesh.volume),
        0.1,
        1.0,
        {},
        0.0,
    )


def test_a_large_set_gets_the_bounded_slot_count(all_hands):
    """Eight objects of up to 20 hulls: every body within the budget, the scene built with the
    budget's slot count and vertex arrays no larger than it allows."""
    rng = np.random.default_rng(0)
    objects = [
        _object(f"o{i}", [cube(0.005, rng.uniform(-0.02, 0.02, 3)) for _ in range(1 + i * 19 // 7)]) for i in range(8)
    ]
    physics = PhysicsConfig(max_hulls=4, max_hull_vertices=16)
    bodies = object_bodies(objects, physics.hull_budget)
    assert {len(b.hull_valid) for b in bodies} == {4}
    assert all(b.hull_counts.max() <= 16 for b in bodies)
    scene = build_scene(all_hands["urdf_hand"], bodies, physics)
    convex = scene.model._impl.mesh_convex
    assert len(convex) == 4 and all(c.vert.shape[-2] <= 16 for c in convex)
    assert sum(scene.mj_model.geom_bodyid == scene.mj_model.body("object").id) == 4


def test_physics_body_is_computed_once_then_read_from_the_cache(tmp_path, monkeypatch):
    """body_cache.physics_body: the budget's hulls and their rest orientation as computed fresh;
    a second call reads the file (with the computations made to fail); an unreadable file is
    computed again; another budget is another entry."""
    from xhand_mjx.objects import body_cache
    from xhand_mjx.objects.rest import rest_rotation

    monkeypatch.setenv("XHAND_CACHE", str(tmp_path))
    hulls = [cube(0.02), cube(0.01, (0.03, 0.0, -0.01)), prism(0.012, 0.02, 10) + [0.0, 0.03, 0.0]]
    budget = HullBudget(max_hulls=2, max_vertices=12)
    want = physics_hulls(hulls, budget)
    body, rest = body_cache.physics_body(hulls, budget)
    assert len(body) == len(want) == 2
    for got, ref in zip(body, want, strict=True):
        np.testing.assert_array_equal(got, ref)
    np.testing.assert_array_equal(rest, rest_rotation(np.concatenate(want)))
    (path,) = (tmp_path / "physics").glob("*.npz")

    def fail(*_):
        raise AssertionError("computed again")

    with monkeypatch.context() as m:
        m.setattr(body_cache, "physics_hulls", fail)
        m.setattr(body_cache, "rest_rotation", fail)
        again, rest_again = body_cache.physics_body(hulls, budget)
    for got, ref in zip(again, want, strict=True):
        np.testing.assert_array_equal(got, ref)
    np.testing.assert_array_equal(rest_again, rest)
    path.write_bytes(b"not an npz")
    body, _ = body_cache.physics_body(hulls, budget)
    np.testing.assert_array_equal(body[0], want[0])
    body_cache.physics_body(hulls, HullBudget(max_hulls=1, max_vertices=12))
    assert len(list((tmp_path / "physics").glob("*.npz"))) == 2
