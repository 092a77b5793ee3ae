"""Distance from points to a hand's collision primitives (spheres, capsules, boxes), in JAX.

The IBS needs, at thousands of points per env, the signed distance to the hand, the direction to
its nearest surface point, which component (palm or finger slot) owns that point, the outward
normal there and whether it faces the grasping side. MJX reports no distance for separated box
pairs (docs/method.md §2.3), so the hand's primitives are evaluated here in closed form.

Two entry points, because the IBS evaluates the distance at every grid cell (~69k a hand pose)
but the other features only at the few thousand points it keeps:

* `hand_sdf`: signed distance and the index of the nearest primitive, a running minimum over
  primitives that XLA fuses into one pass (nothing of size points x primitives is kept);
* `hand_distance`: everything, recomputed for the nearest primitive only.

Frames: points, primitive poses and every returned vector are in one frame (world, usually);
`pose_primitives` reads the poses from MJX data (`geom_xpos`, `geom_xmat`).
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from xhand_mjx.geometry.frames import to_local
from xhand_mjx.hands.errors import HandError

SPHERE, CAPSULE, BOX = 0, 1, 2  # our kind codes (not MuJoCo's)
_KIND_OF_MJ = {
    int(mujoco.mjtGeom.mjGEOM_SPHERE): SPHERE,
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): CAPSULE,
    int(mujoco.mjtGeom.mjGEOM_BOX): BOX,
}
SLOTS = ("palm", "pinky", "ring", "middle", "index", "thumb")  # component slots, hand-agnostic


@flax.struct.dataclass
class HandPrimitives:
    """A hand's collision primitives as fixed-shape arrays (G primitives).

    Attributes:
      kind: (G,) int32, SPHERE / CAPSULE / BOX.
      size: (G, 3) metres: sphere (r, 0, 0); capsule (r, half length along local z, 0); box half
        extents.
      geom_id: (G,) int32, the geom's index in the MuJoCo model (rows of `geom_xpos`).
      slot: (G,) int32 component slot, 0 palm, 1 pinky, 2 ring, 3 middle, 4 index, 5 thumb
        (a hand without a pinky simply has no slot-1 primitive).
      palmar: (G, 3) unit palmar axis of the primitive's link, in the primitive's own frame:
        the side the finger flexes to (the palm normal for the palm).
      kinds: the same kinds as a static tuple of ints (not a pytree leaf), or None. When
        known, `hand_sdf` evaluates only each primitive's own formula; without it every
        primitive pays for both the round and the box formula (measured: the hand distance
        is the largest part of the IBS grid pass).
    """

    kind: jax.Array
    size: jax.Array
    geom_id: jax.Array
    slot: jax.Array
    palmar: jax.Array
    kinds: tuple | None = flax.struct.field(pytree_node=False, default=None)


@flax.struct.dataclass
class HandDistance:
    """Per point (..., P): signed distance `dist` (m, negative inside the hand), `toward` (unit,
    from the point to the nearest hand surface point), `slot` (component of that point), `normal`
    (unit outward surface normal there) and `inner` (normal . the link's palmar axis, in [-1, 1]:
    > 0 where the surface faces the grasping side, docs/method.md §4.4 channel 11)."""

    dist: jax.Array
    toward: jax.Array
    slot: jax.Array
    normal: jax.Array
    inner: jax.Array


def make_hand_primitives(hand) -> HandPrimitives:
    """The collision primitives of a `hands.Hand`, from its model and sidecar."""
    model, side = hand.model, hand.sidecar
    comp_slot = [SLOTS.index(name) for name in side["components"]]
    kinds, sizes, ids, slots, palmar = [], [], [], [], []
    for name, comp in side["geom_component"].items():
        g = model.geom(name).id
        gtype = int(model.geom_type[g])
        if gtype not in _KIND_OF_MJ:
            raise HandError(
                f"hand {hand.name!r}: geom {name!r} is a {mujoco.mjtGeom(gtype).name}; "
                "the IBS needs spheres, capsules and boxes"
            )
        body = model.body(model.geom_bodyid[g]).name
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, model.geom_quat[g])
        axis_body = np.asarray(side["palmar_axis"][body], float)
        kinds.append(_KIND_OF_MJ[gtype])
        sizes.append(model.geom_size[g])
        ids.append(g)
        slots.append(comp_slot[comp])
        palmar.append(rot.reshape(3, 3).T @ (axis_body / np.linalg.norm(axis_body)))
    return HandPrimitives(
        kind=jnp.asarray(kinds, jnp.int32),
        size=jnp.asarray(np.array(sizes), jnp.float32),
        geom_id=jnp.asarray(ids, jnp.int32),
        slot=jnp.asarray(slots, jnp.int32),
        palmar=jnp.asarray(np.array(palmar), jnp.float32),
        kinds=tuple(int(k) for k in kinds),
    )


def pose_primitives(prims: HandPrimitives, geom_xpos: jax.Array, geom_xmat: jax.Array):
    """(G, 3) positions and (G, 3, 3) rotations (columns: primitive axes) from MJX data fields
    `geom_xpos` (ngeom, 3) and `geom_xmat` (ngeom, 3, 3), world frame."""
    return geom_xpos[prims.geom_id], geom_xmat[prims.geom_id].reshape(-1, 3, 3)


def _safe_unit(v: jax.Array, fallback: jax.Array) -> jax.Array:
    n2 = jnp.sum(v * v, axis=-1, keepdims=True)
    ok = n2 > 1e-24
    return jnp.where(ok, v * jax.lax.rsqrt(jnp.where(ok, n2, 1.0)), fallback)


def _local_sdf(kind: jax.Array, size: jax.Array, q: jax.Array, with_grad: bool):
    """Signed distance (and its unit gradient, the outward normal of the nearest surface point)
    of points q (..., 3) in a primitive's frame; kind and size broadcast against q[..., 0]."""
    r, half = size[..., 0], size[..., 1]
    # sphere and capsule: distance to a point / a segment on the local z axis, minus the radius
    z_on_axis = jnp.where(kind == CAPSULE, jnp.clip(q[..., 2], -half, half), 0.0)
    radial = q - jnp.stack([jnp.zeros_like(z_on_axis), jnp.zeros_like(z_on_axis), z_on_axis], axis=-1)
    round_dist = jnp.linalg.norm(radial, axis=-1) - r
    # box: outside, distance to the clamped point; inside, the depth below the nearest face
    over = jnp.abs(q) - size
    out_part = jnp.maximum(over, 0.0)
    deepest = jnp.max(over, axis=-1)
    box_dist = jnp.where(deepest > 0, jnp.linalg.norm(out_part, axis=-1), deepest)
    dist = jnp.where(kind == BOX, box_dist, round_dist)
    if not with_grad:
        return dist
    up = jnp.array([0.0, 0.0, 1.0], q.dtype)
    round_grad = _safe_unit(radial, jnp.broadcast_to(up, radial.shape))
    face = jax.nn.one_hot(jnp.argmax(over, axis=-1), 3, dtype=q.dtype)
    sign = jnp.where(q >= 0, 1.0, -1.0)
    box_grad = jnp.where((deepest > 0)[..., None], _safe_unit(out_part * sign, face * sign), face * sign)
    return dist, jnp.where((kind == BOX)[..., None], box_grad, round_grad)


