"""The env on MJX's Warp backend (PhysicsConfig.impl="warp") against the same env on the JAX backend.

Needs warp-lang (the optional `[warp]` extra) and runs on Warp's CPU device; CI installs no Warp,
so these tests skip there (Warp's kernels compile for minutes on a fresh machine). The reference is
the small env of test_env_lift and test_env_step (conftest's `small_env`, the JAX backend): the
same hand, objects, start poses and actions, stepped by the other backend's independent physics.
"""

import importlib.util

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import small_env as shared
from small_env import E
from test_env_lift import index_tip_on_cube

from xhand_mjx.env import lift
from xhand_mjx.env import reset as resetting
from xhand_mjx.env.actions import ACTION_DIM
from xhand_mjx.env.evaluate import evaluate
from xhand_mjx.env.expert import expert_policy
from xhand_mjx.env.scene import PhysicsConfig

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("warp") is None, reason="warp-lang is not installed (the optional [warp] extra)"
)


@pytest.fixture(scope="module")
def warp_env(all_hands):
    return shared.make_env(all_hands["urdf_hand"], PhysicsConfig(impl="warp"))


def _run(env, steps: int, phase=None, radius=None):
    """init at three poses on the box (on the sphere of `radius` about it: None, the default
    start radius), then `steps` decision steps of zero actions (the hand holds its pose; with
    `phase` every env starts in that lift-test phase)."""
    step = shared.step(env)
    lat, lon = jnp.array([0.3, 0.8, 0.0]), jnp.array([0.0, 1.5, 3.0])
    extra = () if radius is None else (jnp.full(E, radius, jnp.float32),)
    state, _ = env.jit_init(
        env.library, jax.random.PRNGKey(0), jnp.ones(E, jnp.int32), lat, lon, *extra, joint_noise=False
    )
    if phase is not None:
        state = state.replace(phase=jnp.full(E, phase, jnp.int32))
    out, flags = [state], None
    for _ in range(steps):
        state, _, _, flags = step(env.library, state, jnp.zeros((E, ACTION_DIM)))
        out.append(state)
    return out, flags


def test_warp_start_states_equal_the_jax_backends(small_env, warp_env):
    """The start states (positions, frames, the clearance raise) are the same computation on both
    backends: to float32 round-off."""
    (jax_start,), _ = _run(small_env, 0)
    (warp_start,), _ = _run(warp_env, 0)
    for field in ("qpos", "mocap_pos", "xpos", "xquat", "site_xpos", "cdof"):
        np.testing.assert_allclose(
            np.asarray(getattr(warp_start.data, field)), np.asarray(getattr(jax_start.data, field)), atol=1e-5
        )
    m = small_env.scene.mj_model  # the hand's and the floor's geoms have the same ids in both scenes
    # subtree centres of mass where there is mass (for a massless body Warp gives 0, JAX its position)
    massive = m.body_subtreemass > 0
    np.testing.assert_allclose(
        np.asarray(warp_start.data.subtree_com)[:, massive],
        np.asarray(jax_start.data.subtree_com)[:, massive],
        atol=1e-5,
    )
    scene_geoms = m.geom_bodyid != m.body("object").id
    np.testing.assert_allclose(
        np.asarray(warp_start.data.geom_xpos)[:, : m.ngeom][:, scene_geoms],
        np.asarray(jax_start.data.geom_xpos)[:, scene_geoms],
        atol=1e-5,
    )
    np.testing.assert_array_equal(np.asarray(warp_start.raised), np.asarray(jax_start.raised))


def _steps(env, state, steps: int):
    step, out = shared.step(env), [state]
    for _ in range(steps):
        state, _, _, flags = step(env.library, state, jnp.zeros((E, ACTION_DIM)))
        out.append(state)
    assert not np.asarray(flags["unstable"]).any()
    return out


def _close_enough(jax_run, warp_run, env):
    """The hand's joints and the object's position agree to 0.02 rad / 2 mm at every step."""
    obj = slice(env.obj_qadr, env.obj_qadr + 3)
    for a, b in zip(jax_run, warp_run):
        qa, qb = np.asarray(a.data.qpos), np.asarray(b.data.qpos)
        np.testing.assert_allclose(qb[:, obj], qa[:, obj], atol=2e-3)
        np.testing.assert_allclose(qb[:, env.act_qadr], qa[:, env.act_qadr], atol=0.02)


