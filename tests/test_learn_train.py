"""The joint train step: expert warm-up then SAC, the delayed terminal transition, and a
checkpoint that continues bit-identically.

The module's trainer (`trainer`) steps one small test-written URDF hand (3 fingers, b, with a
learned adapter) on the test objects, which keeps the CPU compile to minutes; the two-hand form
(a with the IK adapter beside b, both in one program: `two_hands`) compiles about twice as long
and runs in the slow tests. Its env's step limit (8) and lift test (15 decision steps) are short,
so that an evaluated episode ends within a few dozen steps."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_env_core import objects  # noqa: F401  (the fixture)
from urdf_hand import write_urdf_hand

from xhand_mjx import hands
from xhand_mjx.env.core import GraspEnv
from xhand_mjx.env.evaluate import evaluate
from xhand_mjx.env.lift import LiftConfig
from xhand_mjx.env.rewards import RewardConfig
from xhand_mjx.env.state import EnvConfig
from xhand_mjx.geometry.ibs import IbsConfig
from xhand_mjx.learn import checkpoint
from xhand_mjx.learn.networks import NetConfig
from xhand_mjx.learn.sac import Batch
from xhand_mjx.learn.train import (
    Recipe,
    TrainConfig,
    Trainer,
    completed,
    distinct_leaves,
    fit,
    portable_part,
    save,
    terminal_reward,
    trained_policy,
    transition_rows,
)

# one worker runs this module (make test runs whole files; the group keeps it so under --dist loadgroup),
# so the train step compiles once
pytestmark = pytest.mark.xdist_group("train_step")

SMALL = NetConfig(point_mlp=(16, 32), keypoint_mlp=(16,), width=32, layers=1, heads=2, ffn=32, decoder=(32,))
# expert_successes_only: the module's one program carries the tagged expert ring (learn.replay),
# so its tests run through that path; without it the step is the same less the tags
CONFIG = TrainConfig(
    envs=4,
    batch=16,
    updates=2,
    buffer=256,
    expert_buffer=64,
    adapters=("b",),
    adapter_pretrain=0,
    reset_capacity=2,
    net=SMALL,
    expert_successes_only=True,
)


ENV_CONFIG = EnvConfig(
    ibs=IbsConfig(n_points=64, max_cells=512),
    rewards=RewardConfig(max_steps=8),  # more than any test here steps one episode
    lift=LiftConfig(close_seconds=0.125, squeeze_seconds=0.125, lift_seconds=0.25, hold_seconds=0.125),
)
COUPLED = {"a": "middle_j2", "b": "index_j2"}  # the two hands differ in their coupled joint


def make_trainer(library, tmp_path_factory, names) -> "CountingTrainer":
    envs = {}
    for name in names:
        folder = tmp_path_factory.mktemp(f"hand_{name}")
        envs[name] = GraspEnv(hands.load_external(*write_urdf_hand(folder, coupled=COUPLED[name])), library, ENV_CONFIG)
    return CountingTrainer(envs, CONFIG)


@pytest.fixture(scope="module")
def trainer(objects, tmp_path_factory):  # noqa: F811
    """One hand, b (its learned adapter): the default tests' one program."""
    return make_trainer(objects, tmp_path_factory, ("b",))


@pytest.fixture(scope="module")
def two_hands(objects, tmp_path_factory):  # noqa: F811
    """Hands a (the IK adapter) and b (the learned one) in one program: the slow tests."""
    return make_trainer(objects, tmp_path_factory, ("a", "b"))


class CountingTrainer(Trainer):
    """A Trainer that counts the traces of its step; the tests (and fit) go through its own
    jit_step, so one compile serves the module."""

    def __init__(self, *args):
        self.traces = []
        super().__init__(*args)

    def step(self, state, expert=False, learn_policy=True, recipe=None, libraries=None):
        self.traces.append(1)
        return super().step(state, expert, learn_policy, recipe, libraries)

    def compiles(self) -> int:
        return self.compiled_step._cache_size()  # (private jax API) programs compiled for the jit


def leaves_equal(a, b) -> bool:
    return all(
        np.array_equal(np.asarray(x), np.asarray(y))
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    )


