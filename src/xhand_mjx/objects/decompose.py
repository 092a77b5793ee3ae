"""Convex decomposition of object meshes into a few small hulls, padded to fixed shapes.

MJX collides convex meshes at a cost that grows with their size (a 162-vertex hull costs 40x an
8-vertex box on a CPU, docs/method.md §2.3; on an H200 64 vertices cost the same as 32,
experiments/results/hull_tradeoff_nvidia_h200.md), so each object becomes at most `max_hulls`
hulls of at most `max_vertices` vertices. CoACD (PyPI `coacd`) cuts the mesh into at most
`coacd_hulls` near-convex parts. Each part's hull is reduced to `max_vertices` by greedy
farthest-point insertion (start from an extreme tetrahedron, repeatedly add the hull vertex
farthest outside the current hull), which loses less volume than CoACD's own decimation (a
banana: 0.96 vs 0.84 of the mesh volume at 32 vertices), and scaled about its centroid back to
the part's volume, so that it straddles the surface rather than lying inside it.

Where these hulls do not fit (a mug's cavity, a clamp's opening, a thin cup's walls), two steps
follow, both measured on points labelled inside or outside the mesh exactly (`SolidSamples`,
ray parity through manifold3d): `trim_hulls` moves hull facets in by up to 1 mm where the layer
behind them holds more air than object (the chord of a curved wall piece), and where that is
not enough `refine` splits, again and again, the part whose best split removes the most air from
its hull, up to `max_hulls`, so only the objects that need many hulls get them
(experiments/results/objects_ycb.md: a 2 mm walled plastic cup fits in 36 hulls).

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
    v_red, v_orig = hull_volume(reduced), hull_volume(original)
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
    return Hulls(
        np.stack([h.vertices[:n] for h in objects]),
        np.stack([h.counts[:n] for h in objects]),
        np.stack([h.valid[:n] for h in objects]),
    )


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


def fit_ok(fit: dict, margin: float = 0.0, coverage_margin: float = 0.0) -> bool:
    """The fit the project asks of hulls: union within [0.9, 1.15] x the mesh volume and >= 99%
    of the surface within 2 mm of the union (`margin` narrows the volume range on both sides,
    `coverage_margin` raises the coverage asked)."""
    return 0.9 + margin <= fit["volume_ratio"] <= 1.15 - margin and fit["coverage_2mm"] >= 0.99 + coverage_margin


# The fit that decompose asks of its own checks (50,000 box points, 5,000 surface points), so that
# the fit holds on other samples too: YCB's hammer fills 13% of its box, so the union's volume has
# ~1.2% standard error on 50,000 points (0.6% on the report's 200,000); 5,000 surface points:
# 0.14%. Without the margins on the first check, CoACD's 5 hulls of the hammer were kept untrimmed
# at 1.141 x its volume; trimmed, they are at 1.038 (experiments/results/objects_ycb.md).
_CHECK_MARGINS = {"margin": 0.02, "coverage_margin": 0.003}


def _final_hull(points: np.ndarray, max_vertices: int) -> np.ndarray:
    return match_volume(reduce_hull(points, max_vertices), points)


def decompose(
    mesh: trimesh.Trimesh,
    settings: DecomposeSettings = DecomposeSettings(),
    interior_point: np.ndarray | None = None,
    distance=None,
) -> Hulls:
    """CoACD parts -> hulls of <= max_vertices -> (trimmed, then refined, where they do not fit)
    -> fixed shapes.

    `interior_point` (m, object frame) hosts the filler hulls; default: found by sampling.
    `distance(points) -> (P,) signed distance` to the mesh, used only where manifold3d cannot
    take the mesh for exact inside tests (default: the exact `sdf.mesh_sdf`; `prepare` passes
    its SDF grid, which is faster on large meshes).
    """
    parts = coacd_parts(mesh, settings)
    parts.sort(key=lambda p: -hull_volume(p))  # CoACD may return more than asked: keep the largest
    parts = [p for p in parts[: settings.max_hulls] if hull_volume(p) > 0]
    hulls = [_final_hull(p, settings.max_vertices) for p in parts]
    fit = hull_fit(mesh, hulls, samples=50_000, surface_samples=5_000)
    if not fit_ok(fit, **_CHECK_MARGINS):
        solid = SolidSamples(mesh, distance, seed=settings.seed)
        checked = {}  # the last checked parts' hulls and fit, reused when refine stops there

        def good_enough(parts, always: bool = False):
            final = [_final_hull(p, settings.max_vertices) for p in parts]
            estimate = {}
            trimmed = trim_hulls(final, solid, settings.max_vertices, stats=estimate)
            if not always and estimate["volume_ratio"] > 1.15:  # clearly too much: skip the fit
                return False
            final = trim_covering(final, solid, settings.max_vertices, mesh, trimmed=trimmed)
            checked.update(n=len(parts), hulls=final, fit=hull_fit(mesh, final, samples=50_000, surface_samples=5_000))
            return fit_ok(checked["fit"], **_CHECK_MARGINS)

        if not good_enough(parts, always=True) and len(parts) < settings.max_hulls:
            refined = refine(mesh, parts, settings.max_hulls, solid, seed=settings.seed, good_enough=good_enough)
            if checked["n"] != len(refined):  # refine only adds parts: same count, same parts
                good_enough(refined, always=True)
        if _fit_score(checked["fit"]) > _fit_score(fit):
            hulls = checked["hulls"]
    if interior_point is None:
        interior_point = deepest_point(mesh)
    return pad_hulls(hulls, settings.max_hulls, settings.max_vertices, np.asarray(interior_point, float))


def _fit_score(fit: dict) -> tuple:
    """Orders fits: passing with the margins first, then passing, then covering the surface, then
    the volume ratio nearest 1."""
    return (
        fit_ok(fit, **_CHECK_MARGINS),
        fit_ok(fit),
        fit["coverage_2mm"] >= 0.99,
        -abs(np.log(fit["volume_ratio"])),
        fit["coverage_2mm"],
    )


class SolidSamples:
    """Uniform points in the mesh's box (grown by `pad` m) labelled inside or outside the mesh.

    Exact where manifold3d accepts the mesh (a closed, oriented manifold): the points lie on
    vertical columns, one ray cast per column, and a point is inside where an odd number of the
    column's surface crossings lie below it (a column with an odd count, a ray through an edge,
    is dropped). Otherwise the sign of `distance` (an SDF grid is off by a fraction of a cell,
    which near a 2 mm wall decides a large share of the points). The density is set by
    `inside_points`, the number expected inside the mesh, capped at `max_points` in all.
    """

    def __init__(
        self,
        mesh: trimesh.Trimesh,
        distance=None,
        seed: int = 0,
        inside_points: int = 60_000,
        max_points: int = 2_000_000,
        pad: float = 2e-3,
        per_column: int = 16,
    ):
        rng = np.random.default_rng(seed)
        lo, hi = mesh.bounds[0] - pad, mesh.bounds[1] + pad
        self.box_volume = float(np.prod(hi - lo))
        n = int(min(max_points, inside_points * self.box_volume / max(mesh.volume, 1e-12)))
        man = _manifold(mesh)
        if man is not None:
            columns = -(-n // per_column)
            xy = rng.uniform(lo[:2], hi[:2], (columns, 2))
            z = rng.uniform(lo[2], hi[2], (columns, per_column))
            inside = np.zeros(z.shape, bool)
            keep = np.ones(columns, bool)
            for i, (x, y) in enumerate(xy):
                hits = man.ray_cast((x, y, lo[2] - 1e-3), (x, y, hi[2] + 1e-3))
                crossings = np.sort([h.position[2] for h in hits])
                keep[i] = len(crossings) % 2 == 0
                inside[i] = np.searchsorted(crossings, z[i]) % 2 == 1
            self.points = np.column_stack([np.repeat(xy[keep], per_column, axis=0), z[keep].ravel()])
            self.inside = inside[keep].ravel()
            self.exact = True
        else:
            distance = distance or _mesh_distance(mesh)
            self.points = rng.uniform(lo, hi, (n, 3))
            self.inside = np.asarray(distance(self.points)) < 0
            self.exact = False
        self.volume_per_point = self.box_volume / max(len(self.points), 1)


def _manifold(mesh: trimesh.Trimesh):
    """The mesh as a manifold3d solid, or None where it is not a closed oriented manifold."""
    try:
        import manifold3d as m3d
    except ImportError:
        return None
    mesh64 = m3d.Mesh64(
        vert_properties=np.asarray(mesh.vertices, np.float64), tri_verts=np.asarray(mesh.faces, np.uint32)
    )
    man = m3d.Manifold(mesh64)
    return man if man.status() == m3d.Error.NoError and man.volume() > 0 else None


def _mesh_distance(mesh: trimesh.Trimesh):
    from xhand_mjx.objects.sdf import mesh_sdf

    return lambda p: mesh_sdf(mesh.vertices, mesh.faces, p)


# Split planes tried on a part besides its own principal axes and those of its phantom: the
# coordinate axes, face and body diagonals (a box-like object's walls are cut along them).
_FIXED_NORMALS = np.array(
    [
        [1, 0, 0],
        [0, 1, 0],
        [0, 0, 1],
        [1, 1, 0],
        [1, -1, 0],
        [1, 0, 1],
        [1, 0, -1],
        [0, 1, 1],
        [0, 1, -1],
        [1, 1, 1],
        [1, 1, -1],
        [1, -1, 1],
        [-1, 1, 1],
    ],
    float,
)
_FIXED_NORMALS /= np.linalg.norm(_FIXED_NORMALS, axis=1, keepdims=True)


def refine(
    mesh: trimesh.Trimesh,
    parts: list[np.ndarray],
    max_hulls: int,
    solid: SolidSamples | None = None,
    seed: int = 0,
    interior_samples: int = 30_000,
    offsets: int = 9,
    probes: int = 2000,
    good_enough=None,
    check_every: int = 4,
) -> list[np.ndarray]:
    """Splits parts until their hulls fill little space outside the mesh, or `max_hulls` is met.

    The solid is represented by points: the mesh vertices, surface samples and interior points
    of `solid`. Each point joins the first part whose hull holds it (least outside). The
    "phantom" of a part is the set of `solid`'s outside points its points' hull holds. Every part
    has a best split into two (`best_split`: the least phantom left over planes along its
    principal axes, its phantom's principal axes and 13 fixed directions, each at `offsets`
    quantiles and through the phantom's centroid, and 2-means; ranked on at most `probes` of the
    part's phantom points). The part whose best split removes the most phantom is split (not the
    part with the most phantom: a filled cavity that no single cut empties waits while cuts that
    pay are made), until `good_enough(parts)` holds (checked after every `check_every` splits) or
    no split removes phantom. A thin wall cut into pieces of width w bulges into the cavity by
    ~w^2 / 8R (R: wall curvature radius), so halving pieces quarters their phantom. Returns the
    parts' point sets (each part's hull is taken by the caller).
    """
    from scipy.cluster.vq import kmeans2

    rng = np.random.default_rng(seed)
    solid = solid or SolidSamples(mesh, seed=seed)
    surface = np.asarray(trimesh.sample.sample_surface(mesh, 10_000, seed=seed)[0])
    interior = solid.points[solid.inside][:interior_samples]
    pts = np.concatenate([np.asarray(mesh.vertices, float), surface, interior])
    n_shell = len(pts) - len(interior)  # the points on the surface come first
    outside_of = np.stack([_outside_distance(pts, ConvexHull(p)) for p in parts], axis=1)
    labels = np.argmin(outside_of, axis=1)
    clusters = [np.flatnonzero(labels == k) for k in range(len(parts)) if np.sum(labels == k) >= 4]
    outside = solid.points[~solid.inside]

    def phantom(points: np.ndarray, among: np.ndarray | None = None) -> np.ndarray:
        """Indices (into `outside`, within `among`) of the outside points in the hull of `points`."""
        try:
            hull = ConvexHull(points)
        except QhullError:
            return np.zeros(0, int)
        among = np.arange(len(outside)) if among is None else among
        cand = outside[among]
        among = among[np.all((cand >= points.min(axis=0)) & (cand <= points.max(axis=0)), axis=1)]
        return among[_outside_distance(outside[among], hull) <= 0]

    def best_split(index: np.ndarray, covered: np.ndarray):
        """(phantom left, halves, their phantoms) of the best split of the points pts[index], or
        None. A half's hull lies in the whole's, so only the whole's phantom points are tested."""
        points = pts[index]
        mean = points.mean(axis=0)
        centred = points - mean
        normals = list(np.linalg.svd(centred, full_matrices=False)[2]) + list(_FIXED_NORMALS)
        through = []
        if len(covered) >= 10:
            ghost = outside[covered]
            normals += list(np.linalg.svd(ghost - ghost.mean(axis=0), full_matrices=False)[2])
            through = [ghost.mean(axis=0) - mean]
        labels = []
        for n in normals:
            proj = centred @ n
            cuts = list(np.quantile(proj, np.linspace(0.1, 0.9, offsets))) + [t @ n for t in through]
            labels += [proj > c for c in cuts]
        labels.append(kmeans2(points, 2, minit="++", seed=int(rng.integers(1 << 31)))[1] == 1)
        # ranked on the surface points alone (an interior point is no vertex of a half's hull
        # unless it lies on the cut) and at most `probes` of the phantom points
        probe = covered if len(covered) <= probes else np.sort(rng.choice(covered, probes, replace=False))
        shell = index < n_shell
        best, best_left = None, np.inf
        for lab in labels:
            if min((lab & shell).sum(), (~lab & shell).sum()) < 4:
                continue
            left = sum(len(phantom(points[h & shell], probe)) for h in (~lab, lab))
            if left < best_left:
                best, best_left = lab, left
        if best is None:
            return None
        halves = [index[~best], index[best]]
        left = [phantom(pts[h], covered) for h in halves]
        return sum(map(len, left)), halves, left

    covered = [phantom(pts[c]) for c in clusters]  # per part (indices into pts): its phantom
    splits: list = [None] * len(clusters)
    while len(clusters) < max_hulls:
        for k, c in enumerate(clusters):
            if splits[k] is None:
                splits[k] = (best_split(c, covered[k]) if len(covered[k]) else None) or (len(covered[k]),)
        gain = [len(covered[k]) - splits[k][0] for k in range(len(clusters))]
        worst = int(np.argmax(gain))
        if gain[worst] <= 0:
            break
        _, halves, left = splits[worst]
        clusters[worst : worst + 1], covered[worst : worst + 1] = halves, left
        splits[worst : worst + 1] = [None, None]
        if (
            good_enough is not None
            and (len(clusters) - len(parts)) % check_every == 0
            and good_enough([pts[c] for c in clusters])
        ):
            break
    return [pts[c] for c in clusters]


