"""A picture of a prepared object: the mesh, its collision hulls, and a slice of its SDF.

matplotlib with the Agg backend: works on a headless machine.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from xhand_mjx.objects.prepare import PreparedObject


def _equal_axes(ax, pts: np.ndarray) -> None:
    c = (pts.max(axis=0) + pts.min(axis=0)) / 2
    r = (pts.max(axis=0) - pts.min(axis=0)).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r)
    ax.set_ylim(c[1] - r, c[1] + r)
    ax.set_zlim(c[2] - r, c[2] + r)
    ax.set_box_aspect((1, 1, 1))
    ax.set_axis_off()


def object_figure(obj: PreparedObject, path: Path, slice_axis: int = 1) -> Path:
    """Writes a 3-panel PNG: mesh, hulls (one colour each), SDF slice through the origin."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from xhand_mjx.objects.sdf import query

    fig = plt.figure(figsize=(12, 4.2))
    v, f = obj.vertices, obj.faces
    ax = fig.add_subplot(1, 3, 1, projection="3d")
    ax.add_collection3d(
        Poly3DCollection(v[f], facecolor=(0.45, 0.6, 0.85), edgecolor=(0.2, 0.3, 0.5, 0.15), linewidth=0.2)
    )
    _equal_axes(ax, v)
    ax.set_title(f"{obj.name}: {len(f)} faces, {obj.volume * 1e6:.1f} cm³")

    ax = fig.add_subplot(1, 3, 2, projection="3d")
    colours = plt.cm.tab10(np.arange(10))
    hulls = obj.hulls.hulls
    for i, h in enumerate(hulls):
        try:
            tri = ConvexHull(h).simplices
        except QhullError:
            continue
        ax.add_collection3d(
            Poly3DCollection(h[tri], facecolor=colours[i % 10], edgecolor=(0, 0, 0, 0.2), linewidth=0.2, alpha=0.8)
        )
    _equal_axes(ax, v)
    counts = obj.hulls.counts[obj.hulls.valid]
    ax.set_title(
        f"{len(hulls)} hulls, {int(counts.max()) if len(counts) else 0} vertices max\n"
        f"union/mesh volume {obj.fit['volume_ratio']:.2f}, surface within 2 mm {obj.fit['coverage_2mm']:.1%}"
    )

    ax = fig.add_subplot(1, 3, 3)
    u, w = [i for i in range(3) if i != slice_axis]
    lo, hi = v.min(axis=0) - 0.03, v.max(axis=0) + 0.03
    gu, gw = np.meshgrid(np.linspace(lo[u], hi[u], 160), np.linspace(lo[w], hi[w], 160))
    pts = np.zeros(gu.shape + (3,))
    pts[..., u], pts[..., w] = gu, gw
    dist = np.asarray(query(obj.sdf, pts)[0]) * 100
    levels = np.linspace(-3, 3, 25)
    cs = ax.contourf(gu * 100, gw * 100, np.clip(dist, -3, 3), levels=levels, cmap="RdBu")
    ax.contour(gu * 100, gw * 100, dist, levels=[0.0], colors="k", linewidths=1.2)
    fig.colorbar(cs, ax=ax, label="signed distance (cm)")
    names = "xyz"
    ax.set_xlabel(f"{names[u]} (cm)")
    ax.set_ylabel(f"{names[w]} (cm)")
    ax.set_aspect("equal")
    ax.set_title(f"SDF slice {names[slice_axis]} = 0 (grid {'x'.join(map(str, np.asarray(obj.sdf.values).shape))})")
    return save_figure(fig, path)


def save_figure(fig, path) -> Path:
    """Writes a matplotlib figure as PNG (its folder made) and closes it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