def warm_up_train_and_transfer(trainer):
    """Three warm-up steps, two training steps and one of transfer, checked for every hand of
    `trainer` (E = 4 envs each); returns the training steps' last metrics."""
    hands_, b = len(trainer.hand_names), trainer.hand_names.index("b")
    state = trainer.init(jax.random.PRNGKey(0))
    start = jax.tree.map(jnp.copy, state)  # (the step donates its state)
    for _ in range(3):
        state, _ = trainer.jit_step(state, True)
    # warm-up: hands x 4 envs x 3 steps of reaching rows; policy and critic unchanged, the
    # learned adapter (hand b) learns from the start
    expert_rows = hands_ * CONFIG.envs * 3
    assert int(state.expert.size) == expert_rows and int(state.agent.size) == 0
    # n_step 1: the one-step layout (no open rows, rows without a horizon)
    assert all(h.open_rows is None for h in state.hands) and state.agent.data.horizon is None
    assert leaves_equal(state.sac.actor, start.sac.actor) and leaves_equal(state.sac.critic, start.sac.critic)
    assert not leaves_equal(state.hands[b].adapter, start.hands[b].adapter)
    warm = jax.tree.map(jnp.copy, state)
    for _ in range(2):
        state, metrics = trainer.jit_step(state, False)
    agent_rows = hands_ * CONFIG.envs * 2
    assert int(state.agent.size) == agent_rows and int(state.expert.size) == expert_rows
    assert int(state.sac.updates) == 2 * CONFIG.updates
    assert not leaves_equal(state.sac.actor, start.sac.actor)
    assert not leaves_equal(state.sac.critic, start.sac.critic)
    assert not leaves_equal(state.hands[b].adapter, warm.hands[b].adapter)  # hand b's learned adapter
    # the share of expert rows: n_expert / (n_expert + n_agent) as rows stood before the update
    np.testing.assert_allclose(float(metrics["expert_share"]), expert_rows / (expert_rows + agent_rows), rtol=1e-6)
    assert all(np.isfinite(float(v)) for v in metrics.values())
    # the learned adapter's loss terms are logged
    assert float(metrics["b/adapter_point"]) > 0 and float(metrics["b/adapter_self_collision"]) >= 0
    assert int(state.env_steps) == 5
    np.testing.assert_allclose(float(metrics["bc_weight"]), CONFIG.sac.bc_weight)  # no annealing
    # an annealed imitation weight (a traced knob: the same compiled step) at env step 5 of 10
    annealed = Recipe.of(dataclasses.replace(CONFIG, bc_anneal=10, sac=dataclasses.replace(CONFIG.sac, bc_weight=2.0)))
    state, metrics = trainer.compiled_step(state, jnp.asarray(False), jnp.asarray(True), annealed, trainer.libraries)
    np.testing.assert_allclose(float(metrics["bc_weight"]), 2.0 * (1 - 5 / 10), rtol=1e-6)
    agent_rows += hands_ * CONFIG.envs
    # transfer: the policy acts, frozen with its critic; the learned adapter trains on
    trained = jax.tree.map(jnp.copy, state)
    state, _ = trainer.jit_step(state, False, False)
    assert leaves_equal(state.sac, trained.sac)
    assert not leaves_equal(state.hands[b].adapter, trained.hands[b].adapter)
    assert int(state.agent.size) == agent_rows  # and it stores nothing
    # warm-up, training and transfer: one traced and compiled program (a state whose arrays are
    # committed differently would compile it again under the same trace)
    assert len(trainer.traces) == 1 and trainer.compiles() == 1
    return state, metrics


def test_warm_up_fills_the_expert_buffer_then_training_updates_the_hand(trainer):
    warm_up_train_and_transfer(trainer)


@pytest.mark.slow  # two hands' step compiles about twice as long as the one-hand test above
def test_warm_up_fills_the_expert_buffer_then_training_updates_every_hand(two_hands):
    """The test above over two hands in one program: each hand's rows reach the rings, and the
    IK hand (a) beside the learned one has no adapter parameters and logs no adapter terms."""
    state, metrics = warm_up_train_and_transfer(two_hands)
    assert state.hands[two_hands.hand_names.index("a")].adapter == {}  # hand a: the IK adapter
    assert not any(k.startswith("a/") for k in metrics)


def test_distinct_leaves_copies_an_array_met_twice_so_a_state_can_be_donated():
    x, y = jnp.arange(3.0), jnp.ones(2)
    tree = distinct_leaves({"critic": x, "target": x, "other": y})
    assert tree["critic"] is x and tree["other"] is y and tree["target"] is not x
    np.testing.assert_array_equal(np.asarray(tree["target"]), np.asarray(x))
    donate = jax.jit(lambda t: jax.tree.map(lambda a: a + 1, t), donate_argnums=0)
    with pytest.raises(Exception, match="donate the same buffer twice"):
        z = jnp.arange(4.0)
        donate({"critic": z, "target": z})  # what the step would be given without distinct_leaves
    assert float(donate(tree)["target"][2]) == 3.0
    # one array put on the device twice: two Array objects over one buffer, still copied
    zero = jnp.zeros((), jnp.int32)
    a, b = jax.device_put((zero, zero), jax.devices()[0])
    assert a is not b and a.unsafe_buffer_pointer() == b.unsafe_buffer_pointer()
    kept = distinct_leaves((a, b))
    assert kept[0] is a and kept[1].unsafe_buffer_pointer() != a.unsafe_buffer_pointer()


