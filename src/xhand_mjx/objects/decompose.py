"""Convex decomposition of object meshes into a few small hulls, padded to fixed shapes.

MJX collides convex meshes at a cost that grows steeply with their size (a 162-vertex hull costs
40x an 8-vertex box, DESIGN.md §3b), so each object becomes at most `max_hulls` hulls of at most
`max_vertices` vertices. CoACD (PyPI `coacd`) cuts the mesh into near-convex parts; each part's
hull is then reduced to `max_vertices` by greedy farthest-point insertion (start from an extreme
tetrahedron, repeatedly add the hull vertex farthest outside the current hull), which loses less
volume than CoACD's own decimation (a banana: 0.96 vs 0.84 of the mesh volume at 32 vertices),
and finally scaled about its centroid back to the part's volume, so that it straddles the surface
rather than lying inside it (experiments/results/objects_ycb.md).

Fixed shapes: every object of a set yields `vertices (H, V, 3)`; a hull with fewer than V
vertices repeats its first vertex (a repeated point changes no hull), and an object with fewer
than H hulls fills the spare slots with a tiny tetrahedron buried at the object's deepest interior
point (it can never touch anything), flagged in `hull_valid`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

# The knee of fit vs MJX step cost (experiments/results/hull_tradeoff_nvidia_h200.md): 4 x 16 fits
# 5 of 8 test objects, 8 x 32 fits 7 of 8 at 1.4x its step time, 16 x 32 fits no more at 2.3x.
DEFAULT_MAX_HULLS = 8
DEFAULT_MAX_VERTICES = 32
SPARE_HULL_SIZE = 1e-4  # m, edge scale of the buried filler tetrahedron


@dataclasses.dataclass(frozen=True)
class DecomposeSettings:
    """Knobs of the decomposition (part of the cache key)."""

    max_hulls: int = DEFAULT_MAX_HULLS
    max_vertices: int = DEFAULT_MAX_VERTICES
    threshold: float = 0.05  # CoACD concavity threshold (smaller: more, tighter parts)
    resolution: int = 1000  # CoACD sampling resolution
    seed: int = 0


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
    v_red, v_orig = _hull_volume(reduced), _hull_volume(original)
    if v_red <= 0 or v_orig <= v_red:
        return reduced
    centre = reduced.mean(axis=0)
    return centre + (reduced - centre) * (v_orig / v_red) ** (1 / 3)


def coacd_parts(mesh: trimesh.Trimesh, settings: DecomposeSettings) -> list[np.ndarray]:
    """CoACD's near-convex parts of `mesh`, as vertex arrays (m, object frame)."""
    import coacd

    coacd.set_log_level("error")
    parts = coacd.run_coacd(
        coacd.Mesh(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int32)),
        threshold=settings.threshold,
        max_convex_hull=settings.max_hulls,
        resolution=settings.resolution,
        preprocess_resolution=40,
        mcts_iterations=60,
        mcts_nodes=10,
        seed=settings.seed,
    )
    return [np.asarray(v, float) for v, _ in parts]


@dataclasses.dataclass(frozen=True)
class Hulls:
    """An object's collision hulls in fixed shapes."""

    vertices: np.ndarray  # (H, V, 3) m, object frame; rows past a hull's count repeat its first
    counts: np.ndarray  # (H,) int, true vertex count per hull
    valid: np.ndarray  # (H,) bool, False for buried filler slots

    @property
    def hulls(self) -> list[np.ndarray]:
        return [self.vertices[h, : self.counts[h]] for h in range(len(self.counts)) if self.valid[h]]


def pad_hulls(hulls: list[np.ndarray], max_hulls: int, max_vertices: int, interior_point: np.ndarray) -> Hulls:
    if len(hulls) > max_hulls:
        raise ValueError(f"{len(hulls)} hulls > max_hulls {max_hulls}")
    verts = np.zeros((max_hulls, max_vertices, 3))
    counts = np.zeros(max_hulls, np.int32)
    valid = np.zeros(max_hulls, bool)
    tetra = SPARE_HULL_SIZE * np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], float)
    for h in range(max_hulls):
        pts = hulls[h] if h < len(hulls) else interior_point + tetra
        if len(pts) > max_vertices:
            raise ValueError(f"hull {h} has {len(pts)} vertices > max_vertices {max_vertices}")
        verts[h, : len(pts)] = pts
        verts[h, len(pts) :] = pts[0]
        counts[h], valid[h] = len(pts), h < len(hulls)
    return Hulls(verts, counts, valid)


