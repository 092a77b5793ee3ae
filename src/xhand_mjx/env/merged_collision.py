"""One collision function per hand-geom type for all of the object's hull slots, not one per slot.

MJX (impl="jax") groups a model's geom pairs by collision function, and a convex mesh gets a
group of its own per mesh (`collision_driver._geom_groups`: the group's key holds the mesh id,
since the convex functions are traced for static mesh sizes). A scene with H hull slots (env.scene)
therefore traces and compiles H copies of each hand-geom-type x mesh function (the floor, the
capsules, the boxes), and the compile grows with the slots.

Here the slots' convex data share one size (env.scene pads them so), so the H groups of one geom
type become one group: MJX's own collision function, vmapped over the slots, each slot with its
convex data and its geom's pose, traced and compiled once. The contacts and their parameters are
the same as MJX's; only their order differs (slot after slot inside one group), so the constraint
rows come in another order.

Only models that ask for it change: a scene built with `PhysicsConfig.merge_slots` carries the
numeric `xhand_merge_slots` (its hull slot count) and names its slots' meshes and geoms
`hull{h}` / `object_hull{h}`, and its slots' convex data must share one size (env.scene's object
library pads them so; one object's own `mjx.put_model` does not, and is grouped as MJX does, which
makes it the reference of the tests); every other model is grouped exactly as MJX does. `install()`
wraps MJX's private `collision_driver._geom_groups` and the mesh entries of its
`_COLLISION_FUNC`; tests/test_env_merged_collision.py compares a merged scene's contacts with the
unmerged one's, and tests/test_env_scene.py steps the merged library against each object's own
(unmerged) model and C MuJoCo, so a MuJoCo upgrade that changes these breaks those tests.
"""

from __future__ import annotations

import dataclasses
import importlib

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from xhand_mjx.mjx_import import mjx  # noqa: F401  (mujoco.mjx first, its warp lines quieted)

_driver = importlib.import_module("mujoco.mjx._src.collision_driver")
_support = importlib.import_module("mujoco.mjx._src.support")

NUMERIC = "xhand_merge_slots"
_MESH = int(mujoco.mjtGeom.mjGEOM_MESH)


def _slots(m) -> tuple | None:
    """((mesh id, geom id) per hull slot) of a model that asks for merged slots, else None."""
    if _support.name2id(m, mujoco.mjtObj.mjOBJ_NUMERIC, NUMERIC) < 0:
        return None
    n = _driver._numeric(m, NUMERIC)
    slots = tuple(
        (
            _support.name2id(m, mujoco.mjtObj.mjOBJ_MESH, f"hull{h}"),
            _support.name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"object_hull{h}"),
        )
        for h in range(n)
    )
    if n < 2 or any(i < 0 for pair in slots for i in pair):
        return None
    return slots


def merge_groups(groups: dict, slots: tuple) -> dict:
    """MJX's groups with the hull slots' groups of each (geom type, other data id, condim) merged
    into one whose pairs run slot after slot, when every slot meets the same other geoms in the
    same order (a scene's hand and floor do); otherwise the groups as they were."""
    slot_of_mesh = {mesh: s for s, (mesh, _) in enumerate(slots)}
    out, per_slot = {}, {}
    for key, pairs in groups.items():
        mesh = int(key.data_ids[1])
        if int(key.types[1]) != _MESH or int(key.types[0]) == _MESH or mesh not in slot_of_mesh:
            out[key] = pairs
            continue
        merged = dataclasses.replace(key, data_ids=(key.data_ids[0], slots))
        out.setdefault(merged, None)  # keeps the first slot's place in the order
        per_slot.setdefault(merged, {})[slot_of_mesh[mesh]] = (key, pairs)
    for merged, by_slot in per_slot.items():
        others = [[(g1, ip) for g1, _, ip in by_slot[s][1]] for s in sorted(by_slot)]
        if len(by_slot) == len(slots) and all(o == others[0] for o in others):
            out[merged] = [pair for s in range(len(slots)) for pair in by_slot[s][1]]
        else:  # not one pattern: MJX's own groups, in place of the merged one
            del out[merged]
            out.update(dict(by_slot.values()))
    return out


def _one_size(m, slots) -> bool:
    """Whether the slots' convex data share one size (always, for a C model: its contact counts,
    all MJX reads of it, are the same merged or not)."""
    convex = getattr(getattr(m, "_impl", None), "mesh_convex", None)
    if convex is None:
        return True
    shapes = {tuple(np.shape(x) for x in jax.tree.leaves(convex[mesh])) for mesh, _ in slots}
    return len(shapes) == 1


def _geom_groups(m):
    groups = _ORIGINAL["groups"](m)
    slots = _slots(m)
    if slots is None or _driver._numeric(m, "max_geom_pairs") > -1 or not _one_size(m, slots):
        return groups  # (the pair cap culls per group, so it would see other pairs merged)
    return merge_groups(groups, slots)


def _merged(func):
    """MJX's collision function `func` (for one mesh) over a merged group: vmapped over the slots,
    each slot's convex data in the first slot's place, and its geom's pose and size in the first
    slot's geom's rows."""

    def collide(m, d, key, geom):
        slots = key.data_ids[1]
        if not isinstance(slots, tuple):
            return func(m, d, key, geom)
        (mesh0, geom0), n = slots[0], len(slots)
        convex = m._impl.mesh_convex
        stacked = jax.tree.map(lambda *x: jnp.stack(x), *[convex[mesh] for mesh, _ in slots])
        ids = np.array([g for _, g in slots])
        # per slot: the first slot's geom rows hold this slot's geom's pose and size
        xpos = jnp.stack([d.geom_xpos] * n).at[:, geom0].set(d.geom_xpos[ids])
        xmat = jnp.stack([d.geom_xmat] * n).at[:, geom0].set(d.geom_xmat[ids])
        size = jnp.stack([jnp.asarray(m.geom_size)] * n).at[:, geom0].set(jnp.asarray(m.geom_size)[ids])
        one_key = dataclasses.replace(key, data_ids=(key.data_ids[0], mesh0))
        first = geom.reshape(n, -1, 2)[0]  # every slot's pairs are the first slot's, geom0 for its geom

        def one(mesh_data, xpos_s, xmat_s, size_s):
            meshes = tuple(mesh_data if i == mesh0 else c for i, c in enumerate(convex))
            m_s = m.tree_replace({"_impl.mesh_convex": meshes, "geom_size": size_s})
            return func(m_s, d.replace(geom_xpos=xpos_s, geom_xmat=xmat_s), one_key, first)

        out = jax.vmap(one)(stacked, xpos, xmat, size)
        return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), out)

    collide.ncon = func.ncon
    return collide


_ORIGINAL: dict = {}


def install() -> None:
    """Wraps MJX's grouping and its mesh collision functions (once per process; idempotent)."""
    if _ORIGINAL:
        return
    _ORIGINAL["groups"] = _driver._geom_groups
    _driver._geom_groups = _geom_groups
    for types, func in list(_driver._COLLISION_FUNC.items()):
        if int(types[1]) == _MESH and int(types[0]) != _MESH:
            _driver._COLLISION_FUNC[types] = _merged(func)
