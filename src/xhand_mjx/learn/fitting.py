"""A trainer run in a run folder: `fit` (steps, log.jsonl, checkpoints, continuation, a
wall-clock budget), `validate` (the greedy policy on the validation grid), the portable part of
a training state, and what identifies a run so that a folder is only continued by the same run.
"""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from xhand_mjx.env import poses
from xhand_mjx.learn.train_state import TrainConfig, TrainState, distinct_leaves

if TYPE_CHECKING:
    from xhand_mjx.learn.train import Trainer  # (it runs fit: imported only for the annotations)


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
    for name, hand in zip(trainer.hand_names, state.hands, strict=True):
        params = {"actor": state.sac.actor} | ({"adapter": hand.adapter} if name in trainer.adapters else {})
        params = jax.device_put(params, jax.devices()[0])  # the evaluation runs on one device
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
    continues on the next call (each call takes one step at least). `portable`: checkpoints of
    `portable_part(state)` only (a few MB at any size, so that a run moves between machines);
    continuing from one restarts the envs and the replay, and the first `warmup` steps after it
    are the expert's again, refilling its ring (they count as env steps; a full checkpoint saved
    during such a refill continues without the rest of it).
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
    from pathlib import Path

    from rich.progress import Progress

    if validate_every < 0:
        raise ValueError(f"validate_every must be >= 0 (0: no validation), got {validate_every}")
    folder = Path(folder)
    start = time.monotonic()  # the budget's clock: init and restore count too
    state, last, refill = _started(trainer, folder, run, seed, actor)
    done = int(state.env_steps)
    expert_until = done + warmup if refill else warmup
    end = steps
    validation_key, validating = jax.random.PRNGKey(seed), 0.0  # seconds of this call spent validating

    def write(line: dict) -> None:
        log.write(json.dumps(line) + "\n")
        log.flush()

    with (folder / "log.jsonl").open("a") as log, Progress(disable=not progress, transient=False) as bar:
        task = bar.add_task("training" if done >= expert_until else "expert warm-up", total=steps, completed=done)
        for k in range(done, steps):
            # out of time: saved below, continued next time; but each call takes one step at least,
            # so that a run whose restore and init alone outlast the budget still moves on
            if seconds is not None and k > done and time.monotonic() - start >= seconds:
                end = k
                break
            state, metrics = trainer.jit_step(state, k < expert_until, learn_policy)
            if k == done and progress:  # when the run got going: restore, init and compiles included
                jax.block_until_ready(metrics)
                bar.console.print(
                    f"first step done after {time.monotonic() - start:.1f} s (init and compiles included)"
                )
            bar.update(task, advance=1, description="training" if k + 1 >= expert_until else "expert warm-up")
            if (k + 1) % log_every == 0 or k + 1 == steps:
                seconds_so_far = time.monotonic() - start
                validated = validating if validate_every else None
                write(_training_line(trainer, state, metrics, k + 1, k < expert_until, seconds_so_far, validated))
            if validate_every and (k + 1) % validate_every == 0:
                bar.update(task, description="validating")
                line = _validation_line(trainer, state, validation_key, k + 1, start)
                validating += line["validation/seconds"]
                write(line)
            if (k + 1) % save_every == 0 and k + 1 < steps:
                save(trainer, folder, state, k + 1, portable)
    if end > done or last is None:
        save(trainer, folder, state, max(end, done), portable)
    return state


def _validation_line(trainer: Trainer, state: TrainState, key: jax.Array, env_steps: int, start: float) -> dict:
    """fit's log line of one validation: the greedy scores (`validate`), its seconds and the
    call's so far (`start`: the call's monotonic clock)."""
    began = time.monotonic()
    scores = validate(trainer, state, key)
    took = time.monotonic() - began
    call_seconds = round(time.monotonic() - start, 2)
    return {"env_steps": env_steps, **scores, "validation/seconds": round(took, 2), "call_seconds": call_seconds}


def _started(trainer: Trainer, folder, run: dict, seed: int, actor):
    """(state, newest checkpoint or None, whether it is portable) that fit starts from: a fresh
    state in a new run folder (run.json written), else the newest checkpoint's restored (a
    portable one completed with fresh envs and rings) and log.jsonl trimmed to it; `actor`, when
    given, replaces the fresh state's policy parameters."""
    from xhand_mjx.learn import checkpoint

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
        # committed like the rest (loaded parameters are host arrays: another compile otherwise),
        # and copied: the step donates its state, which must not delete the caller's arrays
        actor = jax.tree.map(jnp.array, actor)
        state = trainer.place(state.replace(sac=state.sac.replace(actor=actor)))
    if last is None:
        checkpoint.write_run(folder, run)
    elif refill:
        state = trainer.place(completed(checkpoint.restore(last, portable_part(state)), state))
    else:
        state = trainer.place(checkpoint.restore(last, state))
    if last is not None:
        trim_log(folder / "log.jsonl", int(state.env_steps))
    return distinct_leaves(state), last, refill  # the step donates it: each buffer once


def _training_line(
    trainer: Trainer,
    state: TrainState,
    metrics: dict,
    env_steps: int,
    expert: bool,
    seconds: float,
    validation_seconds: float | None,
) -> dict:
    """A training line of log.jsonl: counts, the step's metrics and every hand's episodes.
    `seconds`: this call's so far, compile included; `validation_seconds`: the part of them
    spent validating (None: the run does not validate, and the line has no such key)."""
    line = {
        "env_steps": env_steps,
        "updates": int(state.sac.updates),
        "expert": expert,
        "call_seconds": round(seconds, 2),
        "agent_rows": int(jnp.sum(state.agent.size)),
        "expert_rows": int(jnp.sum(state.expert.size)),
    }
    if validation_seconds is not None:
        line["validation_seconds"] = round(validation_seconds, 2)  # within call_seconds
    line |= {m: float(v) for m, v in metrics.items()}
    for name, hand in zip(trainer.hand_names, state.hands, strict=True):
        line |= {
            f"{name}/episodes": int(hand.episodes),
            f"{name}/successes": int(hand.successes),
            f"{name}/unstable": int(hand.unstable),
        }
    return line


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
    adapters = {n: h.adapter for n, h in zip(trainer.hand_names, state.hands, strict=True) if n in trainer.adapters}
    env_config = next(iter(trainer.envs.values())).config
    checkpoint.save_policy(
        folder,
        trainer.config.net,
        state.sac.actor,
        adapters,
        {
            "env_steps": int(steps),
            "hands": list(trainer.hand_names),
            "points": env_config.ibs.n_points,
            "physics": dataclasses.asdict(env_config.physics),  # what the policy trained under
            "adapter": dataclasses.asdict(trainer.config.adapter),
        },
    )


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