def test_a_stop_waits_for_its_lift_test_and_is_stored_with_the_terminal_reward():
    e = 4
    rows = Batch(
        obs=jnp.arange(e, dtype=jnp.float32)[:, None],
        action=jnp.ones((e, 2)),
        reward_g=jnp.full(e, -3.0),
        reward_c=jnp.full((e, 6), 0.5),
        done=jnp.zeros(e),
        next_obs=jnp.zeros((e, 1)),
    )
    pending = rows.replace(obs=jnp.full((e, 1), 9.0), reward_c=jnp.full((e, 6), 7.0))
    no = jnp.zeros(e, bool)
    # env 0 reaches on, env 1 stops now, env 2's earlier stop finishes its lift test, env 3 is unstable
    flags = {
        "reaching": jnp.array([True, True, False, True]),
        "terminate": jnp.array([False, True, False, False]),
        "lift_done": jnp.array([False, False, True, False]),
        "unstable": jnp.array([False, False, False, True]),
        "truncated": no,
    }
    out, keep, pend, still_open = transition_rows(rows, pending, None, flags, jnp.array([0.0, 0.0, 200.0, 0.0]), 0.99)
    assert still_open is None and out.horizon is None  # one-step rows: no open rows, no horizon
    np.testing.assert_array_equal(np.asarray(keep), [True, False, True, False])
    # env 1's stop is held with its own (s, a, R_c)
    assert float(pend.obs[1, 0]) == 1.0 and float(pend.reward_c[1, 0]) == 0.5
    # env 2: the pending row of its stop, now with the terminal R_g and done
    assert float(out.obs[2, 0]) == 9.0 and float(out.reward_g[2]) == 200.0 and float(out.done[2]) == 1.0
    assert float(out.reward_c[2, 0]) == 7.0
    # env 0: an ordinary step
    assert float(out.reward_g[0]) == -3.0 and float(out.done[0]) == 0.0


def test_the_success_bonus_goes_only_to_a_lift_test_that_succeeded_this_step():
    """terminal_reward: env 0's lift test ended in a success, env 1's in a drop, env 2 is still
    reaching (its success flag left from an earlier episode must not count), env 3 lifted
    earlier. Only env 0 gains the bonus, on top of the env's terminal R_g."""
    grasp_terminal = jnp.array([336.0, 150.0, 0.0, 0.0])  # 180 S + 1200 Q1 where the test ended
    lift_done = jnp.array([True, True, False, False])
    success = jnp.array([True, False, True, True])
    out = terminal_reward(grasp_terminal, lift_done, success, jnp.float32(300.0))
    np.testing.assert_array_equal(np.asarray(out), [636.0, 150.0, 0.0, 0.0])
    np.testing.assert_array_equal(np.asarray(terminal_reward(grasp_terminal, lift_done, success, 0.0)), grasp_terminal)


def test_a_checkpoint_continues_bit_identically(trainer, tmp_path):
    state = trainer.init(jax.random.PRNGKey(1))
    state, _ = trainer.jit_step(state, True)
    state, _ = trainer.jit_step(state, False)
    run = {"hands": list(trainer.hand_names), "config": repr(CONFIG)}
    checkpoint.write_run(tmp_path, run)
    checkpoint.save(tmp_path, state, int(state.env_steps))
    path = checkpoint.latest(tmp_path)
    assert path is not None and path.name == "2"
    checkpoint.check_run(tmp_path, run)
    restored = checkpoint.restore(path, trainer.init(jax.random.PRNGKey(5)))
    assert leaves_equal(restored, state)
    traces = len(trainer.traces)
    a, _ = trainer.jit_step(state, False)
    b, _ = trainer.jit_step(restored, False)
    assert leaves_equal(a, b)
    assert len(trainer.traces) == traces and trainer.compiles() == 1  # a restored state: no recompile
    with pytest.raises(checkpoint.CheckpointError, match="another run"):
        checkpoint.check_run(tmp_path, run | {"hands": ["a", "b"]})


