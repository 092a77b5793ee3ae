"""The train step's settings (`TrainConfig`), the knobs of them it takes as traced values
(`Recipe`) and the pytree it carries from step to step (`TrainState`: the networks' state, the
replay rings and every hand's `HandRun`).
"""

from __future__ import annotations

import dataclasses

import flax.struct
import jax
import jax.numpy as jnp

from xhand_mjx.env.core import EnvState, Obs
from xhand_mjx.env.expert import ExpertConfig
from xhand_mjx.learn import replay
from xhand_mjx.learn.adapter import AdapterConfig
from xhand_mjx.learn.networks import STOP, NetConfig
from xhand_mjx.learn.rows import OpenRows
from xhand_mjx.learn.sac import Batch, SacConfig, SacState


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    envs: int = 256  # env batch per hand
    batch: int = 256  # rows per gradient update
    updates: int = 1  # K gradient updates per env step
    buffer: int = 100_000  # agent rows (all hands together)
    expert_buffer: int = 50_000  # rows of the scripted expert (docs/method.md §10.3: 50k)
    expert_fraction: float = -1.0  # < 0: n_expert / (n_expert + n_agent) (docs/method.md §10.3); else fixed
    adapters: tuple[str, ...] = ()  # hands that use the learned adapter (the others: IK)
    adapter_pretrain: int = 2000  # updates of each learned adapter on random targets before step 0
    reset_capacity: int = 32  # envs per hand reset in a step at most (the others wait a step)
    expert: ExpertConfig | None = None  # the warm-up's scripted expert; None: each hand's (expert_for)
    net: NetConfig = NetConfig()
    sac: SacConfig = SacConfig(bc_balanced=STOP)  # (bc_weight 0: no imitation, the paper's SAC)
    adapter: AdapterConfig = AdapterConfig()
    n_step: int = 1  # rows of n-step returns of the grasp reward (transition_rows); 1: one-step rows
    # guided starts (jump-start RL, Uchendu et al. 2023): after the warm-up the scripted expert
    # still drives the first k decision steps of every episode, the policy the rest; k falls
    # linearly from guide_steps at env step 0 to 0 at guide_anneal (0: k stays guide_steps).
    # The rows go to the agent ring like the policy's. 0: off (the policy acts from the start).
    guide_steps: int = 0
    guide_anneal: int = 0
    # the expert ring keeps only episodes that lifted: each row is tagged with its episode, and
    # when an expert episode ends without a lift (a failed lift test, the step limit, an unstable
    # state) its rows leave the draw (learn.replay's tagged ring). False: every expert row stays.
    expert_successes_only: bool = False
    # expert labels (DAgger, Ross et al. 2011): every stored row also holds the scripted
    # expert's action at its s, whoever acted, and the actor's imitation term (sac.bc_weight)
    # pulls toward it on every row, the policy's own states included (learn.sac)
    expert_labels: bool = False
    # with expert_labels: True, the imitation term's target is the label on every row (DAgger);
    # False, the labels are stored but the term stays on the expert rows' own actions (plain
    # imitation), so that such a run compiles the same program as a DAgger run (Recipe)
    imitate_labels: bool = True
    # beyond the paper: added to the terminal R_g of an episode whose lift test succeeded (so
    # omega_s + this for S = 1). The paper's 180 S + 1200 Q1 pays a stop at Q1 0.13 that drops
    # the object (156) almost as much as a success, and the policy learns to stop early
    # (experiments/results/gpu_dagger_sub5_nvidia_h200.md). 0: the paper's reward. Traced (Recipe).
    success_bonus: float = 0.0
    # beyond the paper: the imitation term's weight (sac.bc_weight) falls linearly from its value at
    # env step 0 to 0 at env step bc_anneal, the warm-up included, so that the critic takes over
    # from the expert (0: the weight stays). Traced (Recipe).
    bc_anneal: int = 0
    # beyond the paper: the imitation term's Q-filter (Nair et al. 2018; learn.sac): a row is imitated
    # only where the critic rates the expert's action (the label, or the expert row's own) above the
    # policy's sample, so that a teacher's move the critic has learned to be worse stops pulling the
    # policy. Traced (Recipe).
    imitation_q_filter: bool = False
    # the Q-filter applies from this env step on (the warm-up included), so that the critic has
    # learned from the rewards before it judges the teacher (a fresh critic's ratings are noise, and
    # the filter would then drop about half of the imitation at random); 0: from the start. Traced (Recipe).
    imitation_q_filter_from: int = 0
    # beyond the paper: the acting policy's noise in training, a multiplier on its std (1: SAC's
    # own sample; 0: its greedy action, tanh of the mean). The critic and actor losses still
    # sample at the policy's own std. Traced (Recipe).
    explore_std: float = 1.0
    # the envs and replay rings in this many equal shards, which the devices split among them
    # (learn.sharding): a run's numbers depend on its shards, not on its devices. 1: one ring.
    shards: int = 1


