"""Signed distance grids of object meshes, in the object frame (docs/method.md §3.3).

The IBS needs the scene distance and its direction at thousands of points per env and step, out
to ~16 cm around the palm; Q1 needs the same near the surface. A mesh is sampled once, offline,
on a cubic-cell grid (`build_sdf`), and `query` interpolates it trilinearly inside the grid box
and extrapolates outside. Distances are metres, negative inside the object; all positions are in
the object frame (transform world points by the inverse object pose before querying).
"""

from __future__ import annotations

import functools
import math

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

_PAIRS_PER_CHUNK = 1 << 22  # point-triangle pairs per jitted call: ~16 MB per f32 temporary
_BLOCK = 4  # build_sdf culls triangles per block of 4^3 grid points


@flax.struct.dataclass
class SdfGrid:
    """A sampled signed distance field; every field is an array leaf, so grids stack and vmap.

    Attributes:
      values: (nx, ny, nz) float32 signed distance at the grid points, metres, negative inside.
      origin: (3,) position of grid point [0, 0, 0], object frame.
      spacing: () cell size, metres (cells are cubes).
      extent_max: (3,) the far corner of this object's own box, origin + (n - 1) * spacing.
        After `stack_grids` values may be padded beyond it; queries only read inside it.
      closest: (nx, ny, nz, 3) float32, each grid point's nearest surface point q - d(q) g(q)
        (g: the unit central-difference gradient), derived from `values` (`make_grid`); the
        bound outside the box reads it.
      row0: () int, the x-row of `values` and `closest` where this grid starts: 0 for a grid
        of its own; a library (`grid_library`) keeps many grids end to end along x, and one
        object's grid (`library_grid`) shares those arrays and reads from its own row0 on.
    """

    values: jax.Array
    origin: jax.Array
    spacing: jax.Array
    extent_max: jax.Array
    closest: jax.Array
    row0: jax.Array = 0