def deepest_point(mesh: trimesh.Trimesh, samples: int = 512, seed: int = 0) -> np.ndarray:
    """An interior point far from the surface (for filler hulls)."""
    rng = np.random.default_rng(seed)
    lo, hi = mesh.bounds
    pts = rng.uniform(lo, hi, (samples, 3))
    from xhand_mjx.objects.sdf import mesh_sdf

    pts = pts[mesh_sdf(mesh.vertices, mesh.faces, pts) < 0]
    if len(pts) == 0:
        return np.asarray(mesh.center_mass, float)
    surface, _ = trimesh.sample.sample_surface(mesh, 4000, seed=seed)
    depth = np.min(np.linalg.norm(pts[:, None] - np.asarray(surface)[None], axis=-1), axis=1)
    return pts[int(np.argmax(depth))]


def fit_ok(fit: dict) -> bool:
    """The fit the project asks of hulls: union within [0.9, 1.15] x the mesh volume and >= 99%
    of the surface within 2 mm of the union."""
    return 0.9 <= fit["volume_ratio"] <= 1.15 and fit["coverage_2mm"] >= 0.99


def _hulls_at(mesh, settings: DecomposeSettings, threshold: float) -> list[np.ndarray]:
    parts = coacd_parts(mesh, dataclasses.replace(settings, threshold=threshold))
    parts.sort(key=lambda p: -_hull_volume(p))  # CoACD may return more than asked: keep the largest
    hulls = [match_volume(reduce_hull(p, settings.max_vertices), p) for p in parts[: settings.max_hulls]]
    return [h for h in hulls if len(h) >= 4]


def decompose(
    mesh: trimesh.Trimesh, settings: DecomposeSettings = DecomposeSettings(), interior_point: np.ndarray | None = None
) -> Hulls:
    """CoACD parts -> hulls of <= max_vertices -> fixed shapes (see the module docstring).

    When the hulls do not fit the mesh (`fit_ok`), CoACD runs once more with the concavity
    threshold halved, and the better fitting set is kept: most objects pass at the first try, and
    a large smooth object (a 10 cm ball) gains from being cut into a few hulls.
    `interior_point` (m, object frame) hosts the filler hulls; default: found by sampling.
    """
    best, best_score = None, None
    threshold = settings.threshold
    for _ in range(2):  # a third try at a quarter of the threshold can take minutes (CoACD)
        hulls = _hulls_at(mesh, settings, threshold)
        fit = hull_fit(mesh, hulls, samples=50_000, surface_samples=5_000)
        score = (fit_ok(fit), fit["coverage_2mm"] >= 0.99, -abs(np.log(fit["volume_ratio"])), fit["coverage_2mm"])
        if best_score is None or score > best_score:
            best, best_score = hulls, score
        if fit_ok(fit):
            break
        threshold /= 2
    if interior_point is None:
        interior_point = deepest_point(mesh)
    return pad_hulls(best, settings.max_hulls, settings.max_vertices, np.asarray(interior_point, float))


def _hull_volume(points: np.ndarray) -> float:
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

    Returns {"volume_ratio": union/mesh, "coverage_2mm": share of the surface samples within 2 mm
    of the union, by exact distance to the hulls' triangles}.
    """
    from xhand_mjx.objects.sdf import mesh_sdf

    rng = np.random.default_rng(seed)
    pts_all = np.concatenate(hulls)
    lo = np.minimum(pts_all.min(axis=0), mesh.bounds[0])
    hi = np.maximum(pts_all.max(axis=0), mesh.bounds[1])
    pts = rng.uniform(lo, hi, (samples, 3))
    union_volume = inside_union(hulls, pts).mean() * np.prod(hi - lo)
    surface = np.asarray(trimesh.sample.sample_surface(mesh, surface_samples, seed=seed)[0])
    near = np.full(len(surface), np.inf)
    for h in hulls:
        try:
            hull = ConvexHull(h)
        except QhullError:
            continue
        candidates = _outside_distance(surface, hull) <= 2e-3  # plane distance bounds it below
        if candidates.any():
            # Pad to a hull's largest face count (2V - 4) with zero-area faces at a vertex (they
            # add no solid angle and no nearer point), so one compiled kernel serves every hull.
            tri = _outward(hull)
            pad = max(2 * len(hull.points) - 4, 64) - len(tri)
            tri = np.concatenate([tri, np.repeat(tri[:1, :1], max(pad, 0), axis=0).repeat(3, axis=1)])
            d = mesh_sdf(hull.points, tri, surface[candidates])
            near[candidates] = np.minimum(near[candidates], d)
    return {"volume_ratio": float(union_volume / mesh.volume), "coverage_2mm": float((near <= 2e-3).mean())}


def _outward(hull: ConvexHull) -> np.ndarray:
    """The hull's triangles wound counter-clockwise seen from outside."""
    tri = hull.simplices.copy()
    p = hull.points
    normal = np.cross(p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]])
    flip = np.einsum("ij,ij->i", normal, hull.equations[:, :3]) < 0
    tri[flip] = tri[flip][:, ::-1]
    return tri
