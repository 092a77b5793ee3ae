"""One jitted train step for every hand: act, step the envs, store, update (issue 6).

A `Trainer` holds, per configured hand, its env (env.core.GraspEnv) and, when that hand uses
the learned adapter, its kinematics (learn.adapter). Everything that changes lives in one
pytree, `TrainState`, so a step is a pure function `state -> state, metrics` that jit compiles
once:

    for each hand (a static Python loop: each hand has its own MJX model):
        tokens = the hand's observations as network input (learn.networks.tokens_from_obs)
        action = policy sample (or, while warming up, the scripted expert env.expert)
        dj = the hand's learned adapter (or None: the env's IK adapter)
        env step -> rewards and flags; rows (s, a, R_g, R_c, done, s') into the replay:
          - a reaching step that did not stop: R_g = -3 - 0.25 a_s, R_c its reaching reward;
          - a stop: held per env until its lift test ends, then stored with R_g = 180 S +
            1200 Q1 and done = 1 (the delayed terminal transition, docs/method.md §7.1);
          - a truncation (step limit): stored with done = 0 (the last state is bootstrapped);
          - an unstable env: nothing; it is reset like every env whose episode ended;
          - with `n_step` n > 1, rows of n-step returns instead (`transition_rows`).
    K updates of the shared policy and critic (learn.sac) on batches that mix expert and agent
    rows, with the expert's share n_expert / (n_expert + n_agent) (docs/method.md §10.3) or a fixed
    `expert_fraction`; and K updates of each learned adapter on this step's (j, p, dp) of its
    reaching envs (in the warm-up too; each learned adapter is first pretrained on random
    targets, `adapter_pretrain`).

`fit` runs the steps in a run folder (checkpoints, log.jsonl) and, every `validate_every` env
steps, `validate`: the greedy policy's success on a fixed validation grid, apart from training.

Replay rows hold observations as network input (Tokens, float32): with N = 1024 IBS points a row
is about 115 kB (s and s'), so 100k rows are 11.5 GB, which fits an 80 GB card.
"""

from __future__ import annotations

import dataclasses

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np
import optax

from xhand_mjx.env import poses
from xhand_mjx.env.core import ACTION_DIM, EnvState, GraspEnv, Obs
from xhand_mjx.env.expert import ExpertConfig, expert_for, scripted_expert
from xhand_mjx.env.lift import DONE
from xhand_mjx.learn import replay
from xhand_mjx.learn.adapter import (
    AdapterConfig,
    HandKinematics,
    adapter_loss,
    init_adapter,
    make_adapter,
    train_adapter,
)
from xhand_mjx.learn.networks import (
    STOP,
    CriticEnsemble,
    NetConfig,
    Policy,
    actor_head,
    sac_networks,
    tokens_from_obs,
)
from xhand_mjx.learn.sac import Batch, Sac, SacConfig, SacState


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


@flax.struct.dataclass
class OpenRows:
    """Per env, the learning rows of the current episode whose n-step sums are still open: at
    most n - 1, right-aligned (the newest in the last slot). Each holds its own step's (s, a,
    R_g, R_c); they all share one s', the newest one's, which is the env's current observation
    (or, while a stop waits for its lift test, the stop's s), so none is stored."""

    rows: Batch  # (E, n - 1, ...); done and next_obs None
    count: jax.Array  # (E,) int32 rows open, in the last `count` slots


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
    hands: tuple  # HandRun per configured hand, in Trainer.names order
    key: jax.Array
    env_steps: jax.Array  # () int32 decision steps per hand so far


def keypoint_displacements(action: jax.Array, env: GraspEnv) -> jax.Array:
    """(E, 5, 2, 3) m: the keypoint moves an action asks (entries 6-35, pinky .. thumb; middle,
    tip), what a learned adapter reads."""
    return action[:, 6:36].reshape(-1, 5, 2, 3) * env.config.actions.keypoint


def _empty_rows(example: Batch, n: int) -> Batch:
    return jax.tree.map(lambda x: jnp.zeros((n,) + x.shape, x.dtype), example)


def _where_rows(mask: jax.Array, a: Batch, b: Batch) -> Batch:
    return jax.tree.map(lambda x, y: jnp.where(mask.reshape((-1,) + (1,) * (x.ndim - 1)), x, y), a, b)