def test_fit_continues_a_run_from_its_checkpoint_and_refuses_another(trainer, tmp_path):
    run = {"hands": list(trainer.hand_names), "config": repr(CONFIG)}
    first = fit(trainer, tmp_path, run, steps=3, warmup=2, seed=3, save_every=2, progress=False)
    assert int(first.env_steps) == 3 and int(first.sac.updates) == CONFIG.updates  # one training step
    assert checkpoint.latest(tmp_path).name == "3"
    more = fit(trainer, tmp_path, run, steps=4, warmup=2, seed=3, progress=False)
    assert int(more.env_steps) == 4 and int(more.sac.updates) == 2 * CONFIG.updates
    lines = (tmp_path / "log.jsonl").read_text().splitlines()
    assert len(lines) == 2 and '"env_steps": 4' in lines[-1]  # the last step of each call
    # the continued run equals one that ran straight through
    straight = fit(trainer, tmp_path / "straight", run, steps=4, warmup=2, seed=3, progress=False)
    assert leaves_equal(more, straight)
    # a wall-clock budget that has run out stops before the next step, saved where it stopped; a
    # call takes one step at least (else a run whose init outlasts the budget would never move on)
    timed = fit(trainer, tmp_path / "timed", run, steps=4, warmup=2, seed=3, progress=False, seconds=0.0)
    assert int(timed.env_steps) == 1 and checkpoint.latest(tmp_path / "timed").name == "1"
    resumed = fit(trainer, tmp_path / "timed", run, steps=4, warmup=2, seed=3, progress=False)
    assert leaves_equal(resumed, straight)  # and the same command then continues it exactly
    # portable checkpoints: the networks and counters only; continuing restarts envs and rings,
    # and the expert refills its ring for `warmup` steps before training goes on
    port = fit(trainer, tmp_path / "portable", run, steps=3, warmup=2, seed=3, progress=False, portable=True)
    path = checkpoint.latest(tmp_path / "portable")
    assert checkpoint.is_portable(path) and not checkpoint.is_portable(checkpoint.latest(tmp_path))
    # everything the portable part keeps (networks, temperature, adapters, counters, key, steps)
    # comes back; the rest is the fresh state's, the target restarting as the critic
    fresh = trainer.init(jax.random.PRNGKey(9))
    restored = completed(checkpoint.restore(path, portable_part(fresh)), fresh)
    assert leaves_equal(portable_part(restored), portable_part(port))
    assert leaves_equal(restored.sac.target, port.sac.critic) and leaves_equal(
        restored.hands[0].env, fresh.hands[0].env
    )
    assert int(restored.agent.size) == 0 and int(restored.expert.size) == 0
    again = fit(trainer, tmp_path / "portable", run, steps=5, warmup=2, seed=3, progress=False, portable=True)
    assert int(again.env_steps) == 5 and int(again.sac.updates) == int(port.sac.updates)  # 3, 4: the expert's
    for part in ("actor", "critic", "log_alpha", "alpha_opt"):
        assert leaves_equal(getattr(again.sac, part), getattr(port.sac, part))
    assert leaves_equal(again.sac.target, port.sac.critic)  # the target restarts as the critic
    assert int(again.agent.size) == 0 and int(again.expert.size) > 0  # fresh rings, refilled by the expert
    # every continuation refills (5, 6: the expert's), then trains (7)
    on = fit(trainer, tmp_path / "portable", run, steps=8, warmup=2, seed=3, progress=False, portable=True)
    assert int(on.sac.updates) == int(port.sac.updates) + CONFIG.updates and int(on.agent.size) > 0
    # transfer's form: a given policy, frozen; only the learned adapter trains (same program)
    frozen = fit(
        trainer,
        tmp_path / "transfer",
        run,
        steps=2,
        warmup=0,
        seed=4,
        progress=False,
        actor=jax.device_get(more.sac.actor),
        learn_policy=False,
    )
    assert leaves_equal(frozen.sac.actor, more.sac.actor) and int(frozen.sac.updates) == 0
    assert int(frozen.agent.size) == 0
    fresh = trainer.init(jax.random.PRNGKey(4))
    assert not leaves_equal(frozen.hands[0].adapter, fresh.hands[0].adapter)  # hand b's learned adapter
    assert trainer.compiles() == 1  # fresh, restored, loaded and stepped states: one program
    with pytest.raises(checkpoint.CheckpointError, match="not of this trainer's network"):
        fit(
            trainer,
            tmp_path / "other",
            run,
            steps=1,
            warmup=0,
            progress=False,
            actor=jax.tree.map(lambda x: x[..., :1], more.sac.actor),
        )
    with pytest.raises(checkpoint.CheckpointError, match="another run"):
        fit(trainer, tmp_path, run | {"hands": ["a", "b"]}, steps=5, warmup=2, progress=False)


