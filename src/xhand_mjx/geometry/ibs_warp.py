"""The IBS's distance evaluations as two Warp kernels (`IbsConfig.kernels="warp"`).

`geometry.ibs` evaluates f = d_hand - d_scene at a few thousand grid cells per env (the grid
pass) and then moves the IBS cells onto f = 0 by Newton steps (the projection). Written in JAX,
XLA splits each pass into many fused loops whose intermediates (per cell: each primitive's
local coordinates, the object grid's eight corners of two bounds) go through the card's memory,
and compiling them is a large part of the env's compile. Here each pass is one Warp kernel, one
thread per (env, cell): the hand's primitives and the object's SDF grid are read in registers
and only the results are written. They compute what the JAX functions compute
(`hand_distance.hand_sdf` / `hand_distance`, `scene_distance.scene_sdf` / `scene_distance`,
`objects.sdf.query` / `query_distance`, `ibs.sample_ibs`'s Newton loop), formula for formula;
`tests/test_geometry_ibs_warp.py` checks them against those on Warp's CPU device.

The kernels are batched over envs explicitly: `geometry.ibs` calls them per env inside the
env's vmap, and a `custom_vmap` rule hands them the whole batch (the per-env inputs with a
leading env axis, the hand's primitive table and the object library shared). Everything is in
the world frame unless named `_obj` (the object frame) or `_prim` (a primitive's frame).
Needs the optional warp-lang package (`pip install 'xhand_mjx[warp]'`).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import warp as wp

from xhand_mjx.geometry import hand_distance

# nothing differentiates through the IBS (it is the observation): no adjoint kernels, which would
# double the code that Warp compiles the first time on each machine (NVRTC on a GPU)
wp.set_module_options({"enable_backward": False})

BOX = wp.constant(hand_distance.BOX)
CAPSULE = wp.constant(hand_distance.CAPSULE)
_BIG = wp.constant(1.0e30)  # f and d_scene at a cell index past the cube's end (dropped by the caller)


# --- one primitive (hand_distance._static_local_dist / _local_sdf) ----------------------------


@wp.func
def _prim_dist(kind: int, size: wp.vec3, q: wp.vec3) -> float:
    if kind == BOX:
        over = wp.vec3(wp.abs(q[0]) - size[0], wp.abs(q[1]) - size[1], wp.abs(q[2]) - size[2])
        deepest = wp.max(wp.max(over[0], over[1]), over[2])
        if deepest > 0.0:
            return wp.length(wp.vec3(wp.max(over[0], 0.0), wp.max(over[1], 0.0), wp.max(over[2], 0.0)))
        return deepest
    z = float(0.0)
    if kind == CAPSULE:
        z = wp.clamp(q[2], -size[1], size[1])
    return wp.length(wp.vec3(q[0], q[1], q[2] - z)) - size[0]


@wp.func
def _safe_unit(v: wp.vec3, fallback: wp.vec3) -> wp.vec3:
    n2 = wp.dot(v, v)
    if n2 > 1.0e-24:
        return v / wp.sqrt(n2)
    return fallback


@wp.func
def _prim_normal(kind: int, size: wp.vec3, q: wp.vec3) -> wp.vec3:
    """The unit outward gradient of `_prim_dist` at q (primitive frame)."""
    if kind == BOX:
        over = wp.vec3(wp.abs(q[0]) - size[0], wp.abs(q[1]) - size[1], wp.abs(q[2]) - size[2])
        face = int(0)  # argmax, the first of equal maxima
        if over[1] > over[face]:
            face = 1
        if over[2] > over[face]:
            face = 2
        sign = wp.vec3(1.0, 1.0, 1.0)
        for a in range(3):
            if q[a] < 0.0:
                sign[a] = -1.0
        face_dir = wp.vec3(0.0, 0.0, 0.0)
        face_dir[face] = sign[face]
        if over[face] > 0.0:
            out = wp.vec3(
                wp.max(over[0], 0.0) * sign[0], wp.max(over[1], 0.0) * sign[1], wp.max(over[2], 0.0) * sign[2]
            )
            return _safe_unit(out, face_dir)
        return face_dir
    z = float(0.0)
    if kind == CAPSULE:
        z = wp.clamp(q[2], -size[1], size[1])
    return _safe_unit(wp.vec3(q[0], q[1], q[2] - z), wp.vec3(0.0, 0.0, 1.0))


@wp.func
def _nearest_prim(
    e: int,
    p: wp.vec3,
    prim_pos: wp.array2d(dtype=wp.vec3),
    prim_rot: wp.array2d(dtype=wp.mat33),
    kind: wp.array(dtype=wp.int32),
    size: wp.array(dtype=wp.vec3),
) -> int:
    """hand_sdf's nearest primitive: the first of the smallest distances."""
    best_d = float(_BIG)
    best_g = int(0)  # a variable: Warp refuses to change a constant in a dynamic loop
    for g in range(kind.shape[0]):
        q = wp.transpose(prim_rot[e, g]) * (p - prim_pos[e, g])
        d = _prim_dist(kind[g], size[g], q)
        if d < best_d:
            best_d = d
            best_g = g
    return best_g


