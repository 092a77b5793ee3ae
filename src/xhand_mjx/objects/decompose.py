"""Convex decomposition of object meshes into a few small hulls, padded to fixed shapes.

MJX collides convex meshes at a cost that grows with their size (a 162-vertex hull costs 40x an
8-vertex box on a CPU, DESIGN.md §3b; on an H200 64 vertices cost the same as 32,
experiments/results/hull_tradeoff_nvidia_h200.md), so each object becomes at most `max_hulls`
hulls of at most `max_vertices` vertices. CoACD (PyPI `coacd`) cuts the mesh into at most
`coacd_hulls` near-convex parts. Where their hulls fill too much space that the mesh does not
(a mug's cavity, a clamp's opening), `refine` splits the worst part again and again, up to
`max_hulls`, so only the objects that need many hulls get them. Each part's hull is then reduced to `max_vertices` by greedy farthest-point insertion (start from an extreme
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

# experiments/results/hull_tradeoff_nvidia_h200.md: 8 x 32 fits 7 of 8 test objects at 1.4x the
# step time of 4 x 16, 8 x 64 costs the same as 8 x 32; the eighth (the mug) needs far more hulls.
# Only objects that CoACD's 8 parts do not fit get more (`refine`), up to the ceiling: a 4 mm
# walled bowl needs ~40. Objects of a set are padded to the set's largest hull count
# (`stack_hulls`), not to the ceiling, so the cost falls only on sets holding such an object.
DEFAULT_COACD_HULLS = 8
DEFAULT_MAX_HULLS = 64
DEFAULT_MAX_VERTICES = 64
SPARE_HULL_SIZE = 1e-4  # m, edge scale of the buried filler tetrahedron


@dataclasses.dataclass(frozen=True)
class DecomposeSettings:
    """Knobs of the decomposition (part of the cache key)."""

    max_hulls: int = DEFAULT_MAX_HULLS  # ceiling after refinement
    max_vertices: int = DEFAULT_MAX_VERTICES
    coacd_hulls: int = DEFAULT_COACD_HULLS  # CoACD's own part budget (<= max_hulls)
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
        max_convex_hull=min(settings.coacd_hulls, settings.max_hulls),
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


def stack_hulls(objects: list[Hulls]) -> Hulls:
    """Batches the hulls of a set of objects: (B, H_set, V, 3), H_set = the largest valid hull
    count in the set (valid hulls come first in every object, so the rest are fillers)."""
    if len({h.vertices.shape[1] for h in objects}) != 1:
        raise ValueError("objects of a set need one max_vertices: prepare them with the same settings")
    n = max(int(h.valid.sum()) for h in objects)
    if any(h.vertices.shape[0] < n for h in objects):
        raise ValueError("an object has fewer hull slots than the set needs: prepare with the same settings")
    return Hulls(np.stack([h.vertices[:n] for h in objects]), np.stack([h.counts[:n] for h in objects]),
                 np.stack([h.valid[:n] for h in objects]))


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


def fit_ok(fit: dict, margin: float = 0.0) -> bool:
    """The fit the project asks of hulls: union within [0.9, 1.15] x the mesh volume and >= 99%
    of the surface within 2 mm of the union (`margin` narrows the volume range on both sides)."""
    return 0.9 + margin <= fit["volume_ratio"] <= 1.15 - margin and fit["coverage_2mm"] >= 0.99


def _final_hull(points: np.ndarray, max_vertices: int) -> np.ndarray:
    return match_volume(reduce_hull(points, max_vertices), points)


def decompose(
    mesh: trimesh.Trimesh,
    settings: DecomposeSettings = DecomposeSettings(),
    interior_point: np.ndarray | None = None,
    distance=None,
) -> Hulls:
    """CoACD parts -> (refined when they do not fit) -> hulls of <= max_vertices -> fixed shapes.

    `interior_point` (m, object frame) hosts the filler hulls; default: found by sampling.
    `distance(points) -> (P,) signed distance` to the mesh (default: the exact `sdf.mesh_sdf`;
    `prepare` passes its SDF grid, which is faster on large meshes).
    """
    parts = coacd_parts(mesh, settings)
    parts.sort(key=lambda p: -_hull_volume(p))  # CoACD may return more than asked: keep the largest
    parts = [p for p in parts[: settings.max_hulls] if _hull_volume(p) > 0]
    hulls = [_final_hull(p, settings.max_vertices) for p in parts]
    fit = hull_fit(mesh, hulls, samples=50_000, surface_samples=5_000)
    if not fit_ok(fit) and len(hulls) < settings.max_hulls:
        checked = {}  # the last checked parts' hulls and fit, reused when refine stops there

        def good_enough(parts):
            final = [_final_hull(p, settings.max_vertices) for p in parts]
            checked.update(n=len(parts), hulls=final,
                           fit=hull_fit(mesh, final, samples=50_000, surface_samples=5_000))
            return fit_ok(checked["fit"], margin=0.02)  # the margin absorbs Monte-Carlo noise

        refined = refine(mesh, parts, settings.max_hulls, distance=distance, seed=settings.seed,
                         good_enough=good_enough)
        if checked.get("n") != len(refined):  # refine only adds parts: same count, same parts
            good_enough(refined)
        if _fit_score(checked["fit"]) > _fit_score(fit):
            hulls = checked["hulls"]
    if interior_point is None:
        interior_point = deepest_point(mesh)
    return pad_hulls(hulls, settings.max_hulls, settings.max_vertices, np.asarray(interior_point, float))


def _fit_score(fit: dict) -> tuple:
    """Orders fits: passing first, then covering the surface, then the volume ratio nearest 1."""
    return (fit_ok(fit), fit["coverage_2mm"] >= 0.99, -abs(np.log(fit["volume_ratio"])), fit["coverage_2mm"])


def _mesh_distance(mesh: trimesh.Trimesh):
    from xhand_mjx.objects.sdf import mesh_sdf

    return lambda p: mesh_sdf(mesh.vertices, mesh.faces, p)


def refine(
    mesh: trimesh.Trimesh,
    parts: list[np.ndarray],
    max_hulls: int,
    distance=None,
    seed: int = 0,
    interior_samples: int = 30_000,
    phantom_tolerance: float = 3e-4,
    good_enough=None,
) -> list[np.ndarray]:
    """Splits parts until their hulls fill little space outside the mesh, or `max_hulls` is met.

    The solid is represented by points: the mesh vertices, surface samples and random interior
    points. Each point joins the first part whose hull holds it (least outside). The "phantom"
    of a part is the volume of its points' hull that lies more than `phantom_tolerance` (m)
    outside the mesh (Monte Carlo over a uniform box sample; the tolerance keeps a sampled SDF's
    error near a thin wall from counting as phantom); the part with the largest phantom is split in two (`best_split`),
    until `good_enough(parts)` holds (checked at 12, 16, 20, ... parts) or no phantom is left. A thin wall
    cut into pieces of width w bulges into the cavity by ~w^2 / 8R (R: wall curvature radius),
    so halving pieces quarters their phantom: a mug's cavity empties after a few dozen splits
    where CoACD's own merging stops at a filled cup. Returns the parts' point sets (each part's
    hull is taken by the caller).
    """
    distance = distance or _mesh_distance(mesh)
    rng = np.random.default_rng(seed)
    lo, hi = mesh.bounds
    box_volume = float(np.prod(hi - lo))
    n_box = int(min(1_000_000, interior_samples * box_volume / max(mesh.volume, 1e-12)))
    box = rng.uniform(lo, hi, (n_box, 3))
    box_distance = np.asarray(distance(box))
    box_inside = box_distance < 0
    surface = np.asarray(trimesh.sample.sample_surface(mesh, 10_000, seed=seed)[0])
    pts = np.concatenate([np.asarray(mesh.vertices, float), surface, box[box_inside][:interior_samples]])
    outside_of = np.stack([_outside_distance(pts, ConvexHull(p)) for p in parts], axis=1)
    labels = np.argmin(outside_of, axis=1)
    clusters = [pts[labels == k] for k in range(len(parts)) if np.sum(labels == k) >= 4]
    outside_box = box[box_distance > phantom_tolerance]

    def phantom(points: np.ndarray) -> np.ndarray:
        """Indices of the outside-the-mesh box samples inside the hull of `points`."""
        try:
            hull = ConvexHull(points)
        except QhullError:
            return np.zeros(0, int)
        in_box = np.flatnonzero(np.all((outside_box >= points.min(axis=0)) & (outside_box <= points.max(axis=0)), axis=1))
        return in_box[_outside_distance(outside_box[in_box], hull) <= 0]

    def best_split(points: np.ndarray):
        """The split of `points` into two whose hulls leave the least phantom: at the median
        along each principal axis, or by 2-means (a wall piece is best cut across its arc,
        which is not always its longest axis)."""
        centred = points - points.mean(axis=0)
        axes = np.linalg.svd(centred, full_matrices=False)[2]
        labels = [centred @ a > np.median(centred @ a) for a in axes]
        labels.append(kmeans2(points, 2, minit="++", seed=int(rng.integers(1 << 31)))[1] == 1)
        best = None
        for lab in labels:
            halves = [points[~lab], points[lab]]
            if min(len(h) for h in halves) < 4:
                continue
            covered = [phantom(h) for h in halves]
            if best is None or sum(map(len, covered)) < sum(map(len, best[1])):
                best = (halves, covered)
        return best

    from scipy.cluster.vq import kmeans2

    covered = [phantom(c) for c in clusters]  # per part: the phantom samples its hull holds
    while len(clusters) < max_hulls:
        if good_enough is not None and len(clusters) % 4 == 0 and good_enough(clusters):
            break
        worst = int(np.argmax([len(c) for c in covered]))
        if len(covered[worst]) == 0:
            break
        split = best_split(clusters[worst])
        if split is None:
            covered[worst] = np.zeros(0, int)  # too few points to split: leave it
            continue
        clusters[worst : worst + 1], covered[worst : worst + 1] = split
    return clusters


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
            # Pad the face count to a power of two (>= 64) with zero-area faces at a vertex (they
            # add no solid angle and no nearer point), so a few compiled kernels serve all hulls.
            tri = _outward(hull)
            pad = max(64, 1 << (len(tri) - 1).bit_length()) - len(tri)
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