def make_grid(values: np.ndarray, origin: np.ndarray, spacing: float) -> SdfGrid:
    """An SdfGrid from sampled values, with the derived fields (extent_max, closest)."""
    values = np.asarray(values, np.float32)
    origin = np.asarray(origin, np.float64)
    spacing = float(spacing)
    shape = np.array(values.shape)
    grad = np.stack(np.gradient(values.astype(np.float64), spacing), axis=-1)  # central inside
    norm = np.linalg.norm(grad, axis=-1, keepdims=True)
    axes = [origin[i] + spacing * np.arange(shape[i]) for i in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    centre = origin + 0.5 * (shape - 1) * spacing
    fallback = points - centre  # where the gradient vanishes (a sphere's centre): from the centre
    fallback /= np.maximum(np.linalg.norm(fallback, axis=-1, keepdims=True), 1e-12)
    unit = np.where(norm > 1e-3, grad / np.maximum(norm, 1e-12), fallback)
    closest = points - values[..., None] * unit
    # float32 in numpy, then device_put: jnp.asarray runs an eager conversion op, which JAX compiles
    # anew for every grid shape (2.3 of 3.7 s of loading the 71 train objects)
    f32 = lambda x: jax.device_put(np.asarray(x, np.float32))
    return SdfGrid(
        values=f32(values),
        origin=f32(origin),
        spacing=f32(spacing),
        extent_max=f32(origin + (shape - 1) * spacing),
        closest=f32(closest),
        row0=jax.device_put(np.int32(0)),
    )


def _triangle_data(vertices: np.ndarray, faces: np.ndarray) -> dict:
    """Per-face constants: v, e, m (F, 3 corners, 3), n (F, 3), inv_ee (F, 3), ok (F,)."""
    v = np.asarray(vertices, np.float64)[np.asarray(faces)]
    e = np.roll(v, -1, axis=1) - v  # edge k runs from corner k to corner k + 1
    n = np.cross(e[:, 0], -e[:, 2])
    area2 = np.linalg.norm(n, axis=-1)
    ok = area2 > 1e-12 * max(float(np.max(np.abs(v))), 1e-9) ** 2  # degenerate: edges only
    n = n / np.where(ok, area2, 1.0)[:, None]
    m = np.cross(n[:, None, :], e)  # in-plane edge normals, pointing into the triangle
    inv_ee = 1.0 / np.maximum(np.sum(e * e, axis=-1), 1e-30)
    out = {"v": v, "e": e, "m": m, "n": n, "inv_ee": inv_ee}
    return {k: jnp.asarray(x, jnp.float32) for k, x in out.items()} | {"ok": jnp.asarray(ok)}


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _pair_terms(tri: dict, points: jax.Array):
    """Squared distance (..., P, K) of points (..., P, 3) to triangles (..., K, ...) and, for the
    winding number, the vectors d[corner][xyz] from each corner to each point.

    Plain per-component (..., P, K) arrays, not (..., 3) vectors: XLA's CPU backend then
    vectorises over triangles, ~4x faster.
    """
    p = [points[..., :, None, i] for i in range(3)]  # (..., P, 1)

    def c(name, *ix):  # one component of a per-face constant, (..., 1, K)
        return tri[name][(Ellipsis, *ix)][..., None, :]

    d = [[p[i] - c("v", k, i) for i in range(3)] for k in range(3)]
    # Closest point on a triangle: the plane projection if it falls inside, else on an edge.
    inside, edge2 = c("ok"), jnp.inf
    for k in range(3):
        e = [c("e", k, i) for i in range(3)]
        t = jnp.clip(_dot(d[k], e) * c("inv_ee", k), 0.0, 1.0)
        r = [d[k][i] - t * e[i] for i in range(3)]
        edge2 = jnp.minimum(edge2, _dot(r, r))
        inside = inside & (_dot(d[k], [c("m", k, i) for i in range(3)]) >= 0.0)
    plane2 = _dot(d[0], [c("n", i) for i in range(3)]) ** 2
    return jnp.where(inside, plane2, edge2), d


def _winding_terms(d) -> jax.Array:
    """Solid angle / 4 pi of each triangle seen from each point (Van Oosterom-Strackee)."""
    a, b, c = d
    la, lb, lc = (jnp.sqrt(_dot(x, x)) for x in d)
    # The formula takes corner - p = -d: det(-a, -b, -c) = det(a, c, b).
    det = a[0] * (c[1] * b[2] - c[2] * b[1]) + a[1] * (c[2] * b[0] - c[0] * b[2]) + a[2] * (c[0] * b[1] - c[1] * b[0])
    denom = la * lb * lc + _dot(a, b) * lc + _dot(a, c) * lb + _dot(b, c) * la
    return jnp.arctan2(det, denom) / (2.0 * math.pi)


@functools.partial(jax.jit, static_argnames="pairs")
def _all_faces_chunk(tri: dict, points: jax.Array, near_radius: jax.Array, pairs: bool):
    """(C, 3) points against all F faces: distance (C,) and winding number (C,); with `pairs`
    also every squared distance (C, F) and the winding number over faces within near_radius."""
    d2, d = _pair_terms(tri, points)
    dist, w = jnp.sqrt(jnp.min(d2, axis=-1)), _winding_terms(d)
    if not pairs:
        return dist, jnp.sum(w, axis=-1)
    wind_near = jnp.sum(jnp.where(d2 <= near_radius**2, w, 0.0), axis=-1)
    return dist, jnp.sum(w, axis=-1), d2, wind_near


@functools.partial(jax.jit, static_argnames="winding")
def _block_chunk(tri: dict, idx: jax.Array, points: jax.Array, winding: bool) -> jax.Array:
    """Points (B, P, 3) against their block's faces idx (B, K), -1 = padding: the distance
    (B, P), or with `winding` the winding number over those faces (B, P)."""
    valid = (idx >= 0)[:, None, :]
    d2, d = _pair_terms(jax.tree.map(lambda x: x[jnp.maximum(idx, 0)], tri), points)
    if winding:
        return jnp.sum(jnp.where(valid, _winding_terms(d), 0.0), axis=-1)
    return jnp.sqrt(jnp.min(jnp.where(valid, d2, jnp.inf), axis=-1))


def _chunked(fn, pairs_per_item: int, *arrays):
    """fn over the leading axis of numpy arrays in chunks of a size set by pairs_per_item and
    n rounded up to a power of two (few compiles across calls and meshes), concatenated."""
    n = len(arrays[0])
    chunk = max(1, min(_PAIRS_PER_CHUNK // pairs_per_item, 1 << max(n - 1, 0).bit_length()))
    pad = -n % chunk
    arrays = [np.concatenate([a, np.repeat(a[-1:], pad, axis=0)]) for a in arrays]
    outs = [fn(*(a[i : i + chunk] for a in arrays)) for i in range(0, n + pad, chunk)]
    return jax.tree.map(lambda *o: np.concatenate(o)[:n], *outs)


def _block_pass(tri: dict, near: np.ndarray, points: np.ndarray, winding: bool) -> np.ndarray:
    """Each block's points (B, P, 3) against the faces marked in its row of near (B, F).

    Face counts vary 10x between blocks (a block deep inside a sphere is nearly equidistant
    to every face), so blocks are bucketed by count (powers of two): padding wastes < 2x.
    """
    counts = near.sum(axis=1)
    ks = np.minimum(near.shape[1], 2 ** np.ceil(np.log2(np.maximum(counts, 32))).astype(int))
    out = np.empty(points.shape[:2], np.float32)
    for k in np.unique(ks):
        sel = np.flatnonzero(ks == k)
        rows, cols = np.nonzero(near[sel])
        start = np.cumsum(counts[sel]) - counts[sel]
        idx = np.full((len(sel), k), -1, np.int32)
        idx[rows, np.arange(len(rows)) - start[rows]] = cols
        fn = lambda i, p: _block_chunk(tri, i, p, winding)
        out[sel] = _chunked(fn, points.shape[1] * k, idx, points[sel])
    return out


def mesh_sdf(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Exact signed distance from points to a triangle mesh, brute force over all faces.

    Args:
      vertices: (V, 3) float mesh vertices, object frame, metres.
      faces: (F, 3) int vertex indices, counter-clockwise seen from outside.
      points: (P, 3) query points, same frame.

    Returns:
      (P,) float32 distance to the nearest triangle, negative where the generalised winding
      number exceeds 1/2 (inside; robust for closed meshes). O(P F) work (~30 ns a pair on
      2 CPU cores) in chunks of ~4M pairs, so memory stays well under 1 GB.
    """
    tri = _triangle_data(vertices, faces)
    points = np.asarray(points, np.float32).reshape(-1, 3)
    fn = lambda p: _all_faces_chunk(tri, p, jnp.float32(0.0), pairs=False)
    dist, wind = _chunked(fn, len(faces), points)
    return np.where(wind > 0.5, -dist, dist)


def build_sdf(vertices: np.ndarray, faces: np.ndarray, resolution: int = 64, margin: float = 0.02) -> SdfGrid:
    """Samples a mesh's exact signed distance (as `mesh_sdf`) on a cubic-cell grid around it.

    The grid covers the mesh's axis-aligned box grown by `margin` on every side; `resolution`
    points span the longest side and the other axes get as many cubic cells as they need (the
    box is grown a little to fit them, centred), so `values.shape` is fixed per (mesh,
    resolution), not per resolution: use `stack_grids` to batch several objects.

    Brute force (points x faces) is too slow on a CPU (64^3 x 5k faces: ~30 s), so triangles
    are culled per block of 4^3 points, exactly: the block centres are solved against all
    faces, and a block's points only against faces within (centre distance + 2 block radii) of
    its centre. A block farther than its radius from the surface takes its centre's sign; a
    block near the surface sums the solid angles of faces within 5 radii exactly and takes the
    rest from its centre (that far part varies by <= 0.1 over a block in tests on spheres,
    boxes, plates and tori, and W of a closed mesh is 0 or 1, so the inside test is unchanged).
    Measured on 2 AMD EPYC CPU cores (jax 0.10), 64^3 points: 1.8 s against a 5,120-face
    icosphere (4.1 s on the first call, compiles included), 6 s against 20,480 faces (peak
    resident memory 1.3 GB).

    Args:
      vertices: (V, 3) float mesh vertices, object frame, metres.
      faces: (F, 3) int, closed mesh, counter-clockwise seen from outside.
      resolution: number of grid points along the longest side (>= 2).
      margin: metres of free space around the mesh's box (> 0 keeps the box boundary outside
        the object, which `query`'s extrapolation relies on).

    Returns:
      SdfGrid with values (nx, ny, nz), all <= resolution.
    """
    vertices = np.asarray(vertices, np.float64)
    lo, hi = vertices.min(axis=0) - margin, vertices.max(axis=0) + margin
    spacing = float(np.max(hi - lo)) / (resolution - 1)
    shape = np.maximum(np.ceil((hi - lo) / spacing - 1e-6).astype(int) + 1, 2)
    origin = 0.5 * (lo + hi) - 0.5 * (shape - 1) * spacing
    # Grid points as (blocks, 4^3), the grid padded up to whole blocks.
    s, nb = _BLOCK, -(-shape // _BLOCK)
    axes = [origin[i] + spacing * np.arange(nb[i] * s) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    blocks = grid.reshape(nb[0], s, nb[1], s, nb[2], s, 3).transpose(0, 2, 4, 1, 3, 5, 6)
    points = blocks.reshape(-1, s**3, 3).astype(np.float32)
    radius = 0.5 * (s - 1) * math.sqrt(3.0) * spacing

    tri = _triangle_data(vertices, faces)
    centre_fn = lambda c: _all_faces_chunk(tri, c, np.float32(5 * radius), pairs=True)
    dist_c, wind_c, d2, wind_near_c = _chunked(centre_fn, len(faces), points.mean(axis=1))
    # A point within `radius` of its block centre has its nearest face within dist_c + 2 radius.
    dist = _block_pass(tri, d2 <= (dist_c[:, None] + 2 * radius) ** 2, points, winding=False)
    inside = np.repeat((wind_c > 0.5)[:, None], s**3, axis=1)
    band = np.abs(dist_c) <= radius  # only these blocks can hold surface
    if band.any():
        near = d2[band] <= np.float32(5 * radius) ** 2  # the same float32 test as the kernel
        wind = _block_pass(tri, near, points[band], winding=True)
        inside[band] = wind + (wind_c - wind_near_c)[band, None] > 0.5
    values = np.where(inside, -dist, dist).reshape(*nb, s, s, s).transpose(0, 3, 1, 4, 2, 5)
    values = values.reshape(nb * s)[: shape[0], : shape[1], : shape[2]]
    # the grid keeps origin and spacing in float32 (so does the object cache): derive `closest`
    # from those same rounded numbers, so that a cached grid equals a fresh one bit for bit
    return make_grid(values, origin.astype(np.float32), np.float32(spacing))


def stack_grids(grids: list[SdfGrid]) -> SdfGrid:
    """Stacks grids of different shapes into one batch, for vmap over objects.

    Values are padded on the high side of each axis by repeating the edge, to the largest shape;
    each grid keeps its own origin, spacing and extent_max, so queries give the same results as
    on the unpadded grid.

    Args:
      grids: B grids.

    Returns:
      SdfGrid with values (B, nx_max, ny_max, nz_max), origin (B, 3), spacing (B,),
      extent_max (B, 3).
    """
    shape = np.max([g.values.shape for g in grids], axis=0)
    pad = lambda a: np.pad(
        np.asarray(a), [(0, s - n) for s, n in zip(shape, a.shape)] + [(0, 0)] * (a.ndim - 3), mode="edge"
    )
    return SdfGrid(
        values=jnp.asarray(np.stack([pad(g.values) for g in grids])),
        origin=jnp.stack([g.origin for g in grids]),
        spacing=jnp.stack([g.spacing for g in grids]),
        extent_max=jnp.stack([g.extent_max for g in grids]),
        closest=jnp.asarray(np.stack([pad(g.closest) for g in grids])),
        row0=jnp.zeros(len(grids), jnp.int32),
    )


def grid_library(grids: list[SdfGrid]) -> SdfGrid:
    """Many objects' grids in one SdfGrid whose `values` (B * nx_max, ny_max, nz_max) and
    `closest` hold them end to end along x (padded like `stack_grids`), with per-object origin,
    spacing, extent_max and row0 (B, ...). Select one with `library_grid`: under vmap over envs
    with a per-env object index, the big arrays are shared, not copied per env."""
    stacked = stack_grids(grids)
    b, nx = stacked.values.shape[:2]
    return stacked.replace(
        values=stacked.values.reshape(b * nx, *stacked.values.shape[2:]),
        closest=stacked.closest.reshape(b * nx, *stacked.closest.shape[2:]),
        row0=jnp.arange(b, dtype=jnp.int32) * nx,
    )


def library_grid(library: SdfGrid, index: jax.Array) -> SdfGrid:
    """Object `index`'s grid from a `grid_library`: the same queries as that object's own grid."""
    return library.replace(
        origin=library.origin[index],
        spacing=library.spacing[index],
        extent_max=library.extent_max[index],
        row0=library.row0[index],
    )


def _unit(v: jax.Array, fallback: jax.Array, eps: float) -> jax.Array:
    norm = jnp.linalg.norm(v, axis=-1, keepdims=True)
    ok = norm > eps
    return jnp.where(ok, v / jnp.where(ok, norm, 1.0), fallback)


def _cell(grid: SdfGrid, p: jax.Array):
    """Corner indices (..., 3, 2) and fractions (..., 3) of the cells holding box points p."""
    u = (p - grid.origin) / grid.spacing
    # Clip to this grid's own last cell, not the padded array's: identical results when stacked.
    last_cell = jnp.round((grid.extent_max - grid.origin) / grid.spacing) - 1.0
    i0 = jnp.clip(jnp.floor(u), 0.0, last_cell)
    return i0.astype(jnp.int32)[..., None] + jnp.arange(2), u - i0


def _corners(field: jax.Array, idx: jax.Array, row0=0) -> jax.Array:
    """field at the 8 corners: (..., 2, 2, 2, *field.shape[3:]); x indices start at row0."""
    return field[idx[..., 0, :, None, None] + row0, idx[..., 1, None, :, None], idx[..., 2, None, None, :]]


def _weights(f: jax.Array) -> jax.Array:
    return jnp.stack([1.0 - f, f], axis=-1)  # (..., 3 axes, 2 ends)


def _interp(corners, wx, wy, wz):
    """Tensor-product interpolation of (..., 2, 2, 2, C) corners; w*: (..., 2) per axis."""
    return jnp.einsum("...ijkc,...i,...j,...k->...c", corners, wx, wy, wz)


def _trilinear(grid: SdfGrid, p: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Value and analytic gradient of the trilinear interpolant at (..., 3) points in the box."""
    idx, f = _cell(grid, p)
    corners = _corners(grid.values, idx, grid.row0)[..., None]
    w = _weights(f)
    dw = jnp.broadcast_to(jnp.array([-1.0, 1.0], w.dtype), w.shape) / grid.spacing  # d w / d p
    x, y, z = (w[..., a, :] for a in range(3))
    dx, dy, dz = (dw[..., a, :] for a in range(3))
    grad = jnp.concatenate([_interp(corners, dx, y, z), _interp(corners, x, dy, z), _interp(corners, x, y, dz)], -1)
    return _interp(corners, x, y, z)[..., 0], grad


def _value(grid: SdfGrid, p: jax.Array) -> jax.Array:
    idx, f = _cell(grid, p)
    w = _weights(f)
    return _interp(_corners(grid.values, idx, grid.row0)[..., None], w[..., 0, :], w[..., 1, :], w[..., 2, :])[..., 0]


def _corner_bound(grid: SdfGrid, q: jax.Array, points: jax.Array):
    """The distances |p - s_c| from p to the surface points s_c stored at the 8 corners of q's
    cell, blended with q's trilinear weights: (...) bound and (..., 3) unit direction away from
    the surface. Each |p - s_c| bounds p's distance from above, so their weighted mean does too,
    and it is continuous in p. (Interpolating the s_c themselves would not give a bound: above
    a bowl's axis, corners on either side point at opposite sides of the rim, their mean at
    neither, while every rim point is at the right distance.)"""
    idx, f = _cell(grid, q)
    corners = _corners(grid.closest, idx, grid.row0)  # (..., 2, 2, 2, 3)
    w = _weights(f)
    weight = w[..., 0, :, None, None] * w[..., 1, None, :, None] * w[..., 2, None, None, :]
    to = points[..., None, None, None, :] - corners
    dist = jnp.linalg.norm(to, axis=-1)
    unit = to / jnp.maximum(dist, 1e-12)[..., None]
    return jnp.sum(weight * dist, axis=(-3, -2, -1)), jnp.sum(weight[..., None] * unit, axis=(-4, -3, -2))


def _outside(grid: SdfGrid, points: jax.Array):
    """For points outside the box: two upper bounds of the distance (2, ...) and their
    directions (2, ..., 3), from the cell of the nearest box point and from the cell where the
    ray from the box centre to p leaves the box."""
    centre = 0.5 * (grid.origin + grid.extent_max)
    q_near = jnp.clip(points, grid.origin, grid.extent_max)
    offset = points - centre
    t = jnp.min((grid.extent_max - centre) / jnp.maximum(jnp.abs(offset), 1e-12), axis=-1)
    q_ray = jnp.clip(centre + offset * jnp.minimum(t, 1.0)[..., None], grid.origin, grid.extent_max)
    near, ray = _corner_bound(grid, q_near, points), _corner_bound(grid, q_ray, points)
    return q_near, jnp.stack([near[0], ray[0]]), jnp.stack([near[1], ray[1]])


def query(grid: SdfGrid, points: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Signed distance and its direction at points, from a grid (jittable, vmappable).

    Inside the grid box: trilinear interpolation of the samples, and the analytic gradient of
    that interpolant normalised (the direction from the box centre where it vanishes). Its error
    against the true field is O(spacing^2 x curvature) for the distance and O(spacing x
    curvature) for the gradient where the field is smooth, and at most ~spacing / 2 across
    creases (the medial axis, sharp edges).

    Outside the box: each grid point stores its nearest surface point s = q - d(q) g(q)
    (`make_grid`), so |p - s| bounds p's distance from above (up to the grid's error). For a box
    point q, the distances from p to the s of the 8 corners of q's cell, blended with q's
    trilinear weights, are such a bound, continuous in p (`_corner_bound`). Two q are tried and
    the smaller bound kept: the nearest box point (right for flat faces and edges) and the point
    where the ray from the box centre to p leaves the box (right for round objects). The error
    is 0 <= d - d_true <= |s - s_p| (s_p: p's true nearest point) <= the object's diameter, so
    the relative error -> 0 far away. The direction outside is the blend of the unit vectors
    (p - s) / |p - s|, not the derivative of d; they differ by O(|s - s_p| / d).

    Args:
      grid: SdfGrid (unbatched; vmap over a `stack_grids` batch for several objects).
      points: (..., 3) query points, object frame, metres.

    Returns:
      dist: (...) signed distance, metres, negative inside.
      grad: (..., 3) unit vector, the direction of increasing distance (outward normal at the
        surface), object frame.
    """
    points = jnp.asarray(points, grid.values.dtype)  # numpy float64 input would mix dtypes
    q_near, bound, direction = _outside(grid, points)
    centre = 0.5 * (grid.origin + grid.extent_max)
    from_centre = _unit(q_near - centre, jnp.array([1.0, 0.0, 0.0], points.dtype), 1e-9)
    value, raw = _trilinear(grid, q_near)
    g_inside = _unit(raw, from_centre, 1e-3)
    ray = bound[1] < bound[0]
    outside = jnp.any(points != q_near, axis=-1)
    dist = jnp.where(outside, jnp.minimum(bound[0], bound[1]), value)
    g_out = _unit(jnp.where(ray[..., None], direction[1], direction[0]), g_inside, 1e-9)
    return dist, jnp.where(outside[..., None], g_out, g_inside)


def query_distance(grid: SdfGrid, points: jax.Array) -> jax.Array:
    """`query`'s distance alone (the same values), at about a third of its work."""
    points = jnp.asarray(points, grid.values.dtype)
    q_near, bound, _ = _outside(grid, points)
    outside = jnp.any(points != q_near, axis=-1)
    return jnp.where(outside, jnp.minimum(bound[0], bound[1]), _value(grid, q_near))


_query_distance_jit = jax.jit(query_distance)


def sdf_distance(grid: SdfGrid, points: np.ndarray) -> np.ndarray:
    """`query_distance` at many (P, 3) numpy points, in `_chunked`'s power-of-two chunks (a few
    compiles serve any P)."""
    return _chunked(lambda p: _query_distance_jit(grid, p), 1, np.asarray(points, np.float32).reshape(-1, 3))