# --- the object's SDF grid (objects.sdf) ------------------------------------------------------


@wp.struct
class _Cell:
    i: wp.vec3i  # the lower corner's indices
    f: wp.vec3  # fractions in the cell


@wp.func
def _cell(q: wp.vec3, origin: wp.vec3, spacing: float, extent: wp.vec3) -> _Cell:
    u = wp.cw_div(q - origin, wp.vec3(spacing, spacing, spacing))
    last = wp.vec3(
        wp.round((extent[0] - origin[0]) / spacing) - 1.0,
        wp.round((extent[1] - origin[1]) / spacing) - 1.0,
        wp.round((extent[2] - origin[2]) / spacing) - 1.0,
    )
    i0 = wp.vec3(
        wp.clamp(wp.floor(u[0]), 0.0, last[0]),
        wp.clamp(wp.floor(u[1]), 0.0, last[1]),
        wp.clamp(wp.floor(u[2]), 0.0, last[2]),
    )
    c = _Cell()
    c.i = wp.vec3i(int(i0[0]), int(i0[1]), int(i0[2]))
    c.f = u - i0
    return c


@wp.func
def _w(f: float, end: int) -> float:
    if end == 0:
        return 1.0 - f
    return f


@wp.func
def _trilinear_value(values: wp.array3d(dtype=float), row0: int, c: _Cell) -> float:
    v = float(0.0)
    for a in range(2):
        for b in range(2):
            for k in range(2):
                w = _w(c.f[0], a) * _w(c.f[1], b) * _w(c.f[2], k)
                v += w * values[row0 + c.i[0] + a, c.i[1] + b, c.i[2] + k]
    return v


@wp.func
def _trilinear_grad(values: wp.array3d(dtype=float), row0: int, c: _Cell, spacing: float) -> wp.vec3:
    """The analytic gradient of the trilinear interpolant (not normalised)."""
    g = wp.vec3(0.0, 0.0, 0.0)
    for a in range(2):
        for b in range(2):
            for k in range(2):
                v = values[row0 + c.i[0] + a, c.i[1] + b, c.i[2] + k]
                da = (2.0 * float(a) - 1.0) / spacing
                db = (2.0 * float(b) - 1.0) / spacing
                dk = (2.0 * float(k) - 1.0) / spacing
                g += v * wp.vec3(
                    da * _w(c.f[1], b) * _w(c.f[2], k),
                    _w(c.f[0], a) * db * _w(c.f[2], k),
                    _w(c.f[0], a) * _w(c.f[1], b) * dk,
                )
    return g


@wp.struct
class _Bound:
    dist: float
    away: wp.vec3  # the blend of unit vectors from the stored surface points to p


