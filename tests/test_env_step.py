"""Stepping the batched env (env.core): no re-trace, faults stay in their env, seeds replay.

The small env of test_env_lift (tests/small_env.py: the test-written URDF hand, a 2 cm cube and a
box, no decomposition), called as test_env_lift calls it: its init and step are the same
programs, compiled once for both files."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import small_env as shared
from small_env import CFG, E

from xhand_mjx.env.actions import ACTION_DIM, STOP


@pytest.fixture(scope="module")
def env(small_env):
    return small_env


@pytest.fixture(scope="module")
def stepper(env):
    start = shared.init(env)
    init = lambda lib, key, obj: start(lib, key, obj, [0.3, 0.8, 1.2], [0.0, 1.0, 2.0], joint_noise=False)
    return init, shared.step(env), jax.jit(env.reset_where)


def actions(k):
    return (
        jax.random.uniform(jax.random.PRNGKey(100 + k), (E, ACTION_DIM), minval=-1.0, maxval=1.0).at[:, STOP].set(-1.0)
    )


def rollout(stepper, env, seed, steps=3):
    init, step, _ = stepper
    state, obs = init(env.library, jax.random.PRNGKey(seed), jnp.array([0, 1, 0]))
    out = []
    for k in range(steps):
        state, obs, rewards, _flags = step(env.library, state, actions(k))
        out.append((np.asarray(state.data.qpos), np.asarray(obs.ibs.features), np.asarray(rewards["reach"])))
    return state, obs, out


def test_step_shapes_and_no_retrace(stepper, env):
    # programs of the env's jitted step (private jax API); test_env_lift's tests on this worker
    # may have compiled it already, in the same form
    programs = env.jit_step._cache_size()
    state, obs, out = rollout(stepper, env, 0)
    assert obs.ibs.features.shape == (E, CFG.ibs.n_points, 18) and obs.keypoints.shape == (E, 12, 3)
    assert np.all(np.isfinite(out[-1][0]))
    assert int(state.steps[0]) == 3
    rollout(stepper, env, 1)
    assert env.jit_step._cache_size() - programs <= 1  # at most one trace for 6 steps of two rollouts


def test_same_seed_same_rollout(stepper, env):
    a, b = rollout(stepper, env, 7)[2], rollout(stepper, env, 7)[2]
    for x, y in zip(a, b):
        for u, v in zip(x, y):
            np.testing.assert_array_equal(u, v)
    c = rollout(stepper, env, 8)[2]
    assert not np.array_equal(a[-1][1], c[-1][1])  # another seed: other IBS samples


def test_a_nan_env_is_flagged_reset_and_leaves_the_others_bit_identical(stepper, env):
    init, step, reset_where = stepper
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
    none = jax.device_put(jnp.zeros(3, bool), jax.devices()[0])  # committed, as the flags above: no recompile
    kept, kept_obs = reset_where(env.library, clean, clean_obs, none, jax.random.PRNGKey(9))
    for a, b in zip(jax.tree.leaves((clean, clean_obs)), jax.tree.leaves((kept, kept_obs)), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_a_reset_with_a_capacity_resets_the_first_and_leaves_the_rest_for_later(stepper, env):
    init, step, _ = stepper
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