def _static_local_dist(kind: int, size: jax.Array, q: jax.Array) -> jax.Array:
    """`_local_sdf`'s distance for a kind known at trace time: only that kind's formula."""
    if kind == BOX:
        over = jnp.abs(q) - size
        deepest = jnp.max(over, axis=-1)
        return jnp.where(deepest > 0, jnp.linalg.norm(jnp.maximum(over, 0.0), axis=-1), deepest)
    if kind == CAPSULE:
        z = jnp.clip(q[..., 2], -size[1], size[1])
        return jnp.sqrt(q[..., 0] ** 2 + q[..., 1] ** 2 + (q[..., 2] - z) ** 2) - size[0]
    return jnp.linalg.norm(q, axis=-1) - size[0]  # sphere


def hand_sdf(prims: HandPrimitives, prim_pos: jax.Array, prim_rot: jax.Array, points: jax.Array):
    """Signed distance from points (..., 3) to the union of the hand's primitives.

    Args:
      prims: the hand's primitives (G).
      prim_pos: (G, 3) primitive positions; prim_rot: (G, 3, 3) their rotations (columns: the
        primitive's axes), both in the points' frame (see `pose_primitives`).
      points: (..., 3).

    Returns:
      dist (...) metres, negative inside; nearest (...) int32 index of the nearest primitive.
    """
    # One primitive at a time with a running minimum: a static loop (G is a shape) that XLA
    # fuses into one elementwise pass over the points, keeping nothing of size points x G.
    best_d = jnp.full(points.shape[:-1], jnp.inf, points.dtype)
    best_g = jnp.zeros(points.shape[:-1], jnp.int32)
    for g in range(prims.kind.shape[0]):
        d = primitive_distance(prims, g, prim_pos, prim_rot, points)
        closer = d < best_d
        best_d, best_g = jnp.where(closer, d, best_d), jnp.where(closer, g, best_g)
    return best_d, best_g


def primitive_distance(prims: HandPrimitives, g: int, prim_pos: jax.Array, prim_rot: jax.Array, points: jax.Array):
    """Signed distance (...) from points (..., 3) to primitive `g` alone (hand_sdf's arguments)."""
    q = to_local(points - prim_pos[g], prim_rot[g])  # R^T (p - x)
    if prims.kinds is None:
        return _local_sdf(prims.kind[g], prims.size[g], q, with_grad=False)
    return _static_local_dist(prims.kinds[g], prims.size[g], q)


def hand_distance(prims: HandPrimitives, prim_pos: jax.Array, prim_rot: jax.Array, points: jax.Array) -> HandDistance:
    """`hand_sdf` plus direction, component slot, normal and inner-side value (see HandDistance),
    all in the points' frame."""
    _, g = hand_sdf(prims, prim_pos, prim_rot, points)
    rot = prim_rot[g]  # (..., 3, 3)
    q = jnp.einsum("...j,...jk->...k", points - prim_pos[g], rot)
    dist, grad_local = _local_sdf(prims.kind[g], prims.size[g], q, with_grad=True)
    normal = jnp.einsum("...jk,...k->...j", rot, grad_local)
    # the nearest surface point is p - dist * normal: toward it is -normal outside, +normal inside
    toward = jnp.where((dist >= 0)[..., None], -normal, normal)
    inner = jnp.sum(grad_local * prims.palmar[g], axis=-1)
    return HandDistance(dist=dist, toward=toward, slot=prims.slot[g], normal=normal, inner=inner)
