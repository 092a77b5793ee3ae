"""The parked object library (env.parked_scene, the form MJX's Warp backend takes).

Structure, on any machine: which geoms each env keeps, and that the per-object leaves are what
`env_model` gathers. Physics, where warp-lang is installed (the optional `[warp]` extra; CI has
none, so these tests skip there): env i of the parked scene on Warp's CPU device against object
i's own scene, compiled alone and stepped on Warp too (an independent compiled program whose
object body holds one object), through test_env_scene's settle-kick-push rollout.
"""

import importlib.util

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mujoco import mjx
from test_env_scene import KICK, OBJECTS, SETTLE, rollout, start_data

from xhand_mjx.env.parked_scene import PARKED_MARGIN, build_parked_scene, parked_model
from xhand_mjx.env.scene import OBJECT_BODY, PhysicsConfig, compile_scene, env_model

HAS_WARP = importlib.util.find_spec("warp") is not None
CONTACTS_PER_WORLD = 64  # Warp's contact buffer is shared by all worlds: this many each


def test_parked_geoms_and_fields(all_hands):
    """Env k keeps the hand's, the floor's and object k's geoms at their own margins, every other
    object's at PARKED_MARGIN; its friction and mass are object k's; the per-object leaves are
    exactly the parked fields (put on the JAX backend: no compile)."""
    hand, physics = all_hands["urdf_hand"], PhysicsConfig()
    m_all, owner = parked_model(hand, OBJECTS, physics)
    slots = len(OBJECTS[0].hull_counts)
    assert [int((owner == k).sum()) for k in range(len(OBJECTS))] == [slots] * len(OBJECTS)
    assert np.all(m_all.geom_bodyid[owner >= 0] == m_all.body(OBJECT_BODY).id)
    scene = build_parked_scene(hand, OBJECTS, physics, impl="jax")
    obj_body = m_all.body(OBJECT_BODY).id
    for k, obj in enumerate(OBJECTS):
        mk = env_model(scene.model, scene.per_object, jnp.int32(k))
        margin = np.asarray(mk.geom_margin)
        assert np.all(margin[(owner >= 0) & (owner != k)] == PARKED_MARGIN)
        assert np.all(margin[(owner < 0) | (owner == k)] > PARKED_MARGIN)
        own = compile_scene(hand, obj, physics)
        np.testing.assert_allclose(float(mk.body_mass[obj_body]), own.body_mass[obj_body], rtol=1e-6)
        np.testing.assert_allclose(np.asarray(mk.body_inertia[obj_body]), own.body_inertia[obj_body], rtol=1e-6)
        np.testing.assert_allclose(
            np.asarray(mk.geom_friction)[owner == k], own.geom_friction[own.geom_bodyid == obj_body], rtol=1e-6
        )
    batched = [leaf for leaf, b in zip(jax.tree_util.tree_leaves(scene.model), scene.per_object) if b]
    assert len(batched) == 10 and all(leaf.shape[0] == len(OBJECTS) for leaf in batched)


def _warp_data(m, envs: int):
    return mjx.put_data(m, start_data(m)[0], impl="warp", naconmax=CONTACTS_PER_WORLD * envs, njmax=256)


@pytest.mark.skipif(not HAS_WARP, reason="warp-lang is not installed (the optional [warp] extra)")
def test_parked_envs_follow_their_own_models_on_warp(all_hands):
    """Env i of the parked scene (object i, the others parked) == object i alone in its own scene,
    both on Warp, to 1e-5 m over the rollout; a wrong assignment differs."""
    hand, physics = all_hands["urdf_hand"], PhysicsConfig()
    scene = build_parked_scene(hand, OBJECTS, physics)
    n = len(OBJECTS)
    ids = jnp.arange(n)
    d0 = _warp_data(scene.mj_model, n)
    obj_adr = scene.mj_model.joint("object_free").qposadr[0]
    heights = [start_data(compile_scene(hand, o, physics))[0].qpos[obj_adr : obj_adr + 7] for o in OBJECTS]
    batch = jax.vmap(lambda _: d0)(ids)
    batch = batch.replace(qpos=batch.qpos.at[:, obj_adr : obj_adr + 7].set(jnp.asarray(np.stack(heights))))
    step = jax.vmap(mjx.step, in_axes=(scene.model_axes, 0))
    traj = jax.jit(lambda m, d, k: rollout(step, env_model(m, scene.per_object, ids), d, k))(scene.model, batch, KICK)
    traj = np.asarray(traj)[..., :3]  # (T, envs, 3)
    own = []
    for obj in OBJECTS:
        m_i = compile_scene(hand, obj, physics)
        run = jax.jit(lambda m, d, k: rollout(mjx.step, m, d, k))
        own.append(np.asarray(run(mjx.put_model(m_i, impl="warp"), _warp_data(m_i, 1), KICK))[..., :3])
    for i in range(n):
        dev = np.max(np.abs(traj[:, i] - own[i]))
        moved = np.linalg.norm(own[i][-1, :2] - own[i][SETTLE - 1, :2])
        print(f"{OBJECTS[i].name}: max |parked - own| {dev:.2e} m on Warp; the push moved it {moved * 1e3:.1f} mm")
        assert dev < 1e-5
        assert moved > 2e-3
    assert np.max(np.abs(own[1] - own[2])) > 1e-3
