"""The trained policy as env.evaluate reads it: greedy (tanh of the mean), acting through the
env's IK adapter or a hand's learned adapter, fresh from a trainer or from a run's saved policy.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from xhand_mjx.env.actions import KEYPOINTS
from xhand_mjx.env.core import GraspEnv
from xhand_mjx.learn.adapter import HandKinematics, init_adapter, make_adapter
from xhand_mjx.learn.networks import NetConfig, Policy, actor_head, tokens_from_obs

if TYPE_CHECKING:
    from xhand_mjx.learn.checkpoint import PolicyBundle


def keypoint_displacements(action: jax.Array, env: GraspEnv) -> jax.Array:
    """(E, 5, 2, 3) m: the keypoint moves an action asks (its KEYPOINTS entries, pinky .. thumb;
    middle, tip), what a learned adapter reads."""
    return action[:, KEYPOINTS].reshape(-1, 5, 2, 3) * env.config.actions.keypoint


def greedy_policy(net: NetConfig, env: GraspEnv, adapter=None):
    """The trained policy as env.evaluate reads it: `policy(params, obs, key)` acting with the
    tanh of its mean (no exploration). params: {"actor": ...} and, with a learned `adapter`
    (learn.adapter.Adapter), {"adapter": ...}, whose joint changes replace the env's IK adapter.
    Stage 3, zero-shot on a new hand, is this policy with adapter=None on that hand's env."""
    actor = actor_head(Policy(net))

    def act(params, obs, key):
        del key  # greedy
        mean, _, mask = actor(params["actor"], tokens_from_obs(obs))
        action = jnp.where(mask, jnp.tanh(mean), 0.0)
        if adapter is None:
            return action
        return action, adapter.apply(params["adapter"], obs.joints, obs.keypoints, keypoint_displacements(action, env))

    return act


def trained_policy(saved: PolicyBundle, name: str, env: GraspEnv, adapter: str = "auto"):
    """(policy, params) for env.evaluate.evaluate from a run's saved policy (learn.checkpoint.
    load_policy), acting on hand `name` through `env`. adapter: "learned" (the run's learned
    adapter of this hand), "ik" (the env's IK adapter: zero-shot on a hand the run never saw),
    or "auto" (learned when the run has one, else IK)."""
    from xhand_mjx.learn import checkpoint  # (orbax's import waits for a caller that needs it)

    if adapter not in ("auto", "learned", "ik"):
        raise ValueError(f"adapter must be auto, learned or ik, got {adapter!r}")
    if adapter == "learned" and name not in saved.adapters:
        raise checkpoint.CheckpointError(
            f"{saved.folder} has no learned adapter for {name} (it has: {', '.join(sorted(saved.adapters)) or 'none'})"
        )
    if adapter == "ik" or name not in saved.adapters:
        return greedy_policy(saved.net, env), {"actor": saved.actor}
    learned = make_adapter(HandKinematics(env.hand), saved.adapter_config)
    want = jax.eval_shape(lambda: init_adapter(learned, jax.random.PRNGKey(0)))
    if checkpoint.param_shapes(saved.adapters[name]) != checkpoint.param_shapes(want):
        raise checkpoint.CheckpointError(
            f"the learned adapter of {name} in {saved.folder} does not fit this hand "
            f"({env.hand.name}: {learned.nu} actuators)"
        )
    return greedy_policy(saved.net, env, learned), {"actor": saved.actor, "adapter": saved.adapters[name]}
