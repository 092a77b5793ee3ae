"""Stepping the batched env (env.core): no re-trace, faults stay in their env, seeds replay.

The small test-written URDF hand keeps the compile short; the objects are those of
test_env_core (a box and a cylinder, no decomposition)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_env_core import objects  # noqa: F401  (the fixture)

from xhand_mjx.env.actions import ACTION_DIM, STOP
from xhand_mjx.env.core import GraspEnv
from xhand_mjx.env.state import EnvConfig
from xhand_mjx.geometry.ibs import IbsConfig

CFG = EnvConfig(ibs=IbsConfig(n_points=256, max_cells=1024))
E = 3


@pytest.fixture(scope="module")
def env(all_hands, objects):  # noqa: F811
    return GraspEnv(all_hands["urdf_hand"], objects, CFG)


@pytest.fixture(scope="module")
def stepper(env):
    traces = []

    def step(lib, state, action):
        traces.append(1)
        return env.step(lib, state, action)

    init = jax.jit(
        lambda lib, key, obj: env.init(lib, key, obj, jnp.array([0.3, 0.8, 1.2]), jnp.array([0.0, 1.0, 2.0]))
    )
    return init, jax.jit(step), jax.jit(env.reset_where), traces


def actions(k):
    return (
        jax.random.uniform(jax.random.PRNGKey(100 + k), (E, ACTION_DIM), minval=-1.0, maxval=1.0).at[:, STOP].set(-1.0)
    )


def rollout(stepper, env, seed, steps=3):
    init, step, _, _ = stepper
    state, obs = init(env.library, jax.random.PRNGKey(seed), jnp.array([0, 1, 0]))
    out = []
    for k in range(steps):
        state, obs, rewards, _flags = step(env.library, state, actions(k))
        out.append((np.asarray(state.data.qpos), np.asarray(obs.ibs.features), np.asarray(rewards["reach"])))
    return state, obs, out


def test_step_shapes_and_no_retrace(stepper, env):
    state, obs, out = rollout(stepper, env, 0)
    assert obs.ibs.features.shape == (E, 256, 18) and obs.keypoints.shape == (E, 12, 3)
    assert np.all(np.isfinite(out[-1][0]))
    assert int(state.steps[0]) == 3
    rollout(stepper, env, 1)
    assert len(stepper[3]) == 1  # one trace for 6 steps of two rollouts


def test_same_seed_same_rollout(stepper, env):
    a, b = rollout(stepper, env, 7)[2], rollout(stepper, env, 7)[2]
    for x, y in zip(a, b):
        for u, v in zip(x, y):
            np.testing.assert_array_equal(u, v)
    c = rollout(stepper, env, 8)[2]
    assert not np.array_equal(a[-1][1], c[-1][1])  # another seed: other IBS samples


def test_a_nan_env_is_flagged_reset_and_leaves_the_others_bit_identical(stepper, env):
    init, step, reset_where, _ = stepper
    state, _obs = init(env.library, jax.random.PRNGKey(3), jnp.array([0, 1, 0]))
    clean, clean_obs, _, clean_flags = step(env.library, state, actions(0))
    broken = state.replace(data=state.data.replace(qpos=state.data.qpos.at[1, 0].set(jnp.nan)))
    faulty, faulty_obs, _, flags = step(env.library, broken, actions(0))
    np.testing.assert_array_equal(np.asarray(flags["unstable"]), [False, True, False])
    assert not bool(jnp.any(clean_flags["unstable"]))
    fixed, fixed_obs = reset_where(env.library, faulty, faulty_obs, flags["unstable"], jax.random.PRNGKey(9))
    assert bool(jnp.all(jnp.isfinite(fixed.data.qpos)))
    assert int(fixed.steps[1]) == 0 and int(fixed.steps[0]) == 1
    for a, b in zip(jax.tree.leaves(clean), jax.tree.leaves(fixed)):
        np.testing.assert_array_equal(np.asarray(a)[[0, 2]], np.asarray(b)[[0, 2]])
    for a, b in zip(jax.tree.leaves(clean_obs), jax.tree.leaves(fixed_obs)):
        np.testing.assert_array_equal(np.asarray(a)[[0, 2]], np.asarray(b)[[0, 2]])
    # no env masked: the reset is skipped and every env is left as it was, bit for bit
    kept, kept_obs = reset_where(env.library, clean, clean_obs, jnp.zeros(3, bool), jax.random.PRNGKey(9))
    for a, b in zip(jax.tree.leaves((clean, clean_obs)), jax.tree.leaves((kept, kept_obs)), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_a_reset_with_a_capacity_resets_the_first_and_leaves_the_rest_for_later(stepper, env):
    init, step, _, _ = stepper
    state, obs = init(env.library, jax.random.PRNGKey(4), jnp.array([0, 1, 0]))
    state, obs, _, _ = step(env.library, state, actions(0))
    reset = jax.jit(env.reset_where, static_argnames="capacity")
    fixed, fixed_obs = reset(env.library, state, obs, jnp.array([False, True, True]), jax.random.PRNGKey(9), capacity=1)
    np.testing.assert_array_equal(np.asarray(fixed.steps), [1, 0, 1])  # env 1 restarted, env 2 waits
    assert int(fixed.obj[1]) == 1  # with its own object
    for a, b in zip(jax.tree.leaves((state, obs)), jax.tree.leaves((fixed, fixed_obs)), strict=True):
        np.testing.assert_array_equal(np.asarray(a)[[0, 2]], np.asarray(b)[[0, 2]])
    assert not np.array_equal(np.asarray(state.data.qpos[1]), np.asarray(fixed.data.qpos[1]))


def test_reset_in_chunks_equals_reset_at_once(env, monkeypatch):
    """Large batches reset in chunks (reset.RESET_CHUNK, for memory); the states are the same."""
    from xhand_mjx.env import reset

    obj, lat, lon = jnp.array([0, 1, 0, 1]), jnp.array([0.3, 0.8, 1.2, 0.5]), jnp.array([0.0, 1.0, 2.0, -1.0])
    whole = jax.jit(lambda lib, key: env.reset(lib, key, obj, lat, lon))(env.library, jax.random.PRNGKey(4))
    monkeypatch.setattr(reset, "RESET_CHUNK", 2)
    chunked = jax.jit(lambda lib, key: env.reset(lib, key, obj, lat, lon))(env.library, jax.random.PRNGKey(4))
    for a, b in zip(jax.tree.leaves(whole), jax.tree.leaves(chunked)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=1e-6)
