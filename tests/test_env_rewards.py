"""Rewards and termination (env.rewards) against values computed by hand from docs/method.md §5."""

import jax
import jax.numpy as jnp
import numpy as np

from xhand_mjx.env.rewards import (
    RewardConfig,
    reaching_reward,
    step_grasp_reward,
    terminal_grasp_reward,
    termination,
    time_limit,
)

CFG = RewardConfig()


def test_reaching_reward_by_hand():
    # slots: palm, pinky, ring, middle, index, thumb
    m = jnp.array([[0, 2, 3, 7, 25, 4]])
    c = jnp.array([[0, 0, 0, 0, 4, 3]])
    out = reaching_reward(m, c, CFG)
    # 2 < 3 -> 0; 3 -> 0.75; 7 -> 1.75; 25 with c = 4 > 3 -> -20; 4 with c = 3 (not > 3) -> 1.0
    np.testing.assert_allclose(out["reach"], [[0.0, 0.0, 0.75, 1.75, -20.0, 1.0]])
    np.testing.assert_array_equal(out["collision"], [[False, False, False, False, True, False]])
    capped = reaching_reward(jnp.array([40]), jnp.array([0]), CFG)["reach"]
    np.testing.assert_allclose(capped, [2.5])  # 0.25 * min(10, 40)


def test_termination_needs_two_close_components_and_a_drawn_stop():
    two_close = jnp.array([0, 3, 0, 5, 0, 0])
    one_close = jnp.array([0, 0, 0, 50, 0, 0])
    assert bool(termination(two_close, jnp.float32(0.9), jnp.float32(0.5), CFG)["terminate"])
    assert not bool(termination(two_close, jnp.float32(0.4), jnp.float32(0.5), CFG)["terminate"])  # u >= a_s
    assert not bool(termination(one_close, jnp.float32(1.0), jnp.float32(0.0), CFG)["terminate"])
    # the paper's "m_i >= 3" (the predecessor used > 3): 3 counts as close
    assert bool(termination(jnp.array([3, 3, 0, 0, 0, 0]), jnp.float32(1.0), jnp.float32(0.0), CFG)["terminate"])


def test_nonpositive_stop_never_terminates():
    u = jax.random.uniform(jax.random.PRNGKey(0), (10000,))
    all_close = jnp.full((10000, 6), 10)
    for a_s in (0.0, -0.3, -1.0):
        out = termination(all_close, jnp.full(10000, a_s), u, CFG)
        assert not bool(jnp.any(out["terminate"]))
    rate = float(jnp.mean(termination(all_close, jnp.full(10000, 0.5), u, CFG)["terminate"]))
    assert abs(rate - 0.5) < 0.02  # P(u < a_s) = a_s


def test_grasp_rewards_by_hand():
    np.testing.assert_allclose(step_grasp_reward(jnp.array([-1.0, 0.0, 0.8]), CFG), [-2.75, -3.0, -3.2])
    out = terminal_grasp_reward(jnp.array([True, False]), jnp.array([0.05, 0.01]), CFG)
    np.testing.assert_allclose(out["grasp"], [180.0 + 60.0, 12.0], rtol=1e-6)


def test_time_limit_flags():
    np.testing.assert_array_equal(time_limit(jnp.array([0, 199, 200, 250]), CFG), [False, False, True, True])