@wp.func
def _corner_bound(closest: wp.array3d(dtype=wp.vec3), row0: int, c: _Cell, p: wp.vec3) -> _Bound:
    b = _Bound()
    b.dist = 0.0
    b.away = wp.vec3(0.0, 0.0, 0.0)
    for i in range(2):
        for j in range(2):
            for k in range(2):
                w = _w(c.f[0], i) * _w(c.f[1], j) * _w(c.f[2], k)
                to = p - closest[row0 + c.i[0] + i, c.i[1] + j, c.i[2] + k]
                d = wp.length(to)
                b.dist += w * d
                b.away += w * (to / wp.max(d, 1.0e-12))
    return b


@wp.struct
class _Grid:
    origin: wp.vec3
    spacing: float
    extent: wp.vec3
    row0: int


@wp.func
def _clip_box(p: wp.vec3, grid: _Grid) -> wp.vec3:
    return wp.vec3(
        wp.clamp(p[0], grid.origin[0], grid.extent[0]),
        wp.clamp(p[1], grid.origin[1], grid.extent[1]),
        wp.clamp(p[2], grid.origin[2], grid.extent[2]),
    )


@wp.func
def _ray_point(p: wp.vec3, grid: _Grid) -> wp.vec3:
    """Where the ray from the box centre to p leaves the box (p itself inside)."""
    centre = 0.5 * (grid.origin + grid.extent)
    offset = p - centre
    t = float(_BIG)
    for a in range(3):
        t = wp.min(t, (grid.extent[a] - centre[a]) / wp.max(wp.abs(offset[a]), 1.0e-12))
    return _clip_box(centre + offset * wp.min(t, 1.0), grid)


@wp.func
def _grid_distance(
    values: wp.array3d(dtype=float), closest: wp.array3d(dtype=wp.vec3), grid: _Grid, p_obj: wp.vec3
) -> float:
    """objects.sdf.query_distance."""
    q_near = _clip_box(p_obj, grid)
    if q_near == p_obj:
        return _trilinear_value(values, grid.row0, _cell(q_near, grid.origin, grid.spacing, grid.extent))
    near = _corner_bound(closest, grid.row0, _cell(q_near, grid.origin, grid.spacing, grid.extent), p_obj)
    q_ray = _ray_point(p_obj, grid)
    ray = _corner_bound(closest, grid.row0, _cell(q_ray, grid.origin, grid.spacing, grid.extent), p_obj)
    return wp.min(near.dist, ray.dist)


@wp.func
def _unit_or(v: wp.vec3, fallback: wp.vec3, eps: float) -> wp.vec3:
    n = wp.length(v)
    if n > eps:
        return v / n
    return fallback


@wp.func
def _grid_inside_normal(values: wp.array3d(dtype=float), grid: _Grid, q_near: wp.vec3) -> wp.vec3:
    """query's direction inside the box: the trilinear gradient, normalised (from the box centre
    where it vanishes)."""
    c = _cell(q_near, grid.origin, grid.spacing, grid.extent)
    raw = _trilinear_grad(values, grid.row0, c, grid.spacing)
    from_centre = _unit_or(q_near - 0.5 * (grid.origin + grid.extent), wp.vec3(1.0, 0.0, 0.0), 1.0e-9)
    return _unit_or(raw, from_centre, 1.0e-3)


@wp.struct
class _Query:
    dist: float
    normal: wp.vec3  # object frame


@wp.func
def _grid_query(
    values: wp.array3d(dtype=float), closest: wp.array3d(dtype=wp.vec3), grid: _Grid, p_obj: wp.vec3
) -> _Query:
    """objects.sdf.query."""
    r = _Query()
    q_near = _clip_box(p_obj, grid)
    if q_near == p_obj:
        c = _cell(q_near, grid.origin, grid.spacing, grid.extent)
        r.dist = _trilinear_value(values, grid.row0, c)
        r.normal = _grid_inside_normal(values, grid, q_near)
        return r
    near = _corner_bound(closest, grid.row0, _cell(q_near, grid.origin, grid.spacing, grid.extent), p_obj)
    q_ray = _ray_point(p_obj, grid)
    ray = _corner_bound(closest, grid.row0, _cell(q_ray, grid.origin, grid.spacing, grid.extent), p_obj)
    away = near.away
    r.dist = near.dist
    if ray.dist < near.dist:
        away = ray.away
        r.dist = ray.dist
    if wp.length(away) > 1.0e-9:
        r.normal = wp.normalize(away)
    else:
        r.normal = _grid_inside_normal(values, grid, q_near)
    return r


