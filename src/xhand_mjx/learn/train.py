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
          - with `n_step` n > 1, rows of n-step returns instead (learn.rows.transition_rows).
    K updates of the shared policy and critic (learn.sac) on batches that mix expert and agent
    rows, with the expert's share n_expert / (n_expert + n_agent) (docs/method.md §10.3) or a fixed
    `expert_fraction`; and K updates of each learned adapter on this step's (j, p, dp) of its
    reaching envs (in the warm-up too; each learned adapter is first pretrained on random
    targets, `adapter_pretrain`).

The training stages, `train_joint` (stage 1) and `train_transfer` (stage 2), build a Trainer
and run it with learn.fitting.fit in a run folder (checkpoints, log.jsonl, and every
`validate_every` env steps learn.fitting.validate: the greedy policy's success on a fixed
validation grid, apart from training). The trained policy as env.evaluate reads it is
learn.policies' (stage 3, zero-shot on a new hand, is its IK form). This module re-exports the
names of those modules (and learn.train_state's TrainConfig and TrainState) that were once
defined here, so `from xhand_mjx.learn.train import fit` keeps working.

Replay rows hold observations as network input (Tokens, float32): with N = 1024 IBS points a row
is about 115 kB (s and s'), so 100k rows are 11.5 GB, which fits an 80 GB card.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import optax

from xhand_mjx.env import poses
from xhand_mjx.env.core import ACTION_DIM, GraspEnv
from xhand_mjx.env.expert import expert_for, scripted_expert
from xhand_mjx.env.lift import DONE
from xhand_mjx.learn import replay, sharding
from xhand_mjx.learn.adapter import HandKinematics, adapter_loss, init_adapter, make_adapter, train_adapter
from xhand_mjx.learn.fitting import (
    check_resume,
    completed,
    fit,
    portable_part,
    run_identity,
    save,
    trim_log,
    validate,
)
from xhand_mjx.learn.networks import CriticEnsemble, Policy, sac_networks, tokens_from_obs
from xhand_mjx.learn.policies import greedy_policy, keypoint_displacements, trained_policy
from xhand_mjx.learn.rows import OpenRows, empty_rows, terminal_reward, transition_rows, where_rows
from xhand_mjx.learn.sac import Batch, Sac, SacState
from xhand_mjx.learn.train_state import HandRun, Recipe, TrainConfig, TrainState, annealed, distinct_leaves

# the Trainer and the stages are this module's; the rest is re-exported from the modules that
# took it over, so that the imports of before keep working
__all__ = [
    "HandRun",
    "OpenRows",
    "Recipe",
    "TrainConfig",
    "TrainState",
    "Trainer",
    "check_resume",
    "completed",
    "distinct_leaves",
    "fit",
    "greedy_policy",
    "keypoint_displacements",
    "portable_part",
    "run_identity",
    "save",
    "terminal_reward",
    "train_joint",
    "train_transfer",
    "trained_policy",
    "transition_rows",
    "trim_log",
    "validate",
]


class Trainer:
    """Joint training of one policy and critic over several hands' env batches."""

    def __init__(self, envs: dict[str, GraspEnv], config: TrainConfig = TrainConfig(), devices: int = 1):
        """`devices`: how many of the host's devices the state is split over (learn.sharding;
        a divisor of `config.shards`)."""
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
        sharding.check_config(config, devices)
        self.envs, self.config = envs, config
        self.mesh = sharding.mesh(devices)
        self.hand_names = tuple(envs)
        self.policy, self.critic = Policy(config.net), CriticEnsemble(config.net)
        self.sac = Sac(config=config.sac, **sac_networks(self.policy, self.critic))  # net.point_sharing's plumbing
        self.kinematics = {n: HandKinematics(envs[n].hand) for n in config.adapters}
        self.adapters = {n: make_adapter(k, config.adapter) for n, k in self.kinematics.items()}
        # each hand's greedy policy in env.evaluate's form, made once: evaluate compiles a policy
        # per function, so every validation of this trainer reuses the first one's program
        self.greedy = {n: greedy_policy(config.net, envs[n], self.adapters.get(n)) for n in self.hand_names}
        # one program for all: warming up, training and transfer differ by traced flags, not a
        # recompile; the flags and the recipe always go in as arrays (a default left out would
        # be another trace). The state is donated: the step writes the new state (its replay
        # rings of gigabytes above all) into the old one's buffers instead of copying them.
        self.compiled_step = jax.jit(self.step, donate_argnums=0)
        self.recipe = Recipe.of(config)
        # each hand's object library (SDF grids, the physics model: ~300 MB for the 71 train
        # objects) goes into the step as an argument: closed over, JAX embeds it in the program
        # as constants, which the compile, the cache key and the cache entry then all carry
        self.libraries = {n: sharding.replicated(envs[n].library, self.mesh) for n in self.hand_names}

    def jit_step(self, state: TrainState, expert=False, learn_policy=True):
        """The jitted `step`, with the config's recipe as traced values (train_state.Recipe).
        `state` is donated: its arrays are deleted by the call, so keep only the state it
        returns (copy one to keep it, `jax.tree.map(jnp.copy, state)`). A state made outside
        `init`, a restore or a step must hold each buffer once (`distinct_leaves`)."""
        return self.compiled_step(state, jnp.asarray(expert), jnp.asarray(learn_policy), self.recipe, self.libraries)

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
        for i, name in enumerate(self.hand_names):
            env = self.envs[name]
            obj = jnp.arange(c.envs, dtype=jnp.int32) % len(env.object_names)  # objects in turn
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
                slots = empty_rows(example.replace(done=None, next_obs=None, horizon=None), c.n_step - 1)
                open_rows = OpenRows(rows=empty_rows(slots, c.envs), count=jnp.zeros(c.envs, jnp.int32))
            episode_id = (i * c.envs + jnp.arange(c.envs, dtype=jnp.int32)) if c.expert_successes_only else None
            runs.append(
                HandRun(
                    env=env_state,
                    obs=obs,
                    pending=empty_rows(example.replace(horizon=None), c.envs),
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
            agent=replay.init(example, c.buffer, shards=c.shards),
            expert=replay.init(example, c.expert_buffer, tagged=c.expert_successes_only, shards=c.shards),
            hands=tuple(runs),
            key=key,
            env_steps=jnp.zeros((), jnp.int32),
        )
        # committed to the device(s), as the step's outputs are: a state of uncommitted arrays
        # (or a mix) is another signature to XLA, and the step would compile twice; and each
        # buffer once, as the step's outputs hold them (the step donates its state)
        return distinct_leaves(self.place(state))

    def place(self, state: TrainState) -> TrainState:
        """`state` committed where the step keeps it: on the first device, or over the mesh's
        devices (learn.sharding.state_shardings)."""
        if self.mesh.size == 1:
            return jax.device_put(state, self.mesh.devices.flat[0])
        return jax.device_put(state, sharding.state_shardings(state, self.mesh, self.config.envs))

    # --- one step ----------------------------------------------------------------------------

    def guide_steps(self, env_steps: jax.Array) -> jax.Array:
        """k (int32): the first k decision steps of an episode are the expert's (TrainConfig.guide_steps)."""
        c = self.config
        return jnp.ceil(c.guide_steps * annealed(env_steps, c.guide_anneal)).astype(jnp.int32)

    def _act_hand(self, name: str, run: HandRun, actor_params, key, expert: jax.Array, guide: jax.Array, std=1.0):
        """One hand's actions: the expert's (warm-up, or the first `guide` steps of an episode) or
        the policy's sample at `std` times its own noise (Recipe.explore_std)."""
        env = self.envs[name]
        tokens = tokens_from_obs(run.obs)
        shown = self.config.expert or expert_for(env.hand.name)
        scripted = None
        if self.config.guide_steps > 0 or self.config.expert_labels:  # per env: both act (and label)
            scripted = scripted_expert(run.obs, shown, env.config.rewards)
            sampled = self.sac.policy_explore(actor_params, tokens, key, std)
            guided = expert | (run.env.steps < guide)
            action = jnp.where(guided[:, None], scripted, sampled)
        else:  # only the acting one runs (a cond, not both and a select)
            action = jax.lax.cond(
                expert,
                lambda: scripted_expert(run.obs, shown, env.config.rewards),
                lambda: self.sac.policy_explore(actor_params, tokens, key, std),
            )
        dj, displacements = None, None
        if name in self.adapters:
            displacements = keypoint_displacements(action, env)
            dj = self.adapters[name].apply(run.adapter, run.obs.joints, run.obs.keypoints, displacements)
        return tokens, action, dj, displacements, scripted

    def _hand_step(self, name: str, run: HandRun, state: TrainState, key, expert: jax.Array, recipe: Recipe, library):
        """One env step of one hand in its object `library`: (new HandRun, rows (n_step E,) and
        their mask, adapter data)."""
        env = self.envs[name]
        k_act, k_reset = jax.random.split(key)
        tokens, action, dj, displacements, scripted = self._act_hand(
            name, run, state.sac.actor, k_act, expert, self.guide_steps(state.env_steps), recipe.explore_std
        )
        env_state, obs, rewards, flags = env.step(library, run.env, action, dj)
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
        terminal = terminal_reward(
            rewards["grasp_terminal"], flags["lift_done"], env_state.success, recipe.success_bonus
        )
        rows, keep, pending, open_rows = transition_rows(
            step_rows, run.pending, run.open_rows, flags, terminal, self.config.sac.gamma
        )
        lift_done, truncated = flags["lift_done"], flags["truncated"]
        unstable = flags["unstable"] & (run.env.phase != DONE)  # a waiting env is not counted again
        ended = lift_done | truncated | unstable
        lifted = jnp.sum(lift_done & env_state.success)
        # every env whose episode is over (this step or, over the reset capacity, before) restarts
        over = env_state.phase == DONE
        ended_well = lift_done & env_state.success
        env_state, obs = env.reset_where(library, env_state, obs, over, k_reset, self.config.reset_capacity)
        episode_id = run.episode_id
        if episode_id is not None:  # a restarted env starts a new episode: a new id (stride: all hands' envs)
            stride = len(self.hand_names) * self.config.envs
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

    def step(self, state: TrainState, expert=False, learn_policy=True, recipe: Recipe | None = None, libraries=None):
        """One env step for every hand and K updates (module docstring). With `expert` (a bool,
        traced under jit), the scripted expert acts and its rows fill the expert buffer, and
        policy and critic are not updated. Without `learn_policy` (traced too: transfer, where
        the policy is frozen) the policy acts but only the learned adapters train. Warm-up,
        training and transfer are one compiled program. `recipe`: the imitation weight, the
        expert share, the labels' rule and the success bonus as traced values (None: the config's).
        `libraries`: each hand's object library (None: the envs' own, closed over as constants)."""
        expert, frozen = jnp.asarray(expert), ~jnp.asarray(learn_policy)
        recipe = Recipe.of(self.config) if recipe is None else recipe
        libraries = {n: self.envs[n].library for n in self.hand_names} if libraries is None else libraries
        key, k_upd, *k_hands = jax.random.split(state.key, 2 + len(self.hand_names))
        runs, adapter_data = [], {}
        agent, expert_buf = state.agent, state.expert
        s, e = self.config.shards, self.config.envs
        for name, run, k in zip(self.hand_names, state.hands, k_hands, strict=True):
            old_obs, old_id = run.obs, run.episode_id
            run, rows, keep, (displacements, reaching), failed = self._hand_step(
                name, run, state, k, expert, recipe, libraries[name]
            )
            # a sharded ring takes each shard's envs' rows in one block (learn.sharding)
            rows, keep = jax.tree.map(lambda x: sharding.shard_major(x, s, e), (rows, keep))
            if old_id is None:
                expert_buf = replay.add_masked(expert_buf, rows, keep & expert)
            else:  # rows tagged with their episode (in the rows' order: slot-major, then by shard); a
                # failed expert episode's rows, those stored now included, leave the draw
                tags = sharding.shard_major(jnp.tile(old_id, rows.reward_g.shape[0] // old_id.shape[0]), s, e)
                expert_buf = replay.add_masked(expert_buf, rows, keep & expert, tags)
                expert_buf = replay.drop(expert_buf, old_id, failed & expert)
            agent = replay.add_masked(agent, rows, keep & ~expert & ~frozen)  # transfer stores nothing
            if name in self.adapters:
                adapter_data[name] = (old_obs.joints, old_obs.keypoints, displacements, reaching)
            runs.append(run)
        # the adapters learn in the warm-up too (their loss needs no policy: no gradient flows
        # between them and the policy), so the expert's finger moves improve as it fills its buffer
        adapter_metrics = {}
        for i, name in enumerate(self.hand_names):
            if name in self.adapters:
                runs[i], info = self._adapter_updates(name, runs[i], adapter_data)
                adapter_metrics |= {f"{name}/adapter_{k}": v for k, v in info.items()}
        runs = tuple(runs)

        # jitted, so that skip's eval_shape and the cond's branch share one trace of the updates
        @jax.jit
        def learn(sac_state):
            return self._updates(
                sac_state,
                agent,
                expert_buf,
                k_upd,
                recipe,
                recipe.imitation_weight(state.env_steps),
                recipe.q_filter_at(state.env_steps),
            )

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
        if self.mesh.size > 1:  # the new state laid out as the old one: the next step is the same program
            new = jax.lax.with_sharding_constraint(new, sharding.state_shardings(new, self.mesh, self.config.envs))
        return new, metrics

    def _updates(
        self,
        sac_state: SacState,
        agent: replay.Replay,
        expert: replay.Replay,
        key,
        recipe: Recipe,
        bc_weight,
        q_filter,
    ):
        """K SAC updates on batches mixing expert and agent rows; `bc_weight` and `q_filter` (traced)
        are the imitation's weight and whether its Q-filter applies at this step."""
        c = self.config
        n_a, n_e = replay.drawable(agent).astype(jnp.float32), replay.drawable(expert).astype(jnp.float32)
        fixed = recipe.expert_fraction
        share = jnp.where(fixed < 0, n_e / jnp.maximum(n_a + n_e, 1.0), fixed)
        share = jnp.where(n_e > 0, jnp.where(n_a > 0, share, 1.0), 0.0)

        def one(sac_state, k):
            k_a, k_e, k_mix, k_u = jax.random.split(k, 4)
            from_expert = jax.random.uniform(k_mix, (c.batch,)) < share
            a_rows, e_rows = replay.sample(agent, k_a, c.batch), replay.sample(expert, k_e, c.batch)
            batch = where_rows(from_expert, e_rows, a_rows)
            demo = from_expert.astype(jnp.float32)
            return self.sac.update(
                sac_state, batch, k_u, demo, bc_weight, recipe.label_all, recipe.entropy_scale, q_filter
            )

        sac_state, metrics = jax.lax.scan(one, sac_state, jax.random.split(key, c.updates))
        return sac_state, jax.tree.map(jnp.mean, metrics) | {"expert_share": share, "bc_weight": bc_weight}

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


# --- the training stages (issue 6) -----------------------------------------------------------


def _run_identity(stage: str, envs: dict[str, GraspEnv], config: TrainConfig, seed: int) -> dict:
    env = next(iter(envs.values()))
    return run_identity(stage, envs, env.object_names, env.config, config, seed)


def train_joint(
    envs: dict[str, GraspEnv],
    config: TrainConfig,
    folder,
    steps: int,
    warmup: int,
    seed: int = 0,
    devices: int = 1,
    **fit_args,
) -> tuple[Trainer, TrainState]:
    """Stage 1: one policy and critic trained over several hands' env batches (scripted-expert
    warm-up, then SAC), on `devices` of the host's devices (learn.sharding). Continues `folder`
    when it holds a checkpoint of the same run."""
    trainer = Trainer(envs, config, devices)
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