@pytest.mark.slow  # five greedy evaluations of up to 200 steps: tens of minutes on 2 CPU cores
def test_validation_is_logged_apart_compiles_once_and_leaves_training_as_it_was(two_hands, objects, tmp_path):  # noqa: F811
    """validate_every 2 over 4 steps: a validation line after the training line of steps 2 and 4
    (greedy success per hand and overall on every object x 3 poses, its seconds), the training
    lines and the final state exactly those of the same run without validation, each hand's
    greedy policy and env step compiled at most once for both, and the scores those of
    env.evaluate on the validation poses."""
    from xhand_mjx.env import evaluate as evaluation
    from xhand_mjx.env import poses
    from xhand_mjx.learn.curve import read_log, read_validation

    trainer = two_hands
    run = {"hands": list(trainer.hand_names), "config": repr(CONFIG)}
    plain = fit(trainer, tmp_path / "plain", run, steps=4, warmup=2, seed=3, log_every=1, progress=False)
    policies = evaluation.jit_policy.cache_info().misses
    env_steps = {name: env.jit_step._cache_size() for name, env in trainer.envs.items()}
    checked = fit(
        trainer, tmp_path / "checked", run, steps=4, warmup=2, seed=3, log_every=1, progress=False, validate_every=2
    )
    assert leaves_equal(checked, plain)  # the key, the envs, the rings, the networks: untouched
    untimed = lambda rows: [
        {k: v for k, v in r.items() if k not in ("call_seconds", "validation_seconds")} for r in rows
    ]
    trained = read_log(tmp_path / "checked" / "log.jsonl")
    assert untimed(trained) == untimed(read_log(tmp_path / "plain" / "log.jsonl"))
    kinds = [
        "validation" if "validation/success" in json.loads(line) else "train"
        for line in (tmp_path / "checked" / "log.jsonl").read_text().splitlines()
    ]
    assert kinds == ["train", "train", "validation", "train", "train", "validation"]
    checks = read_validation(tmp_path / "checked" / "log.jsonl")
    assert [c["env_steps"] for c in checks] == [2, 4]
    for check in checks:
        assert set(check) == {
            "env_steps",
            "validation/success",
            "validation/a/success",
            "validation/b/success",
            "validation/episodes",
            "validation/seconds",
            "call_seconds",
        }
        assert check["validation/episodes"] == 2 * len(objects) * 3
        assert 0.0 <= check["validation/a/success"] <= 1.0 and 0.0 <= check["validation/b/success"] <= 1.0
        np.testing.assert_allclose(
            check["validation/success"], (check["validation/a/success"] + check["validation/b/success"]) / 2
        )
    # validation time is counted apart: the training lines after a validation hold it, within
    # their call_seconds
    first = checks[0]["validation/seconds"]
    assert [t["validation_seconds"] for t in trained] == [0.0, 0.0, first, first]
    assert all(t["validation_seconds"] <= t["call_seconds"] for t in trained)
    # compiled at the first validation, reused at the second: one greedy policy per hand (the
    # trainer's), at most one new env step program per hand (the validation's batch)
    assert evaluation.jit_policy.cache_info().misses - policies <= len(trainer.hand_names)
    assert all(evaluation.jit_policy(trainer.greedy[name])._cache_size() == 1 for name in trainer.hand_names)
    assert all(env.jit_step._cache_size() - env_steps[name] <= 1 for name, env in trainer.envs.items())
    assert trainer.compiles() == 1
    # the scores are env.evaluate's for the policy of that step on the validation poses
    latitude, longitude = poses.validation_angles()
    result = evaluate(
        trainer.envs["a"],
        trainer.greedy["a"],
        {"actor": checked.sac.actor},
        jax.random.PRNGKey(3),
        latitude=latitude,
        longitude=longitude,
        batch=evaluation.default_batch(),
    )
    assert result.success.shape == (len(objects), 3)
    assert checks[1]["validation/a/success"] == float(result.success.mean())
    with pytest.raises(ValueError, match="validate_every"):
        fit(trainer, tmp_path / "bad", run, steps=1, warmup=0, progress=False, validate_every=-1)


def test_the_saved_policy_loads_checks_and_evaluates(trainer, tmp_path):
    state = trainer.init(jax.random.PRNGKey(2))
    save(trainer, tmp_path, state, 7)
    saved = checkpoint.load_policy(tmp_path)
    assert saved.net == CONFIG.net and saved.env_steps == 7 and saved.points == 64
    assert saved.hands == ("b",) and saved.folder == tmp_path and saved.adapter_config == CONFIG.adapter
    from xhand_mjx.env.scene import PhysicsConfig

    assert PhysicsConfig(**saved.physics) == trainer.envs["b"].config.physics  # what it trained under
    assert leaves_equal(saved.actor, state.sac.actor) and list(saved.adapters) == ["b"]
    assert leaves_equal(saved.adapters["b"], state.hands[0].adapter)
    env = trainer.envs["b"]
    policy, params = trained_policy(saved, "b", env)  # auto: hand b has a learned adapter
    assert set(params) == {"actor", "adapter"}
    assert set(trained_policy(saved, "b", env, "ik")[1]) == {"actor"}  # zero-shot form
    with pytest.raises(checkpoint.CheckpointError, match="no learned adapter for a"):
        trained_policy(saved, "a", env, "learned")  # a hand the run has no adapter for
    # one greedy episode through the learned adapter: it ends (a stop, the step limit or a fault)
    result = evaluate(env, policy, params, objects=[0], latitude=[1.2], longitude=[0.0])
    assert result.success.shape == (1, 1)
    assert bool(result.stopped[0, 0] | result.truncated[0, 0] | result.unstable[0, 0])
    assert 1 <= int(result.length[0, 0]) <= env.config.rewards.max_steps
    # damaged or foreign files: clear errors
    (tmp_path / "policy.msgpack").write_bytes(b"\x00not a policy")
    with pytest.raises(checkpoint.CheckpointError, match="cannot read|does not hold"):
        checkpoint.load_policy(tmp_path)
    save(trainer, tmp_path, state, 7)
    head = json.loads((tmp_path / "policy.json").read_text())
    (tmp_path / "policy.json").write_text(json.dumps(head | {"net": head["net"] | {"width": 64}}))
    with pytest.raises(checkpoint.CheckpointError, match="does not hold the policy network"):
        checkpoint.load_policy(tmp_path)
    with pytest.raises(checkpoint.CheckpointError, match="holds no trained policy"):
        checkpoint.load_policy(tmp_path / "elsewhere")