def transition_rows(
    step_rows: Batch, pending: Batch, open_rows: OpenRows | None, flags: dict, grasp_terminal: jax.Array, gamma: float
):
    """This step's learning rows and which to keep, the stops still waiting, and the open rows.

    `step_rows` are (s, a, R_g = the step's, R_c, done = 0, s') of every env (E,). With
    `open_rows` None (n_step 1): a reaching step that did not stop is kept as it is (a
    truncation too: done stays 0, s' is bootstrapped). A stop is not kept now: its row waits in
    `pending` until its lift test ends ("lift_done"), when it is kept with R_g = `grasp_terminal`
    (180 S + 1200 Q1) and done = 1. An unstable env keeps nothing.

    With n > 1 (`open_rows` of n - 1 slots) a row is the n-step return from its s: R_g = sum_{k<m}
    gamma^k R_g(t+k), s' the state m steps later, `horizon` m, R_c its own step's. Per env the
    episode's rows wait in `open_rows` until their sums close:
      - a reaching step's row joins; the oldest open row, once it holds n rewards, is kept with
        m = n and done = 0;
      - a stop is the last row of every sum that reaches it, and its R_g is known only when its
        lift test ends: the stop waits in `pending` and the open rows (the n - 1 before it at
        most) wait with it; when the lift test ends, the stop and all of them are kept with
        their sums up to the stop's R_g = `grasp_terminal` and done = 1 (m counts the stop);
      - a truncation (step limit) keeps the step's row and all open rows with done = 0 and s'
        the last real state (each m the steps to it);
      - an unstable env keeps its open rows as truncated at the last state before the fault
        (the step's own row and a waiting stop are dropped, as with n 1).
    Every episode end thus empties the open rows. n 1 is the same rule with no open rows, and
    gives the rows above exactly (with no `horizon`: one-step rows keep their layout).

    Returns rows (n E,) (slot-major: for n 1, env order), keep (n E,), pending and open_rows."""
    terminate, lift_done, unstable = flags["terminate"], flags["lift_done"], flags["unstable"]
    e = step_rows.reward_g.shape[0]
    pending = _where_rows(terminate, step_rows, pending)
    if open_rows is None:  # n 1: no rows open before the newest
        opened = jax.tree.map(
            lambda x: jnp.zeros((e, 0) + x.shape[1:], x.dtype), step_rows.replace(done=None, next_obs=None)
        )
        open_rows = OpenRows(rows=opened, count=jnp.zeros(e, jnp.int32))
    n = open_rows.rows.reward_g.shape[1] + 1
    joins = flags["reaching"] & ~unstable  # this step's row enters (a stop's waits in pending)
    ended = lift_done | (joins & flags["truncated"]) | unstable  # every open sum closes
    newest = _where_rows(lift_done, pending.replace(reward_g=grasp_terminal), step_rows)
    newest_valid = (joins & ~terminate) | lift_done
    # the window: the open rows then the newest, (E, n); valid slots are contiguous, ending at
    # the newest (or, without it, at the last open row)
    window = jax.tree.map(
        lambda o, x: jnp.concatenate([o, x[:, None]], axis=1), open_rows.rows, newest.replace(done=None, next_obs=None)
    )
    slot = jnp.arange(n)
    valid = jnp.concatenate([slot[None, :-1] >= n - 1 - open_rows.count[:, None], newest_valid[:, None]], axis=1)
    later = (slot[None, :] >= slot[:, None])[None] & valid[:, None, :]  # (E, i, j): reward j is in row i's sum
    powers = gamma ** jnp.maximum(slot[None, :] - slot[:, None], 0).astype(jnp.float32)  # gamma^(j - i)
    reward_g = jnp.sum(jnp.where(later, powers[None] * window.reward_g[:, None, :], 0.0), axis=-1)
    horizon = jnp.sum(later, axis=-1).astype(jnp.float32)
    # s' of the closed sums: the newest row's, or without it the last state before this step
    last = _where_rows(flags["reaching"], step_rows.obs, pending.obs)
    next_obs = _where_rows(newest_valid, newest.next_obs, last)
    regular = joins & ~terminate & ~flags["truncated"]
    keep = valid & (ended[:, None] | (regular[:, None] & (slot == 0)[None]))
    done = jnp.broadcast_to(lift_done[:, None], (e, n)).astype(step_rows.done.dtype)
    rows = window.replace(
        reward_g=reward_g,
        done=done,
        horizon=None if n == 1 else horizon,
        next_obs=jax.tree.map(lambda x: jnp.broadcast_to(x[:, None], (e, n) + x.shape[1:]), next_obs),
    )
    slot_major = lambda x: jnp.swapaxes(x, 0, 1).reshape((n * e,) + x.shape[2:])
    rows, keep = jax.tree.map(slot_major, rows), slot_major(keep)
    # what stays open: after a row joins, the window less its oldest slot; after an episode end,
    # nothing; otherwise (a stop waiting, a lift test, an env waiting for its reset) as it was
    shifted = OpenRows(rows=jax.tree.map(lambda x: x[:, 1:], window), count=jnp.minimum(open_rows.count + 1, n - 1))
    kept = _where_rows(regular, shifted, open_rows)
    kept = kept.replace(count=jnp.where(ended, 0, kept.count))
    return rows, keep, pending, (None if n == 1 else kept)


