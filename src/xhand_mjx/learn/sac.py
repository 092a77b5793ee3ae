"""Soft actor-critic with a vector reward and a multi-head critic, pure functions (docs/method.md §10.1).

The reward of a transition is a vector: the grasp reward R_g, bootstrapped, and per-component
reaching rewards R_c^i, immediate (they say how good this step's motion of component i was).
The critic has a head per term; with E critics (twin by default) and ã' ~ pi(.|s'):

  L_Q = sum_e mean_batch[ (Q_g^e(s,a) - y_g)^2 + sum_i (Q_c^{e,i}(s,a) - k R_c^i)^2 ]
  y_g = k R_g + gamma^m (1 - d) [ min_e Q_g'^e(s', ã') - alpha log pi(ã'|s') ]
  L_pi = mean_batch[ alpha log pi(ã|s) - (min_e Q_g^e(s,ã) + sum_i min_e Q_c^{e,i}(s,ã)) ]
  L_alpha = mean_batch[ -log alpha (log pi(ã|s) + H_target) ],  H_target = -entropy_scale x dims

Q' are the Polyak-averaged target critics (tau per update). k is `reward_scale` (1: the
rewards as the env gives them): one scalar for R_g and every R_c, so the paper's ratios between
them stay, and the critic's outputs are k times the unscaled ones (the actor's gradient scales
with them, so k trades against alpha as in any SAC). m is the row's `horizon`: a row of an
n-step return (learn.train) holds in R_g the discounted sum of m grasp rewards and in s' the
state m steps after s; rows without a horizon are one-step (m = 1). R_c stays the row's own
step's (the reaching heads are not bootstrapped, so n-step returns do not touch them).

With `bc_weight` > 0 (not the paper's: it had days, we have minutes) the actor loss also pulls
the policy's mean action toward the scripted expert's on the batch's expert rows, scaled by the
critic's own magnitude as in TD3+BC (Fujimoto & Gu 2021), so the weight means the same whatever
the reward scale:

  L_pi += bc_weight x mean_batch|Q(s,ã)| x sum_expert rows ||tanh(mean(s)) - a||^2 / n_expert

It is a mean over the batch's expert rows, so it does not fade as agent rows grow in the mix
(only a batch without expert rows drops it); lower bc_weight to lean on the critic more.
Rows that carry a `label` (the expert's action at s, whoever acted: DAgger's relabelling, Ross
et al. 2011) are all imitation rows, with the label as the target: the policy then learns the
expert's answer on the states it visits itself, not only on the expert's own.
With the Q-filter on (`q_filter`, a traced knob of `update`; Nair et al. 2018, "Overcoming
exploration in reinforcement learning with demonstrations") a row imitates only where the critic
rates the expert's action above the policy's own: min_e sum_heads Q(s, a) > the same of Q(s, ã),
both behind a stop-gradient, so that a teacher's move the critic has learned to be worse (a
grasp it fails with) stops pulling the policy there. The term is then the mean over the kept
rows times their share of the demo rows, so that it fades as the critic parts from the teacher
rather than pulling the few rows left as hard as all of them.
With `bc_balanced` = i, entry i's error is class-balanced: the expert rows where a_i > 0 weigh
n_expert / (2 n_positive) and the others n_expert / (2 n_negative) (a class absent from the batch
leaves the other at 1/2). For the stop value: the expert stops in about one reaching row of 100
(a_s = +1, else -1), and plain squared error is then best served by never stopping
(experiments/results/imitation_probe_cpu.md). The networks enter as functions, so
the same update serves the cross-hand networks (learn.networks) and the small probe of the tests:

  actor(params, obs) -> (mean, log_std, mask)     pre-tanh Gaussian over the action; mask (B, D)
                                                 says which entries exist (absent fingers' not)
  critic(params, obs, action) -> (E, B, 1 + C)    Q_g then Q_c^1..C

Where the networks share the critic's point encoder (learn.networks, point_sharing; the
functions from networks.sac_networks), two more enter, and actor and critic take the features:

  encode(critic params, obs) -> features           the shared encoder's output for obs
  actor(params, obs, features), critic(params, obs, action, features)
  tie(actor params, critic params) -> actor params  the actor's copy of the encoder set to the critic's

Each observation batch is then encoded once per update: s by the critic's encoder before its
step, with gradient (the critic loss trains it), s' by the target critic's encoder. The critic
loss reads the features of s; the actor loss reads them too (for the actor, where it shares
them, and for the updated critic's Q(s, ã)) through a stop-gradient, so that the actor loss
trains none of the encoder. The target's features of s' serve both the target critic and the
actor's next action ã': where the actor shares the encoder, ã' is then drawn from the policy
with the target encoder's features in place of the critic's (a Polyak average of them), which
saves the second pass over s'. After the step `tie` copies the critic's encoder into the
actor's parameters, so that the actor acting alone computes what the update's actor computed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import optax

from xhand_mjx.learn.networks import sample_action


@dataclasses.dataclass(frozen=True)
class SacConfig:
    gamma: float = 0.99
    tau: float = 0.005  # Polyak rate of the target critics per update
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    alpha_lr: float = 3e-4  # Adam on log alpha (the predecessor used SGD at 3e-5, docs/method.md §10.2)
    init_alpha: float = 0.02  # the predecessor's
    entropy_scale: float = 1.0  # target entropy = -entropy_scale x the action entries that exist
    max_grad_norm: float = 10.0
    bc_weight: float = 0.0  # the expert-imitation term of the actor loss (module docstring); 0: off
    bc_balanced: int | None = None  # an action entry (the stop) whose imitation error is class-balanced
    # k: multiplies R_g and R_c in the critic's loss (module docstring). The entropy term is not
    # scaled: to keep its weight against the rewards as at k = 1, scale init_alpha by k too
    # (alpha's tuning moves log alpha by about alpha_lr per update, so the start matters in short runs)
    reward_scale: float = 1.0


@flax.struct.dataclass
class Batch:
    obs: Any
    action: jax.Array  # (B, D) in [-1, 1]
    reward_g: jax.Array  # (B,)
    reward_c: jax.Array  # (B, C)
    done: jax.Array  # (B,) 1.0 where s' is terminal (no bootstrap)
    next_obs: Any
    # (B,) float: steps from s to s', the rewards summed in reward_g (n-step rows); None: 1.
    # One-step runs store none, so their replay rows and checkpoints keep their layout.
    horizon: jax.Array | None = None
    # (B, D) the scripted expert's action at s, whoever acted (expert labels, learn.train's
    # TrainConfig.expert_labels): the imitation term's target on every row; None: none stored
    label: jax.Array | None = None


@flax.struct.dataclass
class SacState:
    actor: Any
    critic: Any
    target: Any  # target critic parameters
    log_alpha: jax.Array
    actor_opt: Any
    critic_opt: Any
    alpha_opt: Any
    updates: jax.Array  # () int32


@dataclasses.dataclass(frozen=True)
class Sac:
    """The update of one SAC step, given the two network functions (module docstring)."""

    actor: Callable
    critic: Callable
    config: SacConfig = SacConfig()
    encode: Callable | None = None  # the shared point encoder (module docstring); None: none shared
    tie: Callable | None = None  # copies the critic's encoder into the actor's parameters

    def optimizers(self):
        c = self.config
        clip = optax.clip_by_global_norm(c.max_grad_norm)
        return (
            optax.chain(clip, optax.adam(c.actor_lr)),
            optax.chain(clip, optax.adam(c.critic_lr)),
            optax.adam(c.alpha_lr),
        )

    def init(self, actor_params, critic_params) -> SacState:
        a_opt, c_opt, al_opt = self.optimizers()
        log_alpha = jnp.log(jnp.asarray(self.config.init_alpha, jnp.float32))
        if self.tie is not None:  # the actor acts with the critic's encoder from the start
            actor_params = self.tie(actor_params, critic_params)
        return SacState(
            actor=actor_params,
            critic=critic_params,
            target=critic_params,
            log_alpha=log_alpha,
            actor_opt=a_opt.init(actor_params),
            critic_opt=c_opt.init(critic_params),
            alpha_opt=al_opt.init(log_alpha),
            updates=jnp.zeros((), jnp.int32),
        )

    def _actor(self, params, obs, features):
        return self.actor(params, obs) if features is None else self.actor(params, obs, features)

    def _critic(self, params, obs, action, features):
        return self.critic(params, obs, action) if features is None else self.critic(params, obs, action, features)

    def policy_sample(self, actor_params, obs, key, features=None):
        mean, log_std, mask = self._actor(actor_params, obs, features)
        action, logp = sample_action(mean, log_std, mask, key)
        return action, logp, mask

    def policy_explore(self, actor_params, obs, key, std_scale=1.0):
        """The acting sample of training, (B, D): tanh(mean + std_scale std noise) on the present
        entries. std_scale 1 is policy_sample's action (the same noise for the same key), 0 the
        greedy action; a traced () float (learn.train's Recipe.explore_std)."""
        mean, log_std, mask = self._actor(actor_params, obs, None)
        u = mean + std_scale * jnp.exp(log_std) * jax.random.normal(key, mean.shape)
        return jnp.where(mask, jnp.tanh(u), 0.0)

    def critic_targets(self, state: SacState, batch: Batch, key, next_features=None) -> jax.Array:
        """y_g (B,): the bootstrapped target of the grasp head. `next_features`: the target
        encoder's features of s' (a shared encoder), read by the actor and the target critic."""
        c = self.config
        next_action, next_logp, _ = self.policy_sample(state.actor, batch.next_obs, key, next_features)
        q_next = jnp.min(self._critic(state.target, batch.next_obs, next_action, next_features)[..., 0], axis=0)
        alpha = jnp.exp(state.log_alpha)
        discount = c.gamma if batch.horizon is None else c.gamma**batch.horizon
        return c.reward_scale * batch.reward_g + discount * (1.0 - batch.done) * (q_next - alpha * next_logp)

    def critic_loss(self, critic_params, batch: Batch, y_g: jax.Array):
        """L_Q and, beside the metrics, the shared encoder's features of s (None if none), for
        the actor loss to reuse."""
        features = None if self.encode is None else self.encode(critic_params, batch.obs)
        q = self._critic(critic_params, batch.obs, batch.action, features)  # (E, B, 1 + C)
        grasp = jnp.mean((q[..., 0] - y_g) ** 2, axis=-1)  # (E,)
        reach = jnp.mean(jnp.sum((q[..., 1:] - self.config.reward_scale * batch.reward_c) ** 2, axis=-1), axis=-1)
        return jnp.sum(grasp + reach), ({"q_g": jnp.mean(q[..., 0]), "critic_loss": jnp.sum(grasp + reach)}, features)

    def actor_loss(
        self,
        actor_params,
        critic_params,
        log_alpha,
        obs,
        key,
        demo=None,
        demo_action=None,
        features=None,
        bc_weight=None,
        q_filter=None,
    ):
        """L_pi. `features`: the shared encoder's features of obs, read by actor and critic
        behind a stop-gradient (the actor loss trains no encoder parameter). `bc_weight`: a
        traced imitation weight in place of the config's (`update`). `q_filter` (a traced ()
        bool): imitate only the rows whose expert action the critic rates above ã (module
        docstring); None: every demo row."""
        if features is not None:
            features = jax.lax.stop_gradient(features)
        mean, log_std, mask = self._actor(actor_params, obs, features)
        action, logp = sample_action(mean, log_std, mask, key)
        q_value = lambda a: jnp.sum(jnp.min(self._critic(critic_params, obs, a, features), axis=0), axis=-1)
        q = q_value(action)  # min per head, summed
        alpha = jnp.exp(log_alpha)
        loss = jnp.mean(alpha * logp - q)
        imitation = jnp.zeros(())
        kept = jnp.ones(())
        if demo is not None and (bc_weight is not None or self.config.bc_weight > 0):
            if q_filter is not None:  # the rows where the expert's action beats the policy's, by the critic
                # (a branch: with the filter off the critic's extra pass is not run; bools carry no gradient)
                better = jax.lax.cond(
                    q_filter,
                    lambda: q_value(demo_action) > jax.lax.stop_gradient(q),
                    lambda: jnp.ones(q.shape, bool),
                )
                filtered = demo * better
                kept = jnp.sum(filtered) / jnp.maximum(jnp.sum(demo), 1.0)
                demo = filtered
            sq = jnp.where(mask, jnp.tanh(mean) - demo_action, 0.0) ** 2  # (B, D)
            n_demo = jnp.maximum(jnp.sum(demo), 1.0)
            err = jnp.sum(sq, axis=-1)  # (B,)
            if self.config.bc_balanced is not None:  # the entry's rows > 0 weigh as much as the others
                i = self.config.bc_balanced
                positive = demo_action[:, i] > 0
                n_pos = jnp.sum(demo * positive)
                weight = jnp.where(
                    positive, n_demo / (2 * jnp.maximum(n_pos, 1.0)), n_demo / (2 * jnp.maximum(n_demo - n_pos, 1.0))
                )
                err = err + (weight - 1.0) * sq[:, i]
            imitation = jnp.sum(demo * err) / n_demo * kept  # (with the Q-filter: fades with the kept share)
            scale = jax.lax.stop_gradient(jnp.mean(jnp.abs(q)))
            weight = self.config.bc_weight if bc_weight is None else bc_weight
            loss = loss + weight * scale * imitation
        return loss, (logp, mask, imitation, kept)

    def update(
        self,
        state: SacState,
        batch: Batch,
        key,
        demo=None,
        bc_weight=None,
        label_all=None,
        entropy_scale=None,
        q_filter=None,
    ) -> tuple[SacState, dict]:
        """One gradient update of critic, actor and temperature, then the target critics.
        `demo` (B,) float: 1 on the batch's scripted-expert rows (the imitation term's, when
        bc_weight > 0). A batch with labels imitates them on every row (module docstring).
        `bc_weight` (a traced () float) and `label_all` (a traced () bool: whether a labelled
        batch imitates its labels on every row, or only its expert rows' actions) and
        `entropy_scale` (a traced () float) replace the config's weight, the labels' rule and
        the entropy target's scale where given, and `q_filter` (a traced () bool) turns the
        imitation's Q-filter on (module docstring): knobs of one compiled program, so that
        runs that differ only in them share it (learn.train's `Recipe`)."""
        c = self.config
        demo_action = batch.action
        if batch.label is not None:
            if label_all is None:
                demo, demo_action = jnp.ones_like(batch.reward_g), batch.label
            else:
                label_all = jnp.asarray(label_all)
                demo = jnp.where(label_all, 1.0, jnp.zeros_like(batch.reward_g) if demo is None else demo)
                demo_action = jnp.where(label_all, batch.label, batch.action)
        a_opt, c_opt, al_opt = self.optimizers()
        k_target, k_actor = jax.random.split(key)
        next_features = None if self.encode is None else self.encode(state.target, batch.next_obs)
        y_g = jax.lax.stop_gradient(self.critic_targets(state, batch, k_target, next_features))
        (_, (info, features)), grads = jax.value_and_grad(self.critic_loss, has_aux=True)(state.critic, batch, y_g)
        upd, critic_opt = c_opt.update(grads, state.critic_opt, state.critic)
        critic = optax.apply_updates(state.critic, upd)
        (a_loss, (logp, mask, imitation, kept)), grads = jax.value_and_grad(self.actor_loss, has_aux=True)(
            state.actor, critic, state.log_alpha, batch.obs, k_actor, demo, demo_action, features, bc_weight, q_filter
        )
        upd, actor_opt = a_opt.update(grads, state.actor_opt, state.actor)
        actor = optax.apply_updates(state.actor, upd)
        if self.tie is not None:
            actor = self.tie(actor, critic)
        scale = c.entropy_scale if entropy_scale is None else entropy_scale
        target_entropy = -scale * jnp.sum(mask, axis=-1)
        slack = jax.lax.stop_gradient(logp + target_entropy)
        a_grad = jax.grad(lambda la: -jnp.mean(la * slack))(state.log_alpha)
        upd, alpha_opt = al_opt.update(a_grad, state.alpha_opt, state.log_alpha)
        log_alpha = optax.apply_updates(state.log_alpha, upd)
        target = jax.tree.map(lambda t, p: (1.0 - c.tau) * t + c.tau * p, state.target, critic)
        info = info | {
            "actor_loss": a_loss,
            "alpha": jnp.exp(log_alpha),
            "entropy": -jnp.mean(logp),
            "imitation": imitation,
        }
        if q_filter is not None:
            info["imitation_kept"] = kept  # the demo rows' share that the Q-filter kept (1 where it is off)
        return SacState(
            actor=actor,
            critic=critic,
            target=target,
            log_alpha=log_alpha,
            actor_opt=actor_opt,
            critic_opt=critic_opt,
            alpha_opt=alpha_opt,
            updates=state.updates + 1,
        ), info