def test_n_step_open_rows_live_in_the_state_save_restore_and_refuse_a_one_step_checkpoint(trainer, tmp_path):
    """n_step 3: every hand's open rows (2 slots per env) and the replay rows' horizon are part
    of the train state; they save and restore; a checkpoint of the one-step layout (no open
    rows, no horizon: what n_step 1 and older code write) does not restore into it but fails
    with a CheckpointError. (The step itself: learn.rows.transition_rows' tests.)"""
    import dataclasses

    three = Trainer(trainer.envs, dataclasses.replace(CONFIG, n_step=3))
    state = three.init(jax.random.PRNGKey(0))
    for hand in state.hands:
        assert hand.open_rows.rows.action.shape == (CONFIG.envs, 2, hand.pending.action.shape[-1])
        assert hand.open_rows.rows.next_obs is None and hand.open_rows.count.shape == (CONFIG.envs,)
    assert state.agent.data.horizon.shape == (CONFIG.buffer,)
    checkpoint.save(tmp_path / "three", state, 0)
    restored = checkpoint.restore(checkpoint.latest(tmp_path / "three"), jax.tree.map(jnp.zeros_like, state))
    assert leaves_equal(restored, state)
    one_step = state.replace(
        hands=tuple(h.replace(open_rows=None) for h in state.hands),
        agent=state.agent.replace(data=state.agent.data.replace(horizon=None)),
        expert=state.expert.replace(data=state.expert.data.replace(horizon=None)),
    )
    checkpoint.save(tmp_path / "one", one_step, 0)
    with pytest.raises(checkpoint.CheckpointError):
        checkpoint.restore(checkpoint.latest(tmp_path / "one"), state)
    with pytest.raises(ValueError, match="n_step"):
        Trainer(trainer.envs, dataclasses.replace(CONFIG, n_step=0))


def test_guided_starts_give_the_first_k_steps_of_each_episode_to_the_expert(trainer):
    """TrainConfig.guide_steps: per env, the expert's action while the episode has taken fewer
    than k steps, the policy's sample after; k anneals linearly to 0 over guide_anneal env steps."""
    import dataclasses

    from xhand_mjx.env.expert import expert_for, scripted_expert

    # trainers without hand b's learned adapter: it only turns the chosen action into joint
    # changes, and run op by op (as _act_hand runs here) its kinematics cost more than the rest
    plain = dataclasses.replace(CONFIG, adapters=())
    guided = Trainer(trainer.envs, dataclasses.replace(plain, guide_steps=3, guide_anneal=100))
    assert [int(guided.guide_steps(jnp.asarray(s))) for s in (0, 1, 34, 50, 67, 99, 100, 500)] == [
        3,
        3,
        2,
        2,
        1,
        1,
        0,
        0,
    ]
    assert int(Trainer(trainer.envs, dataclasses.replace(plain, guide_steps=3)).guide_steps(jnp.asarray(10**6))) == 3
    state = trainer.init(jax.random.PRNGKey(4))
    name, run = trainer.hand_names[0], state.hands[0]
    run = run.replace(env=run.env.replace(steps=jnp.array([0, 2, 3, 7], jnp.int32)))
    key = jax.random.PRNGKey(5)
    _, action, _, _, _ = guided._act_hand(name, run, state.sac.actor, key, jnp.asarray(False), jnp.asarray(3))
    env = trainer.envs[name]
    scripted = scripted_expert(run.obs, expert_for(env.hand.name), env.config.rewards)
    from xhand_mjx.learn.networks import tokens_from_obs

    sampled = trainer.sac.policy_sample(state.sac.actor, tokens_from_obs(run.obs), key)[0]
    np.testing.assert_array_equal(action[:2], scripted[:2])  # steps 0 and 2 < k = 3: the expert's
    np.testing.assert_array_equal(action[2:], sampled[2:])  # steps 3 and 7: the policy's own sample
    assert not np.allclose(scripted[2:], sampled[2:])  # (the two differ, so the check can fail)
    _, warm, _, _, _ = guided._act_hand(name, run, state.sac.actor, key, jnp.asarray(True), jnp.asarray(0))
    np.testing.assert_array_equal(warm, scripted)  # the warm-up: every env the expert's
    # expert labels (DAgger): the policy acts, and every env's label is the expert's action
    labelled = Trainer(trainer.envs, dataclasses.replace(plain, expert_labels=True))
    _, acted, _, _, label = labelled._act_hand(name, run, state.sac.actor, key, jnp.asarray(False), jnp.asarray(0))
    np.testing.assert_array_equal(acted, sampled)
    np.testing.assert_array_equal(label, scripted)