class Trainer:
    """Joint training of one policy and critic over several hands' env batches."""

    def __init__(self, envs: dict[str, GraspEnv], config: TrainConfig = TrainConfig()):
        if not envs:
            raise ValueError("Trainer needs at least one hand's env")
        points = {e.config.ibs.n_points for e in envs.values()}
        if len(points) != 1:
            raise ValueError(f"every hand's env must sample the same number of IBS points, got {sorted(points)}")
        unknown = set(config.adapters) - set(envs)
        if unknown:
            raise ValueError(f"learned adapters for hands that are not trained: {sorted(unknown)}")
        if config.n_step < 1:
            raise ValueError(f"n_step must be at least 1, got {config.n_step}")
        self.envs, self.config = envs, config
        self.names = tuple(envs)
        self.policy, self.critic = Policy(config.net), CriticEnsemble(config.net)
        self.sac = Sac(config=config.sac, **sac_networks(self.policy, self.critic))  # net.point_sharing's plumbing
        self.kinematics = {n: HandKinematics(envs[n].hand) for n in config.adapters}
        self.adapters = {n: make_adapter(k, config.adapter) for n, k in self.kinematics.items()}
        # each hand's greedy policy in env.evaluate's form, made once: evaluate compiles a policy
        # per function, so every validation of this trainer reuses the first one's program
        self.greedy = {n: greedy_policy(config.net, envs[n], self.adapters.get(n)) for n in self.names}
        # one program for all: warming up, training and transfer differ by traced flags, not a
        # recompile; both flags always go in as arrays (a default left out would be another trace)
        self.compiled_step = jax.jit(self.step)

    def jit_step(self, state: TrainState, expert=False, learn_policy=True):
        """The jitted `step`."""
        return self.compiled_step(state, jnp.asarray(expert), jnp.asarray(learn_policy))

    # --- state -----------------------------------------------------------------------------

    def _reset_envs(self, env: GraspEnv, key, obj):
        lat, lon, radius, roll = poses.random_angles(key, obj.shape)
        return env.jit_init(env.library, jax.random.fold_in(key, 1), obj, lat, lon, radius, roll)

    def init(self, key: jax.Array, pretrain_adapters: bool = True) -> TrainState:
        """A fresh training state. `pretrain_adapters` False skips the learned adapters'
        pretraining: for a state about to be overwritten by a checkpoint's (fit's restores)."""
        c = self.config
        k_net, k_crit, k_env, k_ad, key = jax.random.split(key, 5)
        runs, example = [], None
        for i, name in enumerate(self.names):
            env = self.envs[name]
            obj = jnp.arange(c.envs, dtype=jnp.int32) % len(env.names)  # objects in turn
            env_state, obs = self._reset_envs(env, jax.random.fold_in(k_env, i), obj)
            tokens = tokens_from_obs(obs)
            if example is None:
                row = jax.tree.map(lambda x: x[0], tokens)
                example = Batch(
                    obs=row,
                    action=jnp.zeros(ACTION_DIM),
                    reward_g=jnp.zeros(()),
                    reward_c=jnp.zeros(6),
                    done=jnp.zeros(()),
                    next_obs=row,
                    horizon=None if c.n_step == 1 else jnp.zeros(()),
                    label=jnp.zeros(ACTION_DIM) if c.expert_labels else None,
                )
            ad_params, ad_opt = {}, {}
            if name in self.adapters:
                ad_params = init_adapter(self.adapters[name], jax.random.fold_in(k_ad, i))
                if (
                    c.adapter_pretrain > 0 and pretrain_adapters
                ):  # so that the warm-up's expert moves its fingers as asked
                    ad_params, _ = train_adapter(
                        ad_params,
                        self.adapters[name],
                        self.kinematics[name],
                        jax.random.fold_in(k_ad, 100 + i),
                        c.adapter_pretrain,
                        256,
                    )
                ad_opt = optax.adam(c.adapter.lr).init(ad_params)
            zero = jnp.zeros((), jnp.int32)
            open_rows = None
            if c.n_step > 1:
                slots = _empty_rows(example.replace(done=None, next_obs=None, horizon=None), c.n_step - 1)
                open_rows = OpenRows(rows=_empty_rows(slots, c.envs), count=jnp.zeros(c.envs, jnp.int32))
            episode_id = (i * c.envs + jnp.arange(c.envs, dtype=jnp.int32)) if c.expert_successes_only else None
            runs.append(
                HandRun(
                    env=env_state,
                    obs=obs,
                    pending=_empty_rows(example.replace(horizon=None), c.envs),
                    adapter=ad_params,
                    adapter_opt=ad_opt,
                    episodes=zero,
                    successes=zero,
                    unstable=zero,
                    open_rows=open_rows,
                    episode_id=episode_id,
                )
            )
        tokens = tokens_from_obs(runs[0].obs)
        actor = self.policy.init(k_net, tokens)
        critic = self.critic.init(k_crit, tokens, jnp.zeros((c.envs, ACTION_DIM)))
        state = TrainState(
            sac=self.sac.init(actor, critic),
            agent=replay.init(example, c.buffer),
            expert=replay.init(example, c.expert_buffer, tagged=c.expert_successes_only),
            hands=tuple(runs),
            key=key,
            env_steps=jnp.zeros((), jnp.int32),
        )
        # committed to the device, as the step's outputs are: a state of uncommitted arrays (or
        # a mix) is another signature to XLA, and the step would compile twice
        return jax.device_put(state, jax.devices()[0])

    # --- one step ----------------------------------------------------------------------------

    def guide_steps(self, env_steps: jax.Array) -> jax.Array:
        """k (int32): the first k decision steps of an episode are the expert's (TrainConfig.guide_steps)."""
        c = self.config
        if c.guide_anneal <= 0:
            return jnp.asarray(c.guide_steps, jnp.int32)
        left = jnp.clip(1.0 - env_steps.astype(jnp.float32) / c.guide_anneal, 0.0, 1.0)
        return jnp.ceil(c.guide_steps * left).astype(jnp.int32)

    def _act_hand(self, name: str, run: HandRun, actor_params, key, expert: jax.Array, guide: jax.Array):
        env = self.envs[name]
        tokens = tokens_from_obs(run.obs)
        shown = self.config.expert or expert_for(env.hand.name)
        scripted = None
        if self.config.guide_steps > 0 or self.config.expert_labels:  # per env: both act (and label)
            scripted = scripted_expert(run.obs, shown, env.config.rewards)
            sampled = self.sac.policy_sample(actor_params, tokens, key)[0]
            guided = expert | (run.env.steps < guide)
            action = jnp.where(guided[:, None], scripted, sampled)
        else:  # only the acting one runs (a cond, not both and a select)
            action = jax.lax.cond(
                expert,
                lambda: scripted_expert(run.obs, shown, env.config.rewards),
                lambda: self.sac.policy_sample(actor_params, tokens, key)[0],
            )
        dj, displacements = None, None
        if name in self.adapters:
            displacements = keypoint_displacements(action, env)
            dj = self.adapters[name].apply(run.adapter, run.obs.joints, run.obs.keypoints, displacements)
        return tokens, action, dj, displacements, scripted

    def _hand_step(self, name: str, run: HandRun, state: TrainState, key, expert: jax.Array):
        """One env step of one hand: (new HandRun, rows (n_step E,) and their mask, adapter data)."""
        env = self.envs[name]
        k_act, k_reset = jax.random.split(key)
        tokens, action, dj, displacements, scripted = self._act_hand(
            name, run, state.sac.actor, k_act, expert, self.guide_steps(state.env_steps)
        )
        env_state, obs, rewards, flags = env.step(env.library, run.env, action, dj)
        next_tokens = tokens_from_obs(obs)
        step_rows = Batch(
            obs=tokens,
            action=action,
            reward_g=rewards["grasp_step"],
            reward_c=rewards["reach"],
            done=jnp.zeros_like(rewards["grasp_step"]),
            next_obs=next_tokens,
            label=scripted if self.config.expert_labels else None,
        )
        rows, keep, pending, open_rows = transition_rows(
            step_rows, run.pending, run.open_rows, flags, rewards["grasp_terminal"], self.config.sac.gamma
        )
        lift_done, truncated = flags["lift_done"], flags["truncated"]
        unstable = flags["unstable"] & (run.env.phase != DONE)  # a waiting env is not counted again
        ended = lift_done | truncated | unstable
        lifted = jnp.sum(lift_done & env_state.success)
        # every env whose episode is over (this step or, over the reset capacity, before) restarts
        over = env_state.phase == DONE
        ended_well = lift_done & env_state.success
        env_state, obs = env.reset_where(env.library, env_state, obs, over, k_reset, self.config.reset_capacity)
        episode_id = run.episode_id
        if episode_id is not None:  # a restarted env starts a new episode: a new id (stride: all hands' envs)
            stride = len(self.names) * self.config.envs
            episode_id = jnp.where(over & (env_state.phase != DONE), episode_id + stride, episode_id)
        run = run.replace(
            env=env_state,
            obs=obs,
            pending=pending,
            open_rows=open_rows,
            episodes=run.episodes + jnp.sum(ended),
            episode_id=episode_id,
            successes=run.successes + lifted,
            unstable=run.unstable + jnp.sum(unstable),
        )
        return run, rows, keep, (displacements, flags["reaching"]), ended & ~ended_well

    def step(self, state: TrainState, expert=False, learn_policy=True):
        """One env step for every hand and K updates (module docstring). With `expert` (a bool,
        traced under jit), the scripted expert acts and its rows fill the expert buffer, and
        policy and critic are not updated. Without `learn_policy` (traced too: transfer, where
        the policy is frozen) the policy acts but only the learned adapters train. Warm-up,
        training and transfer are one compiled program."""
        expert, frozen = jnp.asarray(expert), ~jnp.asarray(learn_policy)
        key, k_upd, *k_hands = jax.random.split(state.key, 2 + len(self.names))
        runs, adapter_data = [], {}
        agent, expert_buf = state.agent, state.expert
        for name, run, k in zip(self.names, state.hands, k_hands, strict=True):
            old_obs, old_id = run.obs, run.episode_id
            run, rows, keep, (displacements, reaching), failed = self._hand_step(name, run, state, k, expert)
            if old_id is None:
                expert_buf = replay.add_masked(expert_buf, rows, keep & expert)
            else:  # rows tagged with their episode (slot-major, as transition_rows gives them); a
                # failed expert episode's rows, those stored now included, leave the draw
                tags = jnp.tile(old_id, rows.reward_g.shape[0] // old_id.shape[0])
                expert_buf = replay.add_masked(expert_buf, rows, keep & expert, tags)
                expert_buf = replay.drop(expert_buf, old_id, failed & expert)
            agent = replay.add_masked(agent, rows, keep & ~expert & ~frozen)  # transfer stores nothing
            if name in self.adapters:
                adapter_data[name] = (old_obs.joints, old_obs.keypoints, displacements, reaching)
            runs.append(run)
        # the adapters learn in the warm-up too (their loss needs no policy: no gradient flows
        # between them and the policy), so the expert's finger moves improve as it fills its buffer
        adapter_metrics = {}
        for i, name in enumerate(self.names):
            if name in self.adapters:
                runs[i], info = self._adapter_updates(name, runs[i], adapter_data)
                adapter_metrics |= {f"{name}/adapter_{k}": v for k, v in info.items()}
        runs = tuple(runs)

        def learn(sac_state):
            return self._updates(sac_state, agent, expert_buf, k_upd)

        def skip(sac_state):
            metrics = jax.eval_shape(lambda: learn(sac_state)[1])
            return sac_state, jax.tree.map(lambda m: jnp.zeros(m.shape, m.dtype), metrics)

        sac_state, metrics = jax.lax.cond(expert | frozen, skip, learn, state.sac)
        metrics = metrics | adapter_metrics
        if self.config.guide_steps > 0:
            metrics = metrics | {"guide_steps": self.guide_steps(state.env_steps)}
        new = state.replace(
            sac=sac_state, agent=agent, expert=expert_buf, hands=tuple(runs), key=key, env_steps=state.env_steps + 1
        )
        return new, metrics

    def _updates(self, sac_state: SacState, agent: replay.Replay, expert: replay.Replay, key):
        c = self.config
        n_a, n_e = agent.size.astype(jnp.float32), replay.drawable(expert).astype(jnp.float32)
        share = n_e / jnp.maximum(n_a + n_e, 1.0) if c.expert_fraction < 0 else jnp.float32(c.expert_fraction)
        share = jnp.where(n_e > 0, jnp.where(n_a > 0, share, 1.0), 0.0)

        def one(sac_state, k):
            k_a, k_e, k_mix, k_u = jax.random.split(k, 4)
            from_expert = jax.random.uniform(k_mix, (c.batch,)) < share
            a_rows, e_rows = replay.sample(agent, k_a, c.batch), replay.sample(expert, k_e, c.batch)
            batch = _where_rows(from_expert, e_rows, a_rows)
            return self.sac.update(sac_state, batch, k_u, demo=from_expert.astype(jnp.float32))

        sac_state, metrics = jax.lax.scan(one, sac_state, jax.random.split(key, c.updates))
        return sac_state, jax.tree.map(jnp.mean, metrics) | {"expert_share": share}

    def _adapter_updates(self, name: str, run: HandRun, data):
        adapter, kin = self.adapters[name], self.kinematics[name]
        opt = optax.adam(self.config.adapter.lr)
        joints, keypoints, displacements, reaching = data[name]  # only reaching envs used the adapter

        def one(carry, _):
            params, opt_state = carry
            grads, info = jax.grad(
                lambda p: adapter_loss(p, adapter, kin, joints, keypoints, displacements, reaching), has_aux=True
            )(params)
            upd, opt_state = opt.update(grads, opt_state, params)
            return (optax.apply_updates(params, upd), opt_state), info

        (params, opt_state), info = jax.lax.scan(one, (run.adapter, run.adapter_opt), None, length=self.config.updates)
        # the loss terms before each update, averaged over the K (learn.adapter.adapter_loss)
        return run.replace(adapter=params, adapter_opt=opt_state), jax.tree.map(jnp.mean, info)


def validate(trainer: Trainer, state: TrainState, key: jax.Array, batch: int | None = None) -> dict:
    """Greedy success of the current policy on the validation grid: every train object (each
    hand's env library) from the 3 poses of `poses.validation_angles`, through
    env.evaluate.evaluate, the code path of `xhand evaluate` (`batch`: its envs per run; None:
    env.evaluate.default_batch). Each hand acts through its own adapter, the learned one where it
    has one. The evaluation has envs of its own and its own `key`; of `state` it reads only the
    policy's and the learned adapters' parameters, so training goes on as if it had not run.
    Returns "validation/success" over all hands' episodes, "validation/<hand>/success" per hand
    when there are several, and "validation/episodes"."""
    from xhand_mjx.env.evaluate import default_batch, evaluate

    latitude, longitude = poses.validation_angles()
    batch = default_batch() if batch is None else batch
    outcomes = {}
    for name, hand in zip(trainer.names, state.hands, strict=True):
        params = {"actor": state.sac.actor} | ({"adapter": hand.adapter} if name in trainer.adapters else {})
        result = evaluate(
            trainer.envs[name], trainer.greedy[name], params, key, latitude=latitude, longitude=longitude, batch=batch
        )
        outcomes[name] = result.success.ravel()
    every = np.concatenate(list(outcomes.values()))
    scores = {"validation/success": float(every.mean()), "validation/episodes": int(every.size)}
    if len(outcomes) > 1:
        scores |= {f"validation/{name}/success": float(s.mean()) for name, s in outcomes.items()}
    return scores


def fit(
    trainer: Trainer,
    folder,
    run: dict,
    steps: int,
    warmup: int,
    seed: int = 0,
    save_every: int = 500,
    log_every: int = 10,
    progress: bool = True,
    actor=None,
    learn_policy: bool = True,
    seconds: float | None = None,
    portable: bool = False,
    validate_every: int = 0,
):
    """Runs `trainer` to `steps` env steps (the first `warmup` with the scripted expert), in the
    run folder `folder`: continues from its newest checkpoint when there is one (of this same
    `run`, learn.checkpoint.check_run), saves every `save_every` steps and at the end, and
    appends a JSON line of metrics every `log_every` steps to log.jsonl. `actor`: policy
    parameters to start from instead of fresh ones; with `learn_policy` False they stay frozen
    and only the learned adapters train (transfer). `seconds`: a wall-clock budget (compile
    and init included, the final save not); when it runs out the run stops early, saved, and
    continues on the next call. `portable`: checkpoints of `portable_part(state)` only (a few MB
    at any size, so that a run moves between machines); continuing from one restarts the envs
    and the replay, and the first `warmup` steps after it are the expert's again, refilling its
    ring (they count as env steps; a full checkpoint saved during such a refill continues
    without the rest of it).
    `validate_every` > 0: every that many env steps (counted from step 0, warm-up included), the
    greedy success on the validation grid (`validate`, with a key of `seed`: the same episodes'
    starts each time) goes into log.jsonl as a line of its own: env_steps, its scores,
    "validation/seconds" (this validation's, the first one's compile included) and
    call_seconds. The training lines then also hold "validation_seconds", the part of their
    call_seconds spent validating, so that call_seconds - validation_seconds is training time.
    Validation time counts toward `seconds`, and is not part of the run's identity: a run
    continues with it on or off. 0 (the default): no validation.
    Returns the state."""
    import json
    import time
    from pathlib import Path

    from rich.progress import Progress

    from xhand_mjx.learn import checkpoint

    if validate_every < 0:
        raise ValueError(f"validate_every must be >= 0 (0: no validation), got {validate_every}")
    folder = Path(folder)
    start = time.monotonic()  # the budget's clock: init and restore count too
    last = checkpoint.latest(folder)
    if last is not None:
        checkpoint.check_run(folder, run)
    refill = last is not None and checkpoint.is_portable(last)
    # after a portable checkpoint the envs restart, from poses of their own (not step 0's again)
    key = jax.random.PRNGKey(seed)
    # (a restore brings the adapters' own parameters: no pretraining for them to overwrite)
    state = trainer.init(jax.random.fold_in(key, int(last.name)) if refill else key, pretrain_adapters=last is None)
    if actor is not None:
        if checkpoint.param_shapes(actor) != checkpoint.param_shapes(state.sac.actor):
            raise checkpoint.CheckpointError(
                f"the given policy parameters are not of this trainer's network ({trainer.config.net})"
            )
        # committed like the rest (loaded parameters are host arrays: another compile otherwise)
        state = jax.device_put(state.replace(sac=state.sac.replace(actor=actor)), jax.devices()[0])
    if last is None:
        checkpoint.write_run(folder, run)
    elif refill:
        state = completed(checkpoint.restore(last, portable_part(state)), state)
    else:
        state = checkpoint.restore(last, state)
    done = int(state.env_steps)
    if last is not None:
        trim_log(folder / "log.jsonl", done)
    expert_until = done + warmup if refill else warmup
    end = steps
    validation_key, validating = jax.random.PRNGKey(seed), 0.0  # seconds of this call spent validating
    with (folder / "log.jsonl").open("a") as log, Progress(disable=not progress, transient=False) as bar:
        task = bar.add_task("training" if done >= expert_until else "expert warm-up", total=steps, completed=done)
        for k in range(done, steps):
            if seconds is not None and time.monotonic() - start >= seconds:
                end = k  # out of time: saved below, continued next time
                break
            state, metrics = trainer.jit_step(state, k < expert_until, learn_policy)
            bar.update(task, advance=1, description="training" if k + 1 >= expert_until else "expert warm-up")
            if (k + 1) % log_every == 0 or k + 1 == steps:
                line = {
                    "env_steps": k + 1,
                    "updates": int(state.sac.updates),
                    "expert": k < expert_until,
                    "call_seconds": round(time.monotonic() - start, 2),  # this call's, compile included
                    "agent_rows": int(state.agent.size),
                    "expert_rows": int(state.expert.size),
                }
                if validate_every:
                    line["validation_seconds"] = round(validating, 2)  # within call_seconds
                line |= {m: float(v) for m, v in metrics.items()}
                for name, hand in zip(trainer.names, state.hands, strict=True):
                    line |= {
                        f"{name}/episodes": int(hand.episodes),
                        f"{name}/successes": int(hand.successes),
                        f"{name}/unstable": int(hand.unstable),
                    }
                log.write(json.dumps(line) + "\n")
                log.flush()
            if validate_every and (k + 1) % validate_every == 0:
                bar.update(task, description="validating")
                began = time.monotonic()
                scores = validate(trainer, state, validation_key)
                took = time.monotonic() - began
                validating += took
                line = {
                    "env_steps": k + 1,
                    **scores,
                    "validation/seconds": round(took, 2),
                    "call_seconds": round(time.monotonic() - start, 2),
                }
                log.write(json.dumps(line) + "\n")
                log.flush()
            if (k + 1) % save_every == 0 and k + 1 < steps:
                save(trainer, folder, state, k + 1, portable)
    if end > done or last is None:
        save(trainer, folder, state, max(end, done), portable)
    return state


def trim_log(path, steps: int) -> int:
    """Keeps of a run's log.jsonl the lines of env steps <= `steps` (the checkpoint it continues
    from): lines a killed or stopped run wrote after its newest checkpoint describe steps that
    the continuation runs again, and a line cut off mid-write is no JSON. Returns the lines
    dropped."""
    import json
    from pathlib import Path

    path = Path(path)
    if not path.is_file():
        return 0
    kept, dropped = [], 0
    for line in path.read_text().splitlines():
        try:
            ok = int(json.loads(line)["env_steps"]) <= steps
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            ok = False
        if ok:
            kept.append(line)
        else:
            dropped += 1
    if dropped:
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text("".join(line + "\n" for line in kept))
        tmp.replace(path)  # atomic: a kill now leaves the old log or the new one
    return dropped


def portable_part(state: TrainState) -> TrainState:
    """What a portable checkpoint keeps of a training state: the policy, the critic, the
    temperature and its optimizer, every hand's adapter and counters, the key and the step
    count. The rest is None (an empty pytree: orbax never sees it): the replay rings, the env
    states, pending stops and open n-step rows, which grow with the envs, N and the buffer (GBs at the defaults),
    and the target critic and Adam's moments of the policy and critic (another 18 MB at the
    default network; this keeps about 7)."""
    sac = state.sac.replace(target=None, actor_opt=None, critic_opt=None)
    hands = tuple(h.replace(env=None, obs=None, pending=None, open_rows=None) for h in state.hands)
    return state.replace(sac=sac, agent=None, expert=None, hands=hands)


def completed(part: TrainState, fresh: TrainState) -> TrainState:
    """A portable state `part` completed from a freshly initialised one: fresh envs, empty
    rings and Adam moments; the target critic restarts as the critic."""
    state = jax.tree.map(lambda p, f: f if p is None else p, part, fresh, is_leaf=lambda x: x is None)
    state = state.replace(sac=state.sac.replace(target=state.sac.critic))
    return jax.device_put(state, jax.devices()[0])  # committed like a step's outputs: no recompile


def save(trainer: Trainer, folder, state: TrainState, steps: int, portable_only: bool = False) -> None:
    """A checkpoint of the training state (`portable_only`: of `portable_part(state)`), and the
    policy alone beside it (learn.checkpoint)."""
    from xhand_mjx.learn import checkpoint

    checkpoint.save(folder, portable_part(state) if portable_only else state, steps, portable=portable_only)
    adapters = {n: h.adapter for n, h in zip(trainer.names, state.hands, strict=True) if n in trainer.adapters}
    env_config = next(iter(trainer.envs.values())).config
    checkpoint.save_policy(
        folder,
        trainer.config.net,
        state.sac.actor,
        adapters,
        {
            "env_steps": int(steps),
            "hands": list(trainer.names),
            "points": env_config.ibs.n_points,
            "physics": dataclasses.asdict(env_config.physics),  # what the policy trained under
            "adapter": dataclasses.asdict(trainer.config.adapter),
        },
    )


# --- the training stages (issue 6) -----------------------------------------------------------


def run_identity(stage: str, hands, objects, env_config, config: TrainConfig, seed: int) -> dict:
    """What makes two calls the same run (learn.checkpoint.check_run refuses another): the
    stage, hand and object names, seed and configs; known before any env is built."""
    return {
        "stage": stage,
        "hands": list(hands),
        "objects": list(objects),
        "seed": seed,
        "config": repr(config),
        "env": repr(env_config),
    }


def _run_identity(stage: str, envs: dict[str, GraspEnv], config: TrainConfig, seed: int) -> dict:
    env = next(iter(envs.values()))
    return run_identity(stage, envs, env.names, env.config, config, seed)


def check_resume(folder, run: dict) -> None:
    """What `fit` checks of a run folder before it continues it, without building anything: if
    the folder holds a checkpoint, its run.json must describe `run` (run_identity) and the
    newest checkpoint's files must be intact (learn.checkpoint.verify); else CheckpointError.
    A folder without a checkpoint passes (a new run starts there)."""
    from xhand_mjx.learn import checkpoint

    last = checkpoint.latest(folder)
    if last is not None:
        checkpoint.check_run(folder, run)
        checkpoint.verify(last)


def train_joint(
    envs: dict[str, GraspEnv], config: TrainConfig, folder, steps: int, warmup: int, seed: int = 0, **fit_args
) -> tuple[Trainer, TrainState]:
    """Stage 1: one policy and critic trained over several hands' env batches (scripted-expert
    warm-up, then SAC). Continues `folder` when it holds a checkpoint of the same run."""
    trainer = Trainer(envs, config)
    run = _run_identity("joint", envs, config, seed)
    return trainer, fit(trainer, folder, run, steps, warmup, seed, **fit_args)


def train_transfer(
    actor,
    name: str,
    env: GraspEnv,
    config: TrainConfig,
    folder,
    steps: int,
    seed: int = 0,
    source: dict | None = None,
    **fit_args,
) -> tuple[Trainer, TrainState]:
    """Stage 2: a new hand under a trained policy `actor`, which stays frozen: only the hand's
    learned adapter trains, on the keypoint moves that the policy asks of it (docs/method.md §10.6).
    `source`: what identifies the policy (its run folder, env steps), part of the run's identity,
    so a transfer folder is not continued from another policy."""
    # the replay is never read here: the smallest rings that take a step's rows
    rows = config.envs * config.n_step
    config = dataclasses.replace(config, adapters=(name,), buffer=rows, expert_buffer=rows)
    trainer = Trainer({name: env}, config)
    run = _run_identity("transfer", {name: env}, config, seed) | {"source": source or {}}
    return trainer, fit(trainer, folder, run, steps, warmup=0, seed=seed, actor=actor, learn_policy=False, **fit_args)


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


def trained_policy(saved, name: str, env: GraspEnv, adapter: str = "auto"):
    """(policy, params) for env.evaluate.evaluate from a run's saved policy (what
    learn.checkpoint.load_policy returned), acting on hand `name` through `env`. adapter:
    "learned" (the run's learned adapter of this hand), "ik" (the env's IK adapter: zero-shot
    on a hand the run never saw), or "auto" (learned when the run has one, else IK)."""
    from xhand_mjx.learn import checkpoint

    net, actor, adapters, head = saved
    folder = head.get("folder", "the run")
    if adapter not in ("auto", "learned", "ik"):
        raise ValueError(f"adapter must be auto, learned or ik, got {adapter!r}")
    if adapter == "learned" and name not in adapters:
        raise checkpoint.CheckpointError(
            f"{folder} has no learned adapter for {name} (it has: {', '.join(sorted(adapters)) or 'none'})"
        )
    if adapter == "ik" or name not in adapters:
        return greedy_policy(net, env), {"actor": actor}
    learned = make_adapter(HandKinematics(env.hand), head["adapter"])
    want = jax.eval_shape(lambda: init_adapter(learned, jax.random.PRNGKey(0)))
    if checkpoint.param_shapes(adapters[name]) != checkpoint.param_shapes(want):
        raise checkpoint.CheckpointError(
            f"the learned adapter of {name} in {folder} does not fit this hand "
            f"({env.hand.name}: {learned.nu} actuators)"
        )
    return greedy_policy(net, env, learned), {"actor": actor, "adapter": adapters[name]}
