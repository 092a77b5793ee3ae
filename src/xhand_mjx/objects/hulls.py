"""Convex-hull operations of the decomposition (`decompose.py`) and the fit of hulls to a mesh.

`reduce_hull` keeps at most a vertex budget of a point set's hull vertices by greedy
farthest-point insertion; `match_volume` scales such a reduced hull back to the original's
volume. `inside_union`, `union_distance` and `hull_fit` measure a union of hulls against the
mesh: Monte-Carlo volume ratio and the share of the surface within 2 and 3 mm of the union.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError


def _outside_distance(points: np.ndarray, hull: ConvexHull) -> np.ndarray:
    """Largest signed facet-plane distance of each point (> 0: outside the hull)."""
    eq = hull.equations  # (F, 4): n . x + c <= 0 inside, n unit
    return (points @ eq[:, :3].T + eq[:, 3]).max(axis=1)


def reduce_hull(points: np.ndarray, max_vertices: int, tol: float = 2e-4) -> np.ndarray:
    """At most `max_vertices` of `points` whose hull approximates theirs from inside.

    Greedy farthest-point insertion; stops early when every point is within `tol` (m) of the hull.
    """
    pts = np.unique(np.asarray(points, float), axis=0)
    try:
        pts = pts[ConvexHull(pts).vertices]
    except QhullError:
        return pts[:max_vertices]
    if len(pts) <= max_vertices:
        return pts
    centre = pts.mean(axis=0)
    first = int(np.argmax(np.linalg.norm(pts - centre, axis=1)))
    second = int(np.argmax(np.linalg.norm(pts - pts[first], axis=1)))
    line = pts[second] - pts[first]
    off_line = np.linalg.norm(np.cross(pts - pts[first], line), axis=1)
    third = int(np.argmax(off_line))
    normal = np.cross(line, pts[third] - pts[first])
    fourth = int(np.argmax(np.abs((pts - pts[first]) @ normal)))
    chosen = list(dict.fromkeys([first, second, third, fourth]))
    while len(chosen) < max_vertices:
        try:
            hull = ConvexHull(pts[chosen])
        except QhullError:  # still flat: add the farthest point from the current set
            d = np.min(np.linalg.norm(pts[:, None] - pts[chosen][None], axis=-1), axis=1)
            chosen.append(int(np.argmax(d)))
            continue
        d = _outside_distance(pts, hull)
        d[chosen] = -np.inf
        best = int(np.argmax(d))
        if d[best] < tol:
            break
        chosen.append(best)
    return pts[chosen]


def match_volume(reduced: np.ndarray, original: np.ndarray) -> np.ndarray:
    """Scales a reduced hull about its centroid to the volume of the original points' hull.

    A hull of a few of the original's vertices lies inside it (a 32-vertex hull of a smooth lemon
    loses ~13% of the volume and leaves the surface up to ~4 mm outside); the scaled one
    straddles the surface instead, halving the worst deviation.
    """
    v_red, v_orig = hull_volume(reduced), hull_volume(original)
    if v_red <= 0 or v_orig <= v_red:
        return reduced
    centre = reduced.mean(axis=0)
    return centre + (reduced - centre) * (v_orig / v_red) ** (1 / 3)


def hull_volume(points: np.ndarray) -> float:
    try:
        return float(ConvexHull(points).volume)
    except QhullError:
        return 0.0


# --- fit of the hulls to the mesh ------------------------------------------------------------


def inside_union(hulls: list[np.ndarray], points: np.ndarray) -> np.ndarray:
    """Whether each point lies inside at least one hull."""
    inside = np.zeros(len(points), bool)
    for h in hulls:
        try:
            hull = ConvexHull(h)
        except QhullError:
            continue
        inside |= _outside_distance(points, hull) <= 0.0
    return inside


def hull_fit(
    mesh: trimesh.Trimesh, hulls: list[np.ndarray], samples: int = 200_000, seed: int = 0, surface_samples: int = 20_000
) -> dict:
    """Monte-Carlo volume of the union of hulls vs the mesh volume, and surface coverage.

    Returns {"volume_ratio": union/mesh, "coverage_2mm" and "coverage_3mm": shares of the surface
    samples within 2 and 3 mm of the union, by exact distance to the hulls' triangles}.
    """
    rng = np.random.default_rng(seed)
    pts_all = np.concatenate(hulls)
    lo = np.minimum(pts_all.min(axis=0), mesh.bounds[0])
    hi = np.maximum(pts_all.max(axis=0), mesh.bounds[1])
    pts = rng.uniform(lo, hi, (samples, 3))
    union_volume = inside_union(hulls, pts).mean() * np.prod(hi - lo)
    surface = np.asarray(trimesh.sample.sample_surface(mesh, surface_samples, seed=seed)[0])
    near = union_distance(hulls, surface, within=3e-3)
    return {
        "volume_ratio": float(union_volume / mesh.volume),
        "coverage_2mm": float((near <= 2e-3).mean()),
        "coverage_3mm": float((near <= 3e-3).mean()),
    }


def union_distance(hulls: list[np.ndarray], points: np.ndarray, within: float = 2e-3) -> np.ndarray:
    """Signed distance (m) from each point to the nearest hull, by exact distance to the hulls'
    triangles, for the points within `within` of a hull (np.inf for the others)."""
    from xhand_mjx.objects.sdf import mesh_sdf

    near = np.full(len(points), np.inf)
    for h in hulls:
        try:
            hull = ConvexHull(h)
        except QhullError:
            continue
        candidates = _outside_distance(points, hull) <= within  # plane distance bounds it below
        if candidates.any():
            # Pad the face count to a power of two (>= 64) with zero-area faces at a vertex (they
            # add no solid angle and no nearer point), so a few compiled kernels serve all hulls.
            tri = _outward(hull)
            pad = max(64, 1 << (len(tri) - 1).bit_length()) - len(tri)
            tri = np.concatenate([tri, np.repeat(tri[:1, :1], max(pad, 0), axis=0).repeat(3, axis=1)])
            d = mesh_sdf(hull.points, tri, points[candidates])
            near[candidates] = np.minimum(near[candidates], d)
    return near


def _outward(hull: ConvexHull) -> np.ndarray:
    """The hull's triangles wound counter-clockwise seen from outside."""
    tri = hull.simplices.copy()
    p = hull.points
    normal = np.cross(p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]])
    flip = np.einsum("ij,ij->i", normal, hull.equations[:, :3]) < 0
    tri[flip] = tri[flip][:, ::-1]
    return tri