def test_an_env_gone_non_finite_is_reset_and_counted_and_poisons_nothing(trainer):
    """NaN injected into one env's physics state: that env is counted unstable and reset, its
    rows never reach the replay, and the networks stay finite through the next updates."""
    state = trainer.init(jax.random.PRNGKey(7))
    for k in range(4):
        state, _ = trainer.jit_step(state, k < 2)
    run = state.hands[0]
    data = run.env.data
    poisoned = data.replace(qvel=data.qvel.at[1].set(jnp.nan), qpos=data.qpos.at[1, 0].set(jnp.nan))
    state = state.replace(hands=(run.replace(env=run.env.replace(data=poisoned)), *state.hands[1:]))
    before = int(state.hands[0].unstable)
    for _ in range(3):
        state, metrics = trainer.jit_step(state, False)
    assert int(state.hands[0].unstable) == before + 1  # counted once, then reset
    assert np.isfinite(np.asarray(state.hands[0].env.data.qpos)).all()  # the reset env is whole again
    for ring in (state.agent, state.expert):
        for leaf in jax.tree.leaves(ring.data):
            assert np.isfinite(np.asarray(leaf)[: int(ring.size)]).all()
    for params in (state.sac.actor, state.sac.critic, state.sac.target):
        assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree.leaves(params))
    assert all(np.isfinite(float(v)) for v in metrics.values())
    assert len(trainer.traces) == 1  # the module's one program


def test_a_run_killed_mid_save_continues_from_its_last_whole_checkpoint(trainer, tmp_path):
    """What a kill leaves: a checkpoint whose orbax folder was never renamed into place (its
    marker and orbax's temporary folder only), log lines past the last whole checkpoint and one
    cut off mid-write. The same call continues from the last whole checkpoint with a clean log,
    and its state and log lines equal a run that was never interrupted."""
    import shutil

    run = {"hands": list(trainer.hand_names), "config": repr(CONFIG)}
    fit(trainer, tmp_path / "killed", run, steps=3, warmup=2, seed=3, save_every=2, log_every=1, progress=False)
    folder = tmp_path / "killed"
    shutil.rmtree(folder / "checkpoints" / "3")  # the save at 3 was cut before orbax's rename
    (folder / "checkpoints" / "3.orbax-checkpoint-tmp-1766370000").mkdir()
    with (folder / "log.jsonl").open("a") as log:
        log.write('{"env_steps": 4, "updates": 2, "exp')  # a line cut mid-write
    assert checkpoint.latest(folder).name == "2"
    resumed = fit(trainer, folder, run, steps=4, warmup=2, seed=3, log_every=1, progress=False)
    straight = fit(trainer, tmp_path / "straight", run, steps=4, warmup=2, seed=3, log_every=1, progress=False)
    assert leaves_equal(resumed, straight)
    lines = [json.loads(line) for line in (folder / "log.jsonl").read_text().splitlines()]
    assert [line["env_steps"] for line in lines] == [1, 2, 3, 4]
    want = [json.loads(line) for line in (tmp_path / "straight" / "log.jsonl").read_text().splitlines()]
    for got, ref in zip(lines, want, strict=True):
        assert {k: v for k, v in got.items() if k != "call_seconds"} == {
            k: v for k, v in ref.items() if k != "call_seconds"
        }
    assert checkpoint.latest(folder).name == "4"


