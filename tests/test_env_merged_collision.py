"""The hull slots collided by one function per geom type (env.merged_collision) against MJX's own
grouping of one function per slot.

Independent reference: the same scene built with `PhysicsConfig(merge_slots=False)`, which MJX
groups itself. The hand (the small test-written URDF hand) is pushed into the object so that its
geoms and the floor touch several hull slots; the contacts found must be the same set, in
another order. tests/test_env_scene.py steps the merged object library against each object's
own (unmerged) model, and C MuJoCo.
"""

import dataclasses

import jax
import mujoco
import numpy as np
import pytest
from mujoco import mjx
from mujoco.mjx._src import collision_driver
from mujoco.mjx._src.collision_types import FunctionKey

from xhand_mjx.env.merged_collision import merge_groups
from xhand_mjx.env.scene import ObjectBody, PhysicsConfig, build_scene, env_model
from xhand_mjx.objects.decompose import pad_hulls

SLOTS = 3


def box(hx, hy, hz, centre=(0.0, 0.0, 0.0)):
    return np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) + centre


# an L of three boxes of different sizes (each slot its own convex data), and one box + fillers
L_SHAPE = [box(0.04, 0.015, 0.01), box(0.01, 0.015, 0.03, (0.03, 0.0, 0.04)), box(0.012, 0.02, 0.012, (-0.03, 0, 0.02))]


def body(name, hulls, inertia):
    h = pad_hulls(hulls, SLOTS, 16, np.zeros(3))
    return ObjectBody(name, h.vertices, h.counts, h.valid, 0.1, 1.0, np.diag(inertia))


OBJECTS = [body("l", L_SHAPE, [2e-5, 4e-5, 4e-5]), body("box", L_SHAPE[:1], [1e-5, 2e-5, 2e-5])]


def groups(model):
    return collision_driver._geom_groups(model)


def test_merge_groups_joins_the_slots_of_one_geom_type_in_slot_order():
    """Pure grouping: two slots (mesh ids 5, 6 on geoms 20, 21) meeting the same capsules are one
    group, slot 0's pairs first; a pattern that differs between the slots is left as MJX had it."""
    slots = ((5, 20), (6, 21))
    cap = FunctionKey((3, 7), (-1, 5), 3), FunctionKey((3, 7), (-1, 6), 3)
    plane = FunctionKey((0, 7), (-1, 5), 3), FunctionKey((0, 7), (-1, 6), 3)
    other = FunctionKey((3, 3), (-1, -1), 3)
    mjx_groups = {
        cap[0]: [(1, 20, -1), (2, 20, -1)],
        other: [(1, 2, -1)],
        cap[1]: [(1, 21, -1), (2, 21, -1)],
        plane[0]: [(0, 20, -1)],
        plane[1]: [(0, 21, -1)],
    }
    out = merge_groups(mjx_groups, slots)
    merged_cap = dataclasses.replace(cap[0], data_ids=(-1, slots))
    assert list(out) == [merged_cap, other, dataclasses.replace(plane[0], data_ids=(-1, slots))]
    assert out[merged_cap] == [(1, 20, -1), (2, 20, -1), (1, 21, -1), (2, 21, -1)]
    uneven = {**mjx_groups, cap[1]: [(1, 21, -1)]}  # slot 1 meets one capsule only
    out = merge_groups(uneven, slots)
    assert out[cap[0]] == mjx_groups[cap[0]] and out[cap[1]] == [(1, 21, -1)] and merged_cap not in out


@pytest.fixture(scope="module")
def scenes(all_hands):
    hand = all_hands["urdf_hand"]
    return {merge: build_scene(hand, OBJECTS, PhysicsConfig(merge_slots=merge)) for merge in (True, False)}


def one_env(scene):
    """Object 0's model as an env steps it (env.scene.env_model: the library gathered)."""
    return env_model(scene.model, scene.per_object, 0)


def test_the_library_merges_its_slots_and_the_unmerged_scene_does_not(scenes):
    merged = [k for k in groups(one_env(scenes[True])) if isinstance(k.data_ids[1], tuple)]
    assert merged and all(len(k.data_ids[1]) == SLOTS for k in merged)
    assert not [k for k in groups(one_env(scenes[False])) if isinstance(k.data_ids[1], tuple)]
    # the same pairs in all, and the same contact rows (MJX sizes the constraints by them)
    count = {m: sum(len(v) for v in groups(one_env(scenes[m])).values()) for m in scenes}
    assert count[True] == count[False]
    condim = {m: len(collision_driver.make_condim(scenes[m].mj_model)) for m in scenes}
    assert condim[True] == condim[False]


def test_merged_slots_find_the_same_contacts(scenes):
    """The object (the L, object 0 of the library) placed with each hull slot's centre on each
    hand geom's centre in turn (and once sunk 5 mm into the floor), so that every slot cuts into
    the palm, the fingers and the floor: the penetrating contacts of the merged model equal the
    unmerged one's placement by placement, as a set (geom pair, distance, position, normal)."""
    m_c = scenes[True].mj_model
    d = mujoco.MjData(m_c)
    mujoco.mj_forward(m_c, d)
    obj = m_c.body("object").id
    adr = m_c.joint("object_free").qposadr[0]
    hand_geoms = np.flatnonzero((m_c.geom_bodyid != obj) & (m_c.geom_type != mujoco.mjtGeom.mjGEOM_PLANE))
    o = OBJECTS[0]
    centres = [o.hull_vertices[k, : o.hull_counts[k]].mean(0) for k in range(SLOTS)]
    starts = [d.geom_xpos[g] - c for g in hand_geoms for c in centres] + [d.qpos[adr : adr + 3] - [0, 0, 0.005]]
    qpos = np.repeat(d.qpos[None], len(starts), 0)
    qpos[:, adr : adr + 3] = starts
    found = {}
    for merge, scene in scenes.items():
        data = mjx.put_data(scene.mj_model, d, impl="jax")

        def contacts(m, q, data=data):
            return mjx.collision(m, mjx.kinematics(m, data.replace(qpos=q)))._impl.contact

        c = jax.jit(jax.vmap(contacts, in_axes=(None, 0)))(one_env(scene), qpos)
        dist, pos, normal, pair = (np.asarray(x) for x in (c.dist, c.pos, c.frame[..., 0, :], c.geom))
        found[merge] = []
        for i in range(len(starts)):
            live = dist[i] < 0
            rows = np.c_[pair[i][live], dist[i][live], pos[i][live], normal[i][live]]
            found[merge].append(rows[np.lexsort(np.round(rows, 5).T[::-1])])
    slots = np.flatnonzero(m_c.geom_bodyid == obj)
    hit = {int(g) for rows in found[True] for g in rows[:, :2].ravel()}
    assert set(slots) <= hit and len(hit - set(slots)) >= 3  # every slot, the floor and hand geoms
    for merged, own in zip(found[True], found[False]):
        np.testing.assert_array_equal(merged[:, :2], own[:, :2])
        np.testing.assert_allclose(merged[:, 2:], own[:, 2:], atol=1e-6)
