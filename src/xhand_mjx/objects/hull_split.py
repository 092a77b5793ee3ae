"""Refinement of a decomposition (`decompose.py`): splitting parts until their hulls fit.

Where the hulls of CoACD's parts hold much space outside the mesh and trimming is not enough (a
mug's cavity, a clamp's opening, a thin cup's walls), `refine` splits, again and again, the part
whose best split removes the most air from its hull, up to a ceiling, so only the objects that
need many hulls get them (experiments/results/objects_ycb.md: a 2 mm walled plastic cup fits in
36 hulls). The air is measured on `SolidSamples`' points outside the mesh.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

from xhand_mjx.objects.hulls import _outside_distance
from xhand_mjx.objects.solid import SolidSamples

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
    has a best split into two (`_SplitSearch.best_split`: the least phantom left over planes
    along its principal axes, its phantom's principal axes and 13 fixed directions, each at
    `offsets` quantiles and through the phantom's centroid, and 2-means; ranked on at most
    `probes` of the part's phantom points). The part whose best split removes the most phantom
    is split (not the part with the most phantom: a filled cavity that no single cut empties
    waits while cuts that pay are made), until `good_enough(parts)` holds (checked after every
    `check_every` splits) or no split removes phantom. A thin wall cut into pieces of width w
    bulges into the cavity by ~w^2 / 8R (R: wall curvature radius), so halving pieces quarters
    their phantom. Returns the parts' point sets (each part's hull is taken by the caller).
    """
    rng = np.random.default_rng(seed)
    solid = solid or SolidSamples(mesh, seed=seed)
    pts, n_shell = _solid_points(mesh, solid, seed, interior_samples)
    clusters = _assign_to_parts(pts, parts)
    search = _SplitSearch(pts, n_shell, solid.points[~solid.inside], rng, offsets, probes)
    covered = [search.phantom(pts[c]) for c in clusters]  # per part (indices into pts): its phantom
    splits: list = [None] * len(clusters)
    while len(clusters) < max_hulls:
        for k, c in enumerate(clusters):
            if splits[k] is None:
                splits[k] = (search.best_split(c, covered[k]) if len(covered[k]) else None) or (len(covered[k]),)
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


def _solid_points(mesh: trimesh.Trimesh, solid: SolidSamples, seed: int, interior_samples: int):
    """(points (P, 3), n_shell): the points that stand for the solid, the surface first (the mesh
    vertices and 10,000 surface samples, `n_shell` in all), then up to `interior_samples` of
    `solid`'s inside points. A part is a set of these points; its hull is theirs."""
    surface = np.asarray(trimesh.sample.sample_surface(mesh, 10_000, seed=seed)[0])
    interior = solid.points[solid.inside][:interior_samples]
    pts = np.concatenate([np.asarray(mesh.vertices, float), surface, interior])
    return pts, len(pts) - len(interior)


def _assign_to_parts(pts: np.ndarray, parts: list[np.ndarray]) -> list[np.ndarray]:
    """Per part, the indices of the points that lie least outside its hull (of all the parts'
    hulls); a part left with fewer than 4 points (no hull) is dropped."""
    outside_of = np.stack([_outside_distance(pts, ConvexHull(p)) for p in parts], axis=1)
    labels = np.argmin(outside_of, axis=1)
    return [np.flatnonzero(labels == k) for k in range(len(parts)) if np.sum(labels == k) >= 4]


@dataclasses.dataclass(frozen=True)
class _SplitSearch:
    """The search for a part's best split in two, over the points of a refinement.

    pts: the solid's points (`_solid_points`), the first `n_shell` on the surface; outside:
    `solid`'s points outside the mesh (a part's phantom is those its hull holds); rng: draws the
    2-means seeds and the probe subsets, in the order `refine` asks for splits.
    """

    pts: np.ndarray
    n_shell: int
    outside: np.ndarray
    rng: np.random.Generator
    offsets: int
    probes: int

    def phantom(self, points: np.ndarray, among: np.ndarray | None = None) -> np.ndarray:
        """Indices (into `outside`, within `among`) of the outside points in the hull of `points`."""
        try:
            hull = ConvexHull(points)
        except QhullError:
            return np.zeros(0, int)
        among = np.arange(len(self.outside)) if among is None else among
        cand = self.outside[among]
        among = among[np.all((cand >= points.min(axis=0)) & (cand <= points.max(axis=0)), axis=1)]
        return among[_outside_distance(self.outside[among], hull) <= 0]

    def candidates(self, index: np.ndarray, covered: np.ndarray) -> list[np.ndarray]:
        """The splits tried on the part pts[index] (`covered`: its phantom), as boolean labels of
        its points: planes along its principal axes, its phantom's principal axes (a phantom of
        at least 10 points) and `_FIXED_NORMALS`, each at `offsets` quantiles of the part and
        through the phantom's centroid; and 2-means."""
        from scipy.cluster.vq import kmeans2

        points = self.pts[index]
        mean = points.mean(axis=0)
        centred = points - mean
        normals = list(np.linalg.svd(centred, full_matrices=False)[2]) + list(_FIXED_NORMALS)
        through = []
        if len(covered) >= 10:
            ghost = self.outside[covered]
            normals += list(np.linalg.svd(ghost - ghost.mean(axis=0), full_matrices=False)[2])
            through = [ghost.mean(axis=0) - mean]
        labels = []
        for n in normals:
            proj = centred @ n
            cuts = list(np.quantile(proj, np.linspace(0.1, 0.9, self.offsets))) + [t @ n for t in through]
            labels += [proj > c for c in cuts]
        labels.append(kmeans2(points, 2, minit="++", seed=int(self.rng.integers(1 << 31)))[1] == 1)
        return labels

    def best_split(self, index: np.ndarray, covered: np.ndarray):
        """(phantom left, halves, their phantoms) of the best split of the points pts[index], or
        None. A half's hull lies in the whole's, so only the whole's phantom points are tested."""
        labels = self.candidates(index, covered)
        # ranked on the surface points alone (an interior point is no vertex of a half's hull
        # unless it lies on the cut) and at most `probes` of the phantom points
        probes = self.probes
        probe = covered if len(covered) <= probes else np.sort(self.rng.choice(covered, probes, replace=False))
        points, shell = self.pts[index], index < self.n_shell
        best, best_left = None, np.inf
        for lab in labels:
            if min((lab & shell).sum(), (~lab & shell).sum()) < 4:
                continue
            left = sum(len(self.phantom(points[h & shell], probe)) for h in (~lab, lab))
            if left < best_left:
                best, best_left = lab, left
        if best is None:
            return None
        halves = [index[~best], index[best]]
        left = [self.phantom(self.pts[h], covered) for h in halves]
        return sum(map(len, left)), halves, left