def test_a_failed_expert_episode_leaves_the_expert_ring_draw(trainer):
    """expert_successes_only: rows carry their episode's id; two envs truncated at the step
    limit (failed episodes) take their rows out of the draw, the just-stored ones included,
    while the rows of episodes still running stay; the restarted envs get new ids."""
    from xhand_mjx.learn import replay

    state = trainer.init(jax.random.PRNGKey(11))
    ids = [np.asarray(h.episode_id) for h in state.hands]
    stride = len(trainer.hand_names) * CONFIG.envs  # the ids of all hands' envs
    assert sorted(np.concatenate(ids).tolist()) == list(range(stride))  # unique over the hands
    for _ in range(2):
        state, _ = trainer.jit_step(state, True)
    assert int(state.expert.size) == 2 * stride and int(replay.drawable(state.expert)) == 2 * stride
    run = state.hands[0]
    limit = trainer.envs[trainer.hand_names[0]].config.rewards.max_steps
    steps = run.env.steps.at[:2].set(limit - 1)  # the first hand's envs 0 and 1 hit the step limit next step
    state = state.replace(hands=(run.replace(env=run.env.replace(steps=steps)), *state.hands[1:]))
    state, _ = trainer.jit_step(state, True)
    rows = 3 * stride
    assert int(state.expert.size) == rows  # all of this step's rows were written ...
    assert int(replay.drawable(state.expert)) == rows - 2 * 3  # ... and the two episodes' 3 rows each dropped
    dropped = ~np.asarray(state.expert.valid[:rows])
    assert set(np.asarray(state.expert.tag[:rows])[dropped].tolist()) == {int(ids[0][0]), int(ids[0][1])}
    new = np.asarray(state.hands[0].episode_id)
    np.testing.assert_array_equal(new[:2], ids[0][:2] + stride)  # restarted: new ids
    np.testing.assert_array_equal(new[2:], ids[0][2:])
    assert len(trainer.traces) == 1


def test_the_imitation_weight_falls_linearly_to_zero_at_bc_anneal():
    """Recipe.imitation_weight: W (1 - t / bc_anneal), clipped at 0; bc_anneal 0 keeps W."""
    sac = dataclasses.replace(CONFIG.sac, bc_weight=2.0)
    annealed = Recipe.of(dataclasses.replace(CONFIG, sac=sac, bc_anneal=100))
    kept = Recipe.of(dataclasses.replace(CONFIG, sac=sac))
    for t, w in ((0, 2.0), (25, 1.5), (99, 0.02), (100, 0.0), (250, 0.0)):
        np.testing.assert_allclose(float(annealed.imitation_weight(jnp.asarray(t, jnp.int32))), w, atol=1e-6)
        assert float(kept.imitation_weight(jnp.asarray(t, jnp.int32))) == 2.0


def test_the_q_filter_applies_from_its_env_step():
    """Recipe.q_filter_at: off unless imitation_q_filter, then from imitation_q_filter_from on."""
    late = Recipe.of(dataclasses.replace(CONFIG, imitation_q_filter=True, imitation_q_filter_from=100))
    at_once = Recipe.of(dataclasses.replace(CONFIG, imitation_q_filter=True))
    off = Recipe.of(dataclasses.replace(CONFIG, imitation_q_filter_from=100))
    for t, applies in ((0, False), (99, False), (100, True), (250, True)):
        step = jnp.asarray(t, jnp.int32)
        assert bool(late.q_filter_at(step)) is applies
        assert bool(at_once.q_filter_at(step)) and not bool(off.q_filter_at(step))


# last in the module: it clears JAX's in-memory caches, so the trainer's compiled step would be
# traced again by any test after it
def test_recipes_that_differ_only_in_their_traced_knobs_lower_to_one_program(trainer):
    """The imitation weight and its annealing, the expert share, the labels' rule, the success bonus, the acting
    noise, the entropy target's scale and the imitation's Q-filter enter the step as traced values (train_state.Recipe):
    trainers of such recipes lower to the same program text, the persistent compilation cache's
    key, so a run after the first compiles nothing. The hand without its learned adapter keeps
    the tracing short. Each lowering starts from empty JAX caches, as a fresh process does: a
    trace reuses the traces of jitted functions already made in the process (env/reset.py's
    kinematics, GraspEnv's observation), and which calls share one lowered function follows."""
    one_hand = dataclasses.replace(CONFIG, adapters=())
    env = {"b": trainer.envs["b"]}
    state = Trainer(env, one_hand).init(jax.random.PRNGKey(0))
    flags = (jnp.asarray(False), jnp.asarray(True))

    def program(config):
        jax.clear_caches()
        t = Trainer(env, config)
        return jax.jit(t.step).lower(state, *flags, t.recipe).as_text()

    base = program(one_hand)
    recipe = dataclasses.replace(
        one_hand,
        expert_fraction=0.5,
        imitate_labels=False,
        success_bonus=300.0,
        explore_std=0.5,
        bc_anneal=500,
        imitation_q_filter=True,
        imitation_q_filter_from=1000,
        sac=dataclasses.replace(CONFIG.sac, bc_weight=10.0, entropy_scale=0.5),
    )
    assert program(recipe) == base
    # the compared text holds the config's constants (the discount 0.99): a baked knob would show
    assert "dense<9.900000e-01>" in base and len(base) > 100_000
