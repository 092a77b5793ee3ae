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

This module is the pipeline (`decompose`) and the fixed shapes (`Hulls`, `pad_hulls`,
`stack_hulls`). Its steps live beside it: hull reduction and the fit measures in `hulls.py`,
the labelled points in `solid.py`, trimming in `hull_trim.py`, refinement in `hull_split.py`;
their public names are re-exported here.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh

from xhand_mjx.objects.hull_split import refine
from xhand_mjx.objects.hull_trim import clip_hull, trim_covering, trim_hulls
from xhand_mjx.objects.hulls import hull_fit, hull_volume, inside_union, match_volume, reduce_hull, union_distance
from xhand_mjx.objects.solid import SolidSamples

__all__ = [
    "DEFAULT_COACD_HULLS",
    "DEFAULT_MAX_HULLS",
    "DEFAULT_MAX_VERTICES",
    "SPARE_HULL_SIZE",
    "DecomposeSettings",
    "Hulls",
    "SolidSamples",
    "clip_hull",
    "coacd_parts",
    "decompose",
    "deepest_point",
    "fit_ok",
    "hull_fit",
    "hull_volume",
    "inside_union",
    "match_volume",
    "pad_hulls",
    "reduce_hull",
    "refine",
    "stack_hulls",
    "trim_covering",
    "trim_hulls",
    "union_distance",
]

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