def _planes(hull: ConvexHull) -> np.ndarray:
    """The hull's distinct facet planes (Qhull splits a facet into coplanar triangles)."""
    _, first = np.unique(np.round(hull.equations, 9), axis=0, return_index=True)
    return hull.equations[np.sort(first)]


def clip_hull(points: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """The vertices of hull(points) cut by the plane normal . x + offset = 0, keeping the side
    where it is negative."""
    hull = ConvexHull(points)
    v = hull.points
    s = v @ normal + offset
    tri = hull.simplices
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    a, b = edges[(s[edges[:, 0]] < 0) != (s[edges[:, 1]] < 0)].T
    crossing = v[a] + (s[a] / (s[a] - s[b]))[:, None] * (v[b] - v[a])
    kept = np.concatenate([v[s <= 0], crossing])
    return kept[ConvexHull(kept).vertices]


def trim_hulls(
    hulls: list[np.ndarray],
    solid: SolidSamples,
    max_vertices: int,
    max_depth: float = 1e-3,
    min_gain: float = 2e-4,
    rounds: int = 2,
    max_cuts: int = 16,
    keep: np.ndarray | None = None,
    stats: dict | None = None,
) -> list[np.ndarray]:
    """Moves hull facets inward where the layer behind them holds more air than object.

    A hull of a curved wall piece spans the chord of its concave side; the chord is the hull's
    facet, the air between it and the wall is the hull's phantom. Pushing that facet in until the
    layer it leaves behind holds as much object as air lowers the hulls' symmetric difference to
    the mesh. Each facet plane moves by at most `max_depth` (m) in all, so the surface it
    uncovers stays near the union (a plane moved by d leaves the points it uncovers within d of
    it, away from sharp corners). Each hull in turn gets up to `max_cuts` such cuts, the one
    that lowers the difference most first, while one lowers it by more than `min_gain` x the mesh
    volume; a point that another hull also holds counts for nothing; no cut removes a point of
    `keep` (surface points a first trim left uncovered, see `trim_covering`). A hull left with more
    than `max_vertices` vertices is reduced. `stats`, if given, receives "volume_ratio": the
    union's volume / the mesh's by `solid`'s points (before that reduction; the points the cuts
    were chosen on, so a slightly low estimate).
    """
    pts, inside = solid.points, solid.inside
    protected = np.zeros(len(pts), bool)
    if keep is not None and len(keep):
        pts, inside = np.concatenate([pts, keep]), np.r_[inside, np.ones(len(keep), bool)]
        protected = np.r_[protected, np.ones(len(keep), bool)]
    hulls = [np.asarray(h, float) for h in hulls]
    held = np.zeros((len(hulls), len(pts)), bool)
    planes = []
    for k, h in enumerate(hulls):
        box = np.flatnonzero(np.all((pts >= h.min(axis=0)) & (pts <= h.max(axis=0)), axis=1))
        hull = ConvexHull(h)
        held[k, box[_outside_distance(pts[box], hull) <= 0]] = True
        planes.append(_planes(hull))
    moved = [np.zeros(len(p)) for p in planes]  # per hull and facet plane: how far it moved in
    count = held.sum(axis=0)
    threshold = min_gain * np.sum(solid.inside)  # in points
    for _ in range(rounds):
        for k in range(len(hulls)):
            normal, offset = planes[k][:, :3], planes[k][:, 3]
            for _ in range(max_cuts):
                idx = np.flatnonzero(held[k])
                depth = -(pts[idx] @ normal.T + offset + moved[k])  # (n, F) >= 0 for held points
                row, face = np.nonzero(depth <= max_depth - moved[k])
                if len(row) == 0:
                    break
                # removing a point held by this hull alone: +1 for air, -1 for object, else 0
                gain = np.where(count[idx] == 1, np.where(inside[idx], -1, 1), 0)
                gain = np.where(protected[idx], -len(pts), gain)[row]
                d = depth[row, face]
                order = np.lexsort((d, face))
                face, d, gain = face[order], d[order], gain[order]
                # per facet (a run of `face`): the gain of cutting down to each point's depth
                total = np.cumsum(gain)
                start = np.flatnonzero(np.r_[True, face[1:] != face[:-1]])
                run = total - np.repeat(np.r_[0, total[start[1:] - 1]], np.diff(np.r_[start, len(face)]))
                best = int(np.argmax(run))
                if run[best] <= threshold:
                    break
                f = face[best]
                last = best + 1 == len(face) or face[best + 1] != f
                cut = min(d[best] if last else 0.5 * (d[best] + d[best + 1]), max_depth - moved[k][f])
                try:
                    hulls[k] = clip_hull(hulls[k], normal[f], offset[f] + moved[k][f] + cut)
                except QhullError:  # nothing (flat) left: keep the hull as it is
                    break
                removed = idx[depth[:, f] < cut]
                moved[k][f] += cut
                held[k, removed] = False
                count[removed] -= 1
    if stats is not None:
        n = len(solid.points)
        stats["volume_ratio"] = float(np.sum(count[:n] > 0) / max(np.sum(solid.inside), 1))
    return [reduce_hull(h, max_vertices) if len(h) > max_vertices else h for h in hulls]


def trim_covering(
    hulls: list[np.ndarray],
    solid: SolidSamples,
    max_vertices: int,
    mesh: trimesh.Trimesh,
    surface_samples: int = 20_000,
    seed: int = 1,
    trimmed: list[np.ndarray] | None = None,
    **kwargs,
) -> list[np.ndarray]:
    """`trim_hulls` (or `trimmed`, its result), then again keeping the surface points the first
    trim left more than 1.5 mm from the union. A facet of a thin hull that is nearly parallel to
    its faces sweeps far when it moves a millimetre; a thin part can lose its surface."""
    trimmed = trimmed if trimmed is not None else trim_hulls(hulls, solid, max_vertices, **kwargs)
    surface = np.asarray(trimesh.sample.sample_surface(mesh, surface_samples, seed=seed)[0])
    lost = surface[union_distance(trimmed, surface, within=1.5e-3) > 1.5e-3]
    lost = lost[union_distance(hulls, lost, within=1.5e-3) <= 1.5e-3]  # those the trim uncovered
    if len(lost):
        trimmed = trim_hulls(hulls, solid, max_vertices, keep=lost, **kwargs)
    return trimmed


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
