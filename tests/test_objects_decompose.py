"""Decomposition internals: exact inside samples, refinement's split planes, facet trimming."""

import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull

from xhand_mjx.objects.decompose import (
    SolidSamples,
    clip_hull,
    hull_fit,
    inside_union,
    refine,
    trim_hulls,
)


def _solid(*parts) -> trimesh.Trimesh:
    """The union of trimesh solids, through manifold3d (a closed manifold, as real meshes are)."""
    import manifold3d as m3d

    mans = [
        m3d.Manifold(
            m3d.Mesh(vert_properties=np.asarray(p.vertices, np.float32), tri_verts=np.asarray(p.faces, np.uint32))
        )
        for p in parts
    ]
    out = m3d.Manifold.batch_boolean(mans, m3d.OpType.Add).to_mesh()
    return trimesh.Trimesh(np.asarray(out.vert_properties, float)[:, :3], np.asarray(out.tri_verts))


def _wall_piece(angle: float) -> trimesh.Trimesh:
    """A piece of a 3 mm wall, radii 37-40 mm, 20 mm tall, spanning `angle` radians of arc."""
    import manifold3d as m3d

    ring = m3d.Manifold.cylinder(0.02, 0.040, 0.040, 256) - m3d.Manifold.cylinder(0.02, 0.037, 0.037, 256)
    half = angle / 2
    piece = ring.trim_by_plane((np.sin(half), np.cos(half), 0.0), 0.0).trim_by_plane(
        (np.sin(half), -np.cos(half), 0.0), 0.0
    )
    mesh = piece.to_mesh()
    return trimesh.Trimesh(np.asarray(mesh.vert_properties, float)[:, :3], np.asarray(mesh.tri_verts))


def test_solid_samples_are_exact_for_a_box():
    box = trimesh.creation.box(extents=(0.04, 0.06, 0.02))
    solid = SolidSamples(box, inside_points=20_000)
    assert solid.exact
    analytic = np.all(np.abs(solid.points) < [0.02, 0.03, 0.01], axis=1)
    np.testing.assert_array_equal(solid.inside, analytic)
    assert solid.points.min(axis=0) == pytest.approx([-0.022, -0.032, -0.012], abs=1e-3)
    assert solid.inside.sum() * solid.volume_per_point == pytest.approx(box.volume, rel=0.03)


def test_clip_hull_cuts_a_cube_at_the_plane():
    cube = np.asarray(trimesh.creation.box(extents=(0.02, 0.02, 0.02)).vertices)
    cut = clip_hull(cube, np.array([1.0, 0.0, 0.0]), -0.005)  # keeps x <= 5 mm
    assert ConvexHull(cut).volume == pytest.approx(0.015 * 0.02 * 0.02, rel=1e-9)
    assert cut[:, 0].max() == pytest.approx(0.005) and cut[:, 0].min() == pytest.approx(-0.01)


def test_trim_moves_the_chord_of_a_curved_wall_piece_in():
    """A 3 mm wall piece spanning 30 degrees: its hull's inner facet is the chord, 1.3 mm off the
    wall at mid-arc. Trimming moves the chord in: less symmetric difference, nearer volume, the
    surface still within 2 mm, the vertex budget kept."""
    piece = _wall_piece(np.radians(30))
    hull = np.asarray(piece.vertices)[ConvexHull(piece.vertices).vertices]
    trimmed = trim_hulls([hull], SolidSamples(piece, seed=0), max_vertices=32)
    assert len(trimmed[0]) <= 32
    check = SolidSamples(piece, seed=1)  # independent points to measure with

    def difference(hulls):
        held = inside_union(hulls, check.points)
        return np.sum(held != check.inside) * check.volume_per_point / piece.volume

    before, after = difference([hull]), difference(trimmed)
    assert before > 0.15 and after < 0.6 * before, (before, after)
    ratio = {k: hull_fit(piece, h, samples=100_000)["volume_ratio"] for k, h in (("hull", [hull]), ("trim", trimmed))}
    assert abs(ratio["trim"] - 1) < 0.5 * abs(ratio["hull"] - 1), ratio
    assert hull_fit(piece, trimmed, samples=10_000)["coverage_2mm"] == 1.0


def test_refine_cuts_studs_off_their_plate():
    """A 4 mm plate with a row of three studs: the hull of the whole holds the air between and
    beside the studs; of all the planes tried, the plate's top leaves the least of it (the plate's
    hull holds none, the studs' only the air between them)."""
    plate = trimesh.creation.box(extents=(0.06, 0.02, 0.004))
    studs = [trimesh.creation.cylinder(radius=0.004, height=0.005, sections=48) for _ in range(3)]
    for k, s in enumerate(studs):
        s.apply_translation((0.02 * (k - 1), 0.0, 0.0045))
    mesh = _solid(plate, *studs)
    solid = SolidSamples(mesh, seed=0, inside_points=20_000)
    halves = refine(mesh, [np.asarray(mesh.vertices)], max_hulls=2, solid=solid, interior_samples=5_000)
    assert len(halves) == 2
    low, high = sorted(halves, key=lambda h: h[:, 2].mean())
    assert low[:, 2].max() < 0.002 + 2e-4 and high[:, 2].min() > 0.002 - 2e-4