def annealed(env_steps: jax.Array, horizon) -> jax.Array:
    """() float32: the share left of a quantity that falls linearly from 1 at env step 0 to 0 at
    `horizon` (an int or a traced value); a horizon of 0 keeps it at 1."""
    left = jnp.clip(1.0 - env_steps.astype(jnp.float32) / jnp.maximum(horizon, 1), 0.0, 1.0)
    return jnp.where(jnp.asarray(horizon) > 0, left, 1.0)


@flax.struct.dataclass
class Recipe:
    """The learning recipe's knobs that enter the train step as traced values, not constants:
    runs that differ only in them run one compiled program (JAX's persistent compilation cache
    then serves every run after the first). From a TrainConfig with `Recipe.of`."""

    bc_weight: jax.Array  # () float32: sac.bc_weight
    bc_anneal: jax.Array  # () float32: TrainConfig.bc_anneal
    expert_fraction: jax.Array  # () float32: TrainConfig.expert_fraction (< 0: the buffers' ratio)
    label_all: jax.Array  # () bool: TrainConfig.imitate_labels (read where labels are stored)
    success_bonus: jax.Array  # () float32: TrainConfig.success_bonus
    explore_std: jax.Array  # () float32: TrainConfig.explore_std
    entropy_scale: jax.Array  # () float32: sac.entropy_scale
    q_filter: jax.Array  # () bool: TrainConfig.imitation_q_filter
    q_filter_from: jax.Array  # () int32: TrainConfig.imitation_q_filter_from

    def q_filter_at(self, env_steps: jax.Array) -> jax.Array:
        """() bool: whether the Q-filter applies at that env step (TrainConfig.imitation_q_filter_from)."""
        return self.q_filter & (env_steps >= self.q_filter_from)

    def imitation_weight(self, env_steps: jax.Array) -> jax.Array:
        """() float32: bc_weight at that env step, annealed to 0 at bc_anneal (TrainConfig.bc_anneal)."""
        return self.bc_weight * annealed(env_steps, self.bc_anneal)

    @classmethod
    def of(cls, config: TrainConfig) -> Recipe:
        return cls(
            bc_weight=jnp.asarray(config.sac.bc_weight, jnp.float32),
            bc_anneal=jnp.asarray(config.bc_anneal, jnp.float32),
            expert_fraction=jnp.asarray(config.expert_fraction, jnp.float32),
            label_all=jnp.asarray(config.imitate_labels, jnp.bool_),
            success_bonus=jnp.asarray(config.success_bonus, jnp.float32),
            explore_std=jnp.asarray(config.explore_std, jnp.float32),
            entropy_scale=jnp.asarray(config.sac.entropy_scale, jnp.float32),
            q_filter=jnp.asarray(config.imitation_q_filter, jnp.bool_),
            q_filter_from=jnp.asarray(config.imitation_q_filter_from, jnp.int32),
        )


@flax.struct.dataclass
class HandRun:
    """One hand's envs between steps, and the stop transitions waiting for their lift tests."""

    env: EnvState
    obs: Obs
    pending: Batch  # per env: the stop's (s, a, R_c) (valid while its lift test runs)
    adapter: dict  # learned adapter params ({} for the IK adapter)
    adapter_opt: dict
    episodes: jax.Array  # () int32 finished episodes (lift test ended, truncated or unstable)
    successes: jax.Array  # () int32 of them lifted
    unstable: jax.Array  # () int32 of them reset as unstable
    # the rows before the newest whose n-step sums are open; None with n_step 1 (none are: the
    # state then has the one-step layout, and its checkpoints restore as before)
    open_rows: OpenRows | None = None
    # (E,) int32 each env's current episode, unique over hands and episodes: the expert ring's
    # tags (TrainConfig.expert_successes_only; None without it)
    episode_id: jax.Array | None = None


@flax.struct.dataclass
class TrainState:
    sac: SacState
    agent: replay.Replay
    expert: replay.Replay
    hands: tuple  # HandRun per configured hand, in Trainer.hand_names order
    key: jax.Array
    env_steps: jax.Array  # () int32 decision steps per hand so far


def distinct_leaves(tree):
    """`tree` with every array whose buffer appears in it a second time replaced by a copy, so
    that a donated state holds each buffer once (a buffer donated twice is an error). A state
    built outside the step shares buffers: a target critic that starts as the critic, an actor
    tied to the critic's encoder, or one zero put on the device as several counters (device_put
    gives each leaf its own Array object over the one buffer). The step's outputs never do."""
    seen: set[int] = set()

    def once(x):
        if not isinstance(x, jax.Array):
            return x
        buffer = x.addressable_shards[0].data.unsafe_buffer_pointer()  # (over several devices: the first's)
        if buffer in seen:
            return jnp.copy(x)
        seen.add(buffer)
        return x

    return jax.tree.map(once, tree)
