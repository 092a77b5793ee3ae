"""Trimming of hulls (`decompose.py`): facets moved in where the layer behind them holds air.

`trim_hulls` moves hull facets in by up to 1 mm where the layer behind them holds more air than
object (the chord of a curved wall piece), measured on `SolidSamples`; `trim_covering` repeats
it keeping the surface a first trim uncovered; `clip_hull` cuts a hull by a plane.
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from xhand_mjx.objects.hulls import _outside_distance, reduce_hull, union_distance
from xhand_mjx.objects.solid import SolidSamples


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
