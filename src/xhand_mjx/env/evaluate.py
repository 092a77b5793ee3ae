"""Batch evaluation over the paper's 8 x 3 grid of start poses (docs/method.md §12.1).

Every (object, pose) pair is one env of one batch: B objects x 24 poses. Each decision step is
the env's own compiled step (`GraspEnv.jit_step`, shared with training and the tests: one
compile per env and batch size) after the jitted policy; the loop ends as soon as every env's
episode has ended (the stop and its lift test, the step limit, or an unstable state). Once
every env has left its policy phase the IBS is skipped (env.core.step), and the tail of lift
tests costs physics only.

The policy is a function `policy(params, obs, key) -> actions (E, ACTION_DIM)`, or
`(actions, joint_changes (E, nu))` when it brings its own adapter (a learned one, learn.adapter)
in place of the env's IK adapter; `params` is any pytree (None for the scripted expert), an
argument of the compiled policy, so new parameters do not recompile it.

`batch` splits the B x 24 envs into runs of at most that many (the last one padded, so one
compile serves all): on a CPU, jax 0.10.2 can hang for good stepping 24 or more envs at once
(README, Tests), so the CPU default is `CPU_BATCH`; on a GPU all envs run in one batch.

Each episode ends in one of `OUTCOMES` (`EvalResult.outcome`), from the flags the batch already
tracks: lifted, never stopped (the step limit ended it), stopped but dropped (the lift test ran
and failed) or unstable. `EvalResult.record` is the result as JSON data, per object and per pose,
which `xhand evaluate` writes beside its table and `xhand report` reads.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from xhand_mjx.env import poses
from xhand_mjx.env.core import GraspEnv
from xhand_mjx.env.lift import DONE

CPU_BATCH = 16  # envs per run on a CPU (default_batch)

# How an episode ended, one each (EvalResult.outcome): the index is the outcome's code.
OUTCOMES = ("lifted", "never_stopped", "dropped", "unstable")
LIFTED, NEVER_STOPPED, DROPPED, UNSTABLE = range(len(OUTCOMES))
RECORD_FORMAT = 1  # version of EvalResult.record's layout; a reader refuses another


@dataclasses.dataclass
class EvalResult:
    """Per (object, pose) outcomes, host arrays of shape (B, P)."""

    names: tuple
    latitude: np.ndarray  # (P,) rad
    longitude: np.ndarray  # (P,) rad
    success: np.ndarray  # bool: the lift test succeeded
    q1: np.ndarray  # Q1 at the stop (0 where the episode did not stop)
    length: np.ndarray  # decision steps of the policy phase
    stopped: np.ndarray  # bool: the policy stopped (a lift test ran)
    truncated: np.ndarray  # bool: the step limit ended it
    unstable: np.ndarray  # bool: the state went non-finite or exploded (a failure)
    raised: np.ndarray  # bool: the start pose was raised clear of the scene
    decision_steps: int  # steps the batch ran

    def per_object_row(self, i: int) -> dict:
        """Object i's {"success": rate, "q1": mean over its stopped episodes (0 if none), "length": mean}."""
        stopped = self.stopped[i]
        return {
            "success": float(self.success[i].mean()),
            "q1": float(self.q1[i][stopped].mean()) if stopped.any() else 0.0,
            "length": float(self.length[i].mean()),
        }

    def per_object(self) -> dict:
        """name -> `per_object_row` of that object."""
        return {name: self.per_object_row(i) for i, name in enumerate(self.names)}

    def outcome(self) -> np.ndarray:
        """(B, P) int: the code in `OUTCOMES` of each episode's end. Lifted first; then unstable,
        at any step, lift test or not (the success test counts it a failure); then dropped: the
        policy stopped, the lift test ran and the object did not rise; else never stopped: the
        step limit ended the episode. One outcome per episode, so their counts sum to B x P."""
        return np.select([self.success, self.unstable, self.stopped], [LIFTED, UNSTABLE, DROPPED], NEVER_STOPPED)

    def outcome_counts(self) -> np.ndarray:
        """(B, len(OUTCOMES)) int: per object, its episodes of each outcome."""
        code = self.outcome()
        return np.stack([(code == k).sum(axis=1) for k in range(len(OUTCOMES))], axis=1)

    def record(self) -> dict:
        """The result as JSON data: the poses in degrees, and per object (a list, in the
        evaluation's order) its `per_object` summary, the episodes, stopped, truncated and raised
        counts, the outcome counts, and per pose every episode's flags, Q1, length and outcome, so
        that a reader can recompute any mean without a second run."""
        counts, code = self.outcome_counts(), self.outcome()
        objects = []
        for i, name in enumerate(self.names):
            flags = ("success", "stopped", "truncated", "unstable", "raised")
            per_pose = {k: getattr(self, k)[i].astype(bool).tolist() for k in flags}
            per_pose["q1"] = self.q1[i].astype(float).tolist()
            per_pose["length"] = self.length[i].astype(int).tolist()
            per_pose["outcome"] = [OUTCOMES[k] for k in code[i]]
            objects.append(
                {
                    "name": name,
                    **self.per_object_row(i),
                    "episodes": int(self.success.shape[1]),
                    "stopped": int(self.stopped[i].sum()),
                    "truncated": int(self.truncated[i].sum()),
                    "raised": int(self.raised[i].sum()),
                    "outcomes": {k: int(counts[i, j]) for j, k in enumerate(OUTCOMES)},
                    "poses": per_pose,
                }
            )
        return {
            "format": RECORD_FORMAT,
            "latitude_deg": np.degrees(self.latitude).astype(float).tolist(),
            "longitude_deg": np.degrees(self.longitude).astype(float).tolist(),
            "decision_steps": int(self.decision_steps),
            "objects": objects,
        }

    def table(self, title: str = "") -> str:
        """A markdown table like the paper's: success per object, then the mean."""
        lines = ([f"{title}", ""] if title else []) + [
            "| object | success | Q1 (stopped) | length | stopped | truncated | unstable | raised |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for i, name in enumerate(self.names):
            r = self.per_object_row(i)
            lines.append(
                f"| {name} | {r['success']:.1%} | {r['q1']:.3f} | {r['length']:.0f} "
                f"| {int(self.stopped[i].sum())} | {int(self.truncated[i].sum())} "
                f"| {int(self.unstable[i].sum())} | {int(self.raised[i].sum())} |"
            )
        lines.append(
            f"| **mean** | **{self.success.mean():.1%}** | | {self.length.mean():.0f} | "
            f"{int(self.stopped.sum())} | {int(self.truncated.sum())} | {int(self.unstable.sum())} "
            f"| {int(self.raised.sum())} |"
        )
        return "\n".join(lines)


def step_budget(env: GraspEnv, n_envs: int) -> int:
    """Decision steps that surely end every episode: the step limit, the lift test, and the
    Q1 waits of a batch whose envs all stop at once."""
    lift = env.config.lift
    waits = -(-n_envs // min(lift.q1_capacity, n_envs))
    return env.config.rewards.max_steps + lift.post_steps + waits + 2


@jax.jit
def _track(seen: dict, live: jax.Array, flags: dict) -> dict:
    """Outcomes seen so far, per env; `live`: the env's episode had not ended before the step."""
    return {
        "truncated": seen["truncated"] | (live & flags["truncated"]),
        "unstable": seen["unstable"] | (live & flags["unstable"]),
        "stopped": seen["stopped"] | (live & flags["terminate"]),
    }


@functools.cache
def jit_policy(policy):
    return jax.jit(policy)


def _run(env: GraspEnv, policy, params, key, obj, latitude, longitude, progress: bool, watch=None):
    k_init, key = jax.random.split(key)
    library = env.library
    state, obs = env.jit_init(library, k_init, obj, latitude, longitude, joint_noise=False)
    n = obj.shape[0]
    seen = {k: jnp.zeros(n, bool) for k in ("truncated", "unstable", "stopped")}
    act = jit_policy(policy)
    budget = step_budget(env, n)
    steps = range(budget)
    if progress:
        from rich.progress import track

        steps = track(steps, description=f"evaluating {n} episodes", transient=True)
    t = 0
    if watch is not None:
        watch(0, state, obs)
    for t in steps:
        key, k_act = jax.random.split(key)
        live = state.phase != DONE
        out = act(params, obs, k_act)
        action, joint_change = out if isinstance(out, tuple) else (out, None)
        state, obs, _, flags = env.jit_step(library, state, action, joint_change)
        seen = _track(seen, live, flags)
        if watch is not None:
            watch(t + 1, state, obs)
        if t % 8 == 7 and bool(jnp.all(state.phase == DONE)):  # a host sync every 8 steps
            break
    return {
        "success": state.success & ~seen["unstable"],
        "q1": jnp.where(seen["stopped"], state.q1, 0.0),
        "length": jnp.where(state.length > 0, state.length, state.steps),
        "raised": state.raised,
        "steps": t + 1,
        **seen,
    }


def default_batch() -> int | None:
    """Envs per run: `CPU_BATCH` on a CPU, None (all at once) on an accelerator."""
    return CPU_BATCH if jax.default_backend() == "cpu" else None


def evaluate(
    env: GraspEnv,
    policy,
    params=None,
    key=None,
    objects=None,
    latitude=None,
    longitude=None,
    progress: bool = False,
    batch: int | None = None,
    watch=None,
) -> EvalResult:
    """Run `policy` from every start pose on every object; see the module docstring.

    objects: indices (or names) into the env's library (default all); latitude, longitude:
    (P,) start poses in radians (default the 8 x 3 grid, `poses.grid_angles`); batch: envs per
    run (None: all B x P at once; the first run uses `key` itself, so a run of at most `batch`
    envs is the unsplit one). `watch(step, state, obs)`, if given, sees the batch after init
    (step 0) and after every decision step (e.g. env.film.Recorder); it needs the B x P envs in
    one run (env i is object i // P, pose i % P)."""
    key = jax.random.PRNGKey(0) if key is None else key
    if objects is None:
        objects = range(len(env.object_names))
    index = np.array([env.object_names.index(o) if isinstance(o, str) else int(o) for o in objects], np.int32)
    if latitude is None or longitude is None:
        latitude, longitude = poses.grid_angles()
    latitude, longitude = np.asarray(latitude, np.float32), np.asarray(longitude, np.float32)
    b, p = len(index), len(latitude)
    obj, lat, lon = np.repeat(index, p), np.tile(latitude, b), np.tile(longitude, b)
    n = b * p
    if batch is not None and batch < 1:
        raise ValueError(f"batch must be >= 1 or None, got {batch}")
    size = n if batch is None else min(batch, n)
    runs = -(-n // size)
    if watch is not None and runs > 1:
        raise ValueError(f"watching an evaluation needs its {n} envs in one run (batch >= {n}), got batch {batch}")
    fill = np.minimum(np.arange(runs * size), n - 1)  # the last run padded with copies of the last env
    parts = []
    for r in range(runs):
        take = fill[r * size : (r + 1) * size]
        k = key if r == 0 else jax.random.fold_in(key, r)
        if progress and runs > 1:
            print(f"run {r + 1} of {runs} ({size} envs)", flush=True)
        part = _run(
            env,
            policy,
            params,
            k,
            jnp.asarray(obj[take]),
            jnp.asarray(lat[take]),
            jnp.asarray(lon[take]),
            progress,
            watch,
        )
        parts.append({name: np.asarray(value) for name, value in part.items()})
    out = {k: np.concatenate([part[k] for part in parts])[:n] for k in parts[0] if k != "steps"}
    shaped = {
        k: out[k].reshape(b, p) for k in ("success", "q1", "length", "stopped", "truncated", "unstable", "raised")
    }
    return EvalResult(
        names=tuple(env.object_names[i] for i in index),
        latitude=latitude,
        longitude=longitude,
        decision_steps=max(int(part["steps"]) for part in parts),
        **shaped,
    )