# --- the kernels ------------------------------------------------------------------------------


@wp.struct
class _Scene:
    obj_pos: wp.vec3
    obj_rot: wp.mat33
    floor_z: float
    grid: _Grid


@wp.func
def _scene(
    e: int,
    obj_pos: wp.array(dtype=wp.vec3),
    obj_rot: wp.array(dtype=wp.mat33),
    floor_z: wp.array(dtype=float),
    origin: wp.array(dtype=wp.vec3),
    spacing: wp.array(dtype=float),
    extent: wp.array(dtype=wp.vec3),
    row0: wp.array(dtype=wp.int32),
) -> _Scene:
    s = _Scene()
    s.obj_pos = obj_pos[e]
    s.obj_rot = obj_rot[e]
    s.floor_z = floor_z[e]
    s.grid.origin = origin[e]
    s.grid.spacing = spacing[e]
    s.grid.extent = extent[e]
    s.grid.row0 = row0[e]
    return s


@wp.kernel
def grid_pass_kernel(
    # per env (the order of _split)
    cell: wp.array2d(dtype=wp.int32),
    palm_centre: wp.array(dtype=wp.vec3),
    palm_rot: wp.array(dtype=wp.mat33),
    prim_pos: wp.array2d(dtype=wp.vec3),
    prim_rot: wp.array2d(dtype=wp.mat33),
    obj_pos: wp.array(dtype=wp.vec3),
    obj_rot: wp.array(dtype=wp.mat33),
    floor_z: wp.array(dtype=float),
    origin: wp.array(dtype=wp.vec3),
    spacing: wp.array(dtype=float),
    extent: wp.array(dtype=wp.vec3),
    row0: wp.array(dtype=wp.int32),
    # shared by the batch
    offsets: wp.array(dtype=wp.vec3),
    kind: wp.array(dtype=wp.int32),
    size: wp.array(dtype=wp.vec3),
    values: wp.array3d(dtype=float),
    closest: wp.array3d(dtype=wp.vec3),
    # outputs
    f_out: wp.array2d(dtype=float),
    d_scene_out: wp.array2d(dtype=float),
):
    """f and d_scene at cell `cell[e, m]` of env e (an index into `offsets`, palm frame)."""
    e, m = wp.tid()
    idx = cell[e, m]
    if idx >= offsets.shape[0]:
        f_out[e, m] = _BIG
        d_scene_out[e, m] = _BIG
        return
    p = palm_centre[e] + palm_rot[e] * offsets[idx]
    d_hand = float(_BIG)
    for g in range(kind.shape[0]):
        d_hand = wp.min(d_hand, _prim_dist(kind[g], size[g], wp.transpose(prim_rot[e, g]) * (p - prim_pos[e, g])))
    s = _scene(e, obj_pos, obj_rot, floor_z, origin, spacing, extent, row0)
    p_obj = wp.transpose(s.obj_rot) * (p - s.obj_pos)
    d_scene = wp.min(_grid_distance(values, closest, s.grid, p_obj), p[2] - s.floor_z)
    f_out[e, m] = d_hand - d_scene
    d_scene_out[e, m] = d_scene


@wp.struct
class _Eval:
    x: wp.vec3
    h_dist: float
    h_normal: wp.vec3
    h_prim: int
    h_normal_prim: wp.vec3  # the outward normal in the nearest primitive's frame (for `inner`)
    s_dist: float
    s_normal: wp.vec3
    s_object: int