def test_warp_steps_follow_the_jax_backend(small_env, warp_env):
    """Three decision steps holding still from the same start: the two backends agree (hand
    joints 0.02 rad, object 2 mm)."""
    (jax_start,), _ = _run(small_env, 0)
    (warp_start,), _ = _run(warp_env, 0)
    _close_enough(_steps(small_env, jax_start, 3), _steps(warp_env, warp_start, 3), small_env)


def test_warp_reset_with_a_capacity_restarts_as_the_jax_backend(small_env, warp_env):
    """reset_where with a capacity under the batch (training's reset_capacity): the fresh envs come
    from a physics call of fewer envs, whose Warp contact buffer is shorter than the batch's. Env 1
    restarts at the JAX backend's start (the same key), env 2 waits, envs 0 and 2 keep their
    physics, and the merged batch steps on."""
    mask, restarted = jnp.array([False, True, True]), {}
    for name, env in (("jax", small_env), ("warp", warp_env)):
        (start,), _ = _run(env, 0)
        state, obs, _, _ = shared.step(env)(env.library, start, jnp.zeros((E, ACTION_DIM)))
        reset = jax.jit(env.reset_where, static_argnames="capacity")
        new, _ = reset(env.library, state, obs, mask, jax.random.PRNGKey(9), capacity=1)
        np.testing.assert_array_equal(np.asarray(new.steps), [1, 0, 1])
        for field in ("qpos", "qvel", "mocap_pos", "ctrl"):
            kept, before = np.asarray(getattr(new.data, field)), np.asarray(getattr(state.data, field))
            np.testing.assert_array_equal(kept[[0, 2]], before[[0, 2]])
        restarted[name] = np.asarray(new.data.qpos[1])
        _steps(env, new, 1)
    np.testing.assert_allclose(restarted["warp"], restarted["jax"], atol=1e-5)


def test_warp_contact_stops_the_touching_finger(small_env, warp_env):
    """test_env_lift's CLOSE scene (the index tip pressed 1 mm into the cube's top) in envs 0 and 2,
    the hand 5 cm higher in env 1, both backends' data made from the same positions: the same joints
    stop, none in env 1 (Warp's shared contact buffer read per env: each env its own contacts),
    and the runs agree."""
    data = index_tip_on_cube(small_env)
    hand_z = small_env.hand_qadr + 2
    qpos, mocap_pos = data.qpos.at[1, hand_z].add(0.05), data.mocap_pos.at[1, :, 2].add(0.05)
    obj = jnp.zeros(E, jnp.int32)
    runs = []
    for env in (small_env, warp_env):
        (start,), _ = _run(env, 0)
        d = resetting.start_data(env, env.library, obj, qpos, data.ctrl, mocap_pos, data.mocap_quat)
        state = start.replace(
            data=d,
            phase=jnp.full(E, lift.CLOSE, jnp.int32),
            obj=obj,
            obj_start=d.qpos[:, env.obj_qadr : env.obj_qadr + 3],
        )
        runs.append(_steps(env, state, 1))
    stopped = np.asarray(runs[0][-1].stopped)
    print("stopped:", stopped.astype(int).tolist())
    assert stopped[[0, 2]].any(axis=1).all() and not stopped[1].any()  # the scene: envs 0 and 2 touch
    np.testing.assert_array_equal(np.asarray(runs[1][-1].stopped), stopped)
    _close_enough(runs[0], runs[1], small_env)


def test_warp_evaluation_runs_every_episode_to_its_end(small_env, warp_env):
    """The scripted expert through `evaluate` on both objects x three poses on Warp (6 envs, the
    small env's 4-step limit): every episode ends, none unstable; the outcomes are printed beside
    the JAX backend's."""
    kwargs = {
        "objects": ["cube2", "box"],
        "latitude": np.radians([45.0, 89.1, 0.0]),
        "longitude": np.radians([0.0, 90.0, 180.0]),
    }
    for name, env in (("jax", small_env), ("warp", warp_env)):
        r = evaluate(env, expert_policy(), None, jax.random.PRNGKey(0), **kwargs)
        print(name, "success", r.success.astype(int).tolist(), "stopped", r.stopped.astype(int).tolist())
    assert np.all(r.stopped | r.truncated | r.unstable) and not r.unstable.any()
