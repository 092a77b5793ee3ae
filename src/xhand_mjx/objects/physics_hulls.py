"""The simulator's collision hulls of an object, within a fixed budget of hulls and vertices.

An object's geometric truth is its mesh and SDF grid (the IBS, the rewards and the clearance
test read those). Its prepared hulls (objects.decompose) fit the mesh closely, with as many
hulls as that takes (a thin-walled bowl: dozens). MJX compiles one collision function per pair
of geom type and hull slot, and the compiled step grows with the slot count, so the physics
body gets a budget of its own: at most `max_hulls` hulls of at most `max_vertices` vertices.

    hulls = physics_hulls(prepared.hulls.hulls, HullBudget(8, 32))

1. Merging: while there are more than `max_hulls` hulls, the pair whose merged hull adds the
   least volume (vol(conv(a u b)) - vol(a) - vol(b); overlapping pairs come first) becomes one.
   A cavity (a mug's, a bowl's) can fill up: the physics then holds a solid where the mesh is
   open. `physics_fit` reports that (union/mesh volume above 1).
2. Simplification: each hull keeps at most `max_vertices` of its vertices (greedy farthest
   point insertion, decompose.reduce_hull) and is scaled back to its volume (match_volume).
3. Faces: MJX merges a hull's coplanar triangles into polygon faces and caps them at
   `MAX_FACE_VERTICES` vertices (a longer one is decimated with a warning and slows the
   collision tests), so a hull with such a face is simplified further until none is left.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from xhand_mjx.objects.decompose import hull_fit, hull_volume, match_volume, reduce_hull

MAX_FACE_VERTICES = 20  # MJX's cap on a merged coplanar face (mujoco.mjx mesh processing)


@dataclasses.dataclass(frozen=True)
class HullBudget:
    """At most `max_hulls` convex hulls of at most `max_vertices` vertices each."""

    max_hulls: int = 8
    max_vertices: int = 32

    def __post_init__(self):
        if self.max_hulls < 1:
            raise ValueError(f"max_hulls {self.max_hulls}: want >= 1")
        if self.max_vertices < 4:
            raise ValueError(f"max_vertices {self.max_vertices}: want >= 4 (a tetrahedron)")


def _hull_points(points: np.ndarray) -> np.ndarray:
    """The vertices of the convex hull of `points` (the points themselves if degenerate)."""
    try:
        return points[ConvexHull(points).vertices]
    except QhullError:
        return points


def largest_face(points: np.ndarray) -> int:
    """Vertex count of the largest face MJX makes of this hull: its coplanar triangles merged
    (trimesh facets, as mujoco.mjx does)."""
    mesh = trimesh.convex.convex_hull(points)
    sizes = [len(np.unique(mesh.faces[f])) for f in mesh.facets]
    return max(sizes, default=3)


def merge_hulls(hulls: list[np.ndarray], max_hulls: int) -> list[np.ndarray]:
    """At most `max_hulls` hulls covering `hulls`: the cheapest pair (least added volume) merged
    again and again. Hulls are point arrays (n, 3); merged ones keep only hull vertices."""
    hulls = [_hull_points(np.asarray(h, float)) for h in hulls]
    volume = [hull_volume(h) for h in hulls]
    cost = {}
    for i in range(len(hulls)):
        for j in range(i + 1, len(hulls)):
            cost[i, j] = hull_volume(np.concatenate([hulls[i], hulls[j]])) - volume[i] - volume[j]
    alive = set(range(len(hulls)))
    while len(alive) > max_hulls:
        i, j = min(((p, c) for p, c in cost.items() if p[0] in alive and p[1] in alive), key=lambda pc: pc[1])[0]
        hulls.append(_hull_points(np.concatenate([hulls[i], hulls[j]])))
        volume.append(hull_volume(hulls[-1]))
        alive -= {i, j}
        k = len(hulls) - 1
        for other in alive:
            cost[other, k] = hull_volume(np.concatenate([hulls[other], hulls[k]])) - volume[other] - volume[k]
        alive.add(k)
    return [hulls[k] for k in sorted(alive)]


def simplify_hull(points: np.ndarray, max_vertices: int) -> np.ndarray:
    """At most `max_vertices` vertices of the hull of `points`, scaled back to its volume, with
    no face of more than MAX_FACE_VERTICES vertices."""
    points = _hull_points(np.asarray(points, float))
    n = min(max_vertices, len(points))
    while True:
        reduced = match_volume(reduce_hull(points, n), points)
        if n <= 4 or largest_face(reduced) <= MAX_FACE_VERTICES:
            return reduced
        n -= 2


def physics_hulls(hulls: list[np.ndarray], budget: HullBudget = HullBudget()) -> list[np.ndarray]:
    """The simulator's hulls of an object whose geometric hulls are `hulls` (module docstring)."""
    if not hulls:
        raise ValueError("physics_hulls needs at least one hull")
    return [simplify_hull(h, budget.max_vertices) for h in merge_hulls(hulls, budget.max_hulls)]


def physics_fit(
    mesh: trimesh.Trimesh, hulls: list[np.ndarray], samples: int = 100_000, surface_samples: int = 10_000
) -> dict:
    """How the physics hulls stand to the mesh: decompose.hull_fit (union/mesh volume, above 1
    where a cavity was filled; surface within 2 and 3 mm of the union) and the hulls' sizes."""
    fit = hull_fit(mesh, hulls, samples=samples, surface_samples=surface_samples)
    return fit | {
        "hulls": len(hulls),
        "max_vertices": max(len(h) for h in hulls),
        "largest_face": max(largest_face(h) for h in hulls),
    }
