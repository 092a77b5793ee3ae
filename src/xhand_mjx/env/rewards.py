"""Rewards and termination as pure functions of the IBS counts (docs/method.md §5.2-5.4).

Everything here is elementwise over envs (any leading shape) and returns dicts of named terms,
so a training log can show every term and a test can check each one by hand.

Components are the six slots of `geometry.hand_distance.SLOTS` (palm, pinky .. thumb); a hand
without some finger simply never counts points for it (its m_i = c_i = 0), and `present` masks
such slots out of the reaching reward's sum where one is taken.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """The paper's constants (docs/method.md §5; ECCV values, the supplement's)."""

    success_weight: float = 180.0  # omega_s
    q1_weight: float = 1200.0  # omega_q (Q1 in the dm-based metric, geometry.q1 "fast")
    step_penalty: float = -3.0  # r_f, every non-terminal step
    stop_weight: float = -0.25  # w_p, times a_s on non-terminal steps
    close_points: int = 3  # delta_d count: component i is close when m_i >= 3
    collision_points: int = 3  # delta_n: component i collides when c_i > 3
    collision_reward: float = -20.0
    reach_scale: float = 0.25  # lambda
    reach_cap: float = 10.0  # eta
    reach_min: int = 3  # delta_m
    min_close_components: int = 2
    max_steps: int = 200


def close_components(near_object: jax.Array, cfg: RewardConfig) -> jax.Array:
    """(..., 6) bool: component i is close to the object (m_i >= close_points)."""
    return near_object >= cfg.close_points


def termination(near_object: jax.Array, stop: jax.Array, u: jax.Array, cfg: RewardConfig) -> dict:
    """The stop decision of docs/method.md §5.2: at least `min_close_components` components close AND
    u < a_s (u ~ U[0, 1) drawn by the caller), so a_s <= 0 never stops.

    Args:
      near_object: (..., 6) int m_i per component.
      stop: (...) the policy's stop value a_s in [-1, 1].
      u: (...) uniform samples in [0, 1).
    Returns:
      dict of (...) bools: "close_enough", "stop_drawn", "terminate".
    """
    n_close = jnp.sum(close_components(near_object, cfg), axis=-1)
    close_enough = n_close >= cfg.min_close_components
    stop_drawn = u < stop
    return {"close_enough": close_enough, "stop_drawn": stop_drawn, "terminate": close_enough & stop_drawn}


def reaching_reward(near_object: jax.Array, penetrating: jax.Array, cfg: RewardConfig) -> dict:
    """R_c^i per component (docs/method.md §5.4), an immediate target, never bootstrapped.

    R_c^i = -20 when c_i > collision_points; else 0.25 min(10, m_i) when m_i >= 3; else 0.
    Returns dict: "reach" (..., 6) float, "collision" (..., 6) bool.
    """
    m = near_object.astype(jnp.float32)
    collision = penetrating > cfg.collision_points
    reach = jnp.where(near_object >= cfg.reach_min, cfg.reach_scale * jnp.minimum(cfg.reach_cap, m), 0.0)
    return {"reach": jnp.where(collision, cfg.collision_reward, reach), "collision": collision}


def step_grasp_reward(stop: jax.Array, cfg: RewardConfig) -> jax.Array:
    """R_g on a non-terminal step: r_f + w_p a_s (the policy pays for asking to stop early)."""
    return cfg.step_penalty + cfg.stop_weight * stop


def terminal_grasp_reward(success: jax.Array, q1: jax.Array, cfg: RewardConfig) -> dict:
    """R_g of the terminal transition, once the lift test has run: omega_s S + omega_q Q1.
    Returns dict: "grasp" (...) float and its two parts."""
    s_part = cfg.success_weight * success.astype(jnp.float32)
    q_part = cfg.q1_weight * q1
    return {"grasp": s_part + q_part, "success_part": s_part, "q1_part": q_part}


def time_limit(step_count: jax.Array, cfg: RewardConfig) -> jax.Array:
    """(...) bool: the episode has used its `max_steps` decision steps (a truncation: the value
    of the last state is still bootstrapped by the learner)."""
    return step_count >= cfg.max_steps