@wp.func
def _evaluate(
    e: int,
    x: wp.vec3,
    prim_pos: wp.array2d(dtype=wp.vec3),
    prim_rot: wp.array2d(dtype=wp.mat33),
    kind: wp.array(dtype=wp.int32),
    size: wp.array(dtype=wp.vec3),
    s: _Scene,
    values: wp.array3d(dtype=float),
    closest: wp.array3d(dtype=wp.vec3),
) -> _Eval:
    """hand_distance and scene_distance at x."""
    r = _Eval()
    r.x = x
    g = _nearest_prim(e, x, prim_pos, prim_rot, kind, size)
    rot = prim_rot[e, g]
    q = wp.transpose(rot) * (x - prim_pos[e, g])
    r.h_prim = g
    r.h_dist = _prim_dist(kind[g], size[g], q)
    r.h_normal_prim = _prim_normal(kind[g], size[g], q)
    r.h_normal = rot * r.h_normal_prim
    query = _grid_query(values, closest, s.grid, wp.transpose(s.obj_rot) * (x - s.obj_pos))
    d_floor = x[2] - s.floor_z
    if query.dist <= d_floor:
        r.s_dist = query.dist
        r.s_normal = s.obj_rot * query.normal
        r.s_object = 1
    else:
        r.s_dist = d_floor
        r.s_normal = wp.vec3(0.0, 0.0, 1.0)
        r.s_object = 0
    return r


@wp.kernel
def project_kernel(
    # per env (the order of _split)
    cell: wp.array2d(dtype=wp.int32),
    palm_centre: wp.array(dtype=wp.vec3),
    palm_rot: wp.array(dtype=wp.mat33),
    prim_pos: wp.array2d(dtype=wp.vec3),
    prim_rot: wp.array2d(dtype=wp.mat33),
    obj_pos: wp.array(dtype=wp.vec3),
    obj_rot: wp.array(dtype=wp.mat33),
    floor_z: wp.array(dtype=float),
    origin: wp.array(dtype=wp.vec3),
    spacing: wp.array(dtype=float),
    extent: wp.array(dtype=wp.vec3),
    row0: wp.array(dtype=wp.int32),
    # shared by the batch
    offsets: wp.array(dtype=wp.vec3),
    kind: wp.array(dtype=wp.int32),
    size: wp.array(dtype=wp.vec3),
    values: wp.array3d(dtype=float),
    closest: wp.array3d(dtype=wp.vec3),
    slot: wp.array(dtype=wp.int32),
    palmar: wp.array(dtype=wp.vec3),
    # static
    newton_steps: int,
    cell_size: float,
    # outputs
    x_out: wp.array2d(dtype=wp.vec3),
    h_dist_out: wp.array2d(dtype=float),
    h_toward_out: wp.array2d(dtype=wp.vec3),
    h_slot_out: wp.array2d(dtype=wp.int32),
    h_inner_out: wp.array2d(dtype=float),
    s_dist_out: wp.array2d(dtype=float),
    s_normal_out: wp.array2d(dtype=wp.vec3),
    s_object_out: wp.array2d(dtype=wp.int32),
):
    """sample_ibs's projection of cell `cell[e, m]`: Newton steps on f, each at most a cell long,
    keeping the iterate of smallest |f|; then the distances' fields there."""
    e, m = wp.tid()
    s = _scene(e, obj_pos, obj_rot, floor_z, origin, spacing, extent, row0)
    x0 = palm_centre[e] + palm_rot[e] * offsets[cell[e, m]]
    best = _evaluate(e, x0, prim_pos, prim_rot, kind, size, s, values, closest)
    current = best
    for _k in range(newton_steps):
        grad = current.h_normal - current.s_normal
        g2 = wp.max(wp.dot(grad, grad), 1.0e-2)
        step = -(current.h_dist - current.s_dist) * grad / g2
        step_len = wp.length(step)
        x = current.x + step * wp.min(1.0, cell_size / wp.max(step_len, 1.0e-12))
        current = _evaluate(e, x, prim_pos, prim_rot, kind, size, s, values, closest)
        if wp.abs(current.h_dist - current.s_dist) < wp.abs(best.h_dist - best.s_dist):
            best = current
    x_out[e, m] = best.x
    h_dist_out[e, m] = best.h_dist
    if best.h_dist >= 0.0:
        h_toward_out[e, m] = -best.h_normal
    else:
        h_toward_out[e, m] = best.h_normal
    h_slot_out[e, m] = slot[best.h_prim]
    h_inner_out[e, m] = wp.dot(best.h_normal_prim, palmar[best.h_prim])
    s_dist_out[e, m] = best.s_dist
    s_normal_out[e, m] = best.s_normal
    s_object_out[e, m] = best.s_object


