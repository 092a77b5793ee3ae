"""Points in an object's box labelled inside or outside its mesh (`SolidSamples`).

The decomposition's trimming and refinement (`hull_trim.py`, `hull_split.py`) measure hulls on
these points: exactly, by ray parity through manifold3d, where the mesh is a closed oriented
manifold, else by the sign of a distance function.
"""

from __future__ import annotations

import numpy as np
import trimesh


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