# --- the JAX side: batched calls and the per-env entry points ---------------------------------


@functools.cache
def _kernel_call(kernel, n_out: int):
    return wp.jax_kernel(kernel, num_outputs=n_out)


# The kernels' shared inputs, named for the error below; the projection reads the last two too.
_SHARED = ("the cell table", "the primitive kinds", "the primitive sizes", "the SDF values", "the SDF's nearest points")
_SHARED_PROJECTION = (*_SHARED, "the primitive slots", "the palmar axes")


def _split(prims, hand, scene, cells, offsets, projection: bool):
    """The kernels' array inputs in their order: the per-env arrays (a leading env axis once
    batched), then the arrays every env shares. (Warp's JAX calls take arrays and scalars
    only, so the scene goes in field by field.)"""
    g = scene.sdf
    f32 = lambda x: jnp.asarray(x, jnp.float32)
    i32 = lambda x: jnp.asarray(x, jnp.int32)
    per_env = (
        i32(cells),
        f32(hand.palm_centre),
        f32(hand.palm_rot),
        f32(hand.prim_pos),
        f32(hand.prim_rot),
        f32(scene.obj_pos),
        f32(scene.obj_rot),
        f32(scene.floor_z),
        f32(g.origin),
        f32(g.spacing),
        f32(g.extent_max),
        i32(g.row0),
    )
    shared = (f32(offsets), i32(prims.kind), f32(prims.size), f32(g.values), f32(g.closest))
    if projection:
        shared += (i32(prims.slot), f32(prims.palmar))
    return per_env, shared


def _call(kernel, n_out: int, per_env: tuple, shared: tuple, names: tuple, statics: tuple = ()):
    """One env's kernel outputs (each (M, ...)) from its inputs; under vmap the rule below runs
    the kernel once for the whole batch: the per-env inputs with a leading env axis (broadcast
    where not batched), the shared ones as they are (they must not be batched: the kernels
    read one primitive table and one grid library). Every array is an argument (none closed over)."""
    n_env = len(per_env)

    def run_batch(axis_size, in_batched, *args):
        for name, batched in zip(names, in_batched[n_env:], strict=True):
            if batched:
                raise ValueError(
                    f"IbsConfig(kernels='warp'): {name} differs per env; the Warp kernels read one table "
                    "shared by the batch (use kernels='jax', or an object library's grid)"
                )
        per = [a if b else jnp.broadcast_to(a, (axis_size, *a.shape)) for a, b in zip(args[:n_env], in_batched)]
        out = _kernel_call(kernel, n_out)(*per, *args[n_env:], *statics)
        return tuple(out), (True,) * n_out

    @jax.custom_batching.custom_vmap
    def run(*args):
        out, _ = run_batch(1, [False] * len(args), *args)
        return tuple(o[0] for o in out)

    run.def_vmap(run_batch)
    return run(*per_env, *shared)


def grid_pass(offsets: np.ndarray, prims, hand, scene, cells: jax.Array):
    """f and d_scene (M,) of one env at `cells` (M,) int32, indices into `offsets` (K, 3) palm-frame
    cell positions (an index >= K gives a large value); vmap over envs."""
    per_env, shared = _split(prims, hand, scene, cells, offsets, projection=False)
    return _call(grid_pass_kernel, 2, per_env, shared, _SHARED)


def project(offsets: np.ndarray, newton_steps: int, cell_size: float, prims, hand, scene, cells: jax.Array):
    """sample_ibs's projection of one env's cells (M,) (indices into `offsets`): the points x
    (M, 3) and at x the hand's dist, toward, slot and inner and the scene's dist, normal and
    is_object (each (M, ...)); vmap over envs."""
    per_env, shared = _split(prims, hand, scene, cells, offsets, projection=True)
    statics = (int(newton_steps), float(cell_size))
    return _call(project_kernel, 8, per_env, shared, _SHARED_PROJECTION, statics)
