"""Where a train step's time goes: the env step alone against the whole train step, and the
parts between them, each in its own jitted program at the train run's sizes.

    python experiments/bench/train_step_split.py --hand shadow --objects cube_5,box_6x4x2 --envs 512 \
        --points 1024 --batch 1024 --updates 4 --buffer 50000 --set train.n_step=3 \
        --variant labels=train.expert_labels=true --variant small_ring=train.buffer=1024,train.expert_buffer=1024

On a GPU (H100/H200) the env step at 512 envs was measured near 35 ms, while `xhand train`'s
step at those sizes took 220 ms in its warm-up (no updates) and 256 ms training
(experiments/results/gpu_dagger_nvidia_h200.md): this finds which part takes the rest.
Rows, per program: compile (with the first run) and seconds per call, repeated `--repeats`
times after one warm call.

- `env.step`: `GraspEnv.jit_step` with a fixed action (no env stops).
- `env.observe`: the IBS and the observation of every env (part of the env step).
- `env.reset_where`: `--reset-capacity` envs restarted (clearance search, first observation).
- `scripted_expert`: the hand's expert on the current observations.
- `train step (warm-up)` / `train step (training)`: `Trainer.jit_step` with expert True / False,
  for the base TrainConfig and for each `--variant NAME=train.key=value,...`.
- `--devices 1,2`: the train steps once per device count, the run's shards the largest count
  (learn.sharding: the same numbers on each), with the scaling efficiency t_1 / (D t_D).

Writes a markdown table to --out (default experiments/results/train_step_split_<device>.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import sys
import time
from pathlib import Path

# experiments/ on the path (whether run from the repo root or from this folder): the helpers the
# scripts share are in experiments/common.py
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import common
import jax
import jax.numpy as jnp

from xhand_mjx import compile_cache, hands, overrides
from xhand_mjx.env import poses
from xhand_mjx.env.actions import ACTION_DIM, STOP
from xhand_mjx.env.core import GraspEnv
from xhand_mjx.env.expert import expert_for, scripted_expert
from xhand_mjx.env.state import train_env_config
from xhand_mjx.learn.train import TrainConfig, Trainer
from xhand_mjx.objects.prepare import prepare_builtin

REPO = Path(__file__).resolve().parents[2]  # the repo root: experiments/<room>/<script>.py


def timed(fn, *args, repeats: int) -> tuple[float, float]:
    """(compile + first call s, s per call after it) of a jitted fn (common.timed)."""
    return common.timed(fn, *args, repeats=repeats)[:2]


def env_parts(env: GraspEnv, envs: int, capacity: int, repeats: int) -> list[tuple[str, float, float]]:
    """The env's own programs at `envs` envs: step, observe, reset_where, the scripted expert."""
    key = jax.random.PRNGKey(0)
    obj = jnp.arange(envs, dtype=jnp.int32) % len(env.object_names)
    lat, lon, radius, roll = poses.random_angles(key, obj.shape)
    state, obs = env.jit_init(env.library, key, obj, lat, lon, radius, roll)
    action = jnp.zeros((envs, ACTION_DIM)).at[:, STOP].set(-1.0)  # nobody stops: every env reaches
    rows = [("env.step", *timed(env.jit_step, env.library, state, action, repeats=repeats))]
    observe = jax.jit(jax.vmap(env.observe, in_axes=(None, 0, 0, 0)))
    keys = jax.random.split(key, envs)
    rows.append(("env.observe", *timed(observe, env.library, obj, state.data, keys, repeats=repeats)))
    reset = jax.jit(env.reset_where, static_argnums=5)
    everyone = jnp.ones(envs, bool)
    rows.append(
        (
            f"env.reset_where ({capacity} envs)",
            *timed(reset, env.library, state, obs, everyone, key, capacity, repeats=repeats),
        )
    )
    expert = jax.jit(lambda o: scripted_expert(o, expert_for(env.hand.name), env.config.rewards))
    rows.append(("scripted_expert", *timed(expert, obs, repeats=repeats)))
    return rows


def train_parts(
    env: GraspEnv, config: TrainConfig, name: str, repeats: int, devices: int = 1
) -> list[tuple[str, float, float]]:
    """The whole train step, warm-up (the expert acts, no updates) and training, after a warm-up
    long enough to fill the expert ring with a batch, on `devices` devices."""
    trainer = Trainer({env.hand.name: env}, config, devices)
    if devices > 1:
        name = f"{name}, {devices} devices"
    state = trainer.init(jax.random.PRNGKey(1), pretrain_adapters=False)
    t0 = time.perf_counter()
    state, _ = jax.block_until_ready(trainer.jit_step(state, True))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(repeats):
        state, _ = trainer.jit_step(state, True)
    jax.block_until_ready(state)
    warm = (time.perf_counter() - t0) / repeats
    state, _ = jax.block_until_ready(trainer.jit_step(state, False))  # the first update (same program)
    t0 = time.perf_counter()
    for _ in range(repeats):
        state, _ = trainer.jit_step(state, False)
    jax.block_until_ready(state)
    training = (time.perf_counter() - t0) / repeats
    return [(f"train step, warm-up [{name}]", first, warm), (f"train step, training [{name}]", float("nan"), training)]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    common.train_step_arguments(p)
    p.add_argument("--updates", type=int, default=1)
    p.add_argument("--buffer", type=int, default=2048)
    p.add_argument("--reset-capacity", type=int, default=32)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        help="train.key=value of the base config, or env.key=value of the env",
    )
    p.add_argument("--variant", action="append", default=[], help="NAME=train.key=value,... on top of the base")
    p.add_argument("--no-env-parts", action="store_true", help="only the train steps")
    p.add_argument("--devices", default="1", help="comma-separated device counts of the train steps")
    p.add_argument("--out", type=Path)
    args = p.parse_args()
    compile_cache.enable()
    device = jax.devices()[0].device_kind
    names = tuple(args.objects.split(","))
    objects = prepare_builtin(names=names, progress=False)
    env_sets = [s for s in args.sets if s.startswith("env.")]  # e.g. env.physics.max_contact_points=32
    env_config = overrides.apply_all({"env": train_env_config(args.points)}, env_sets)["env"]
    env = GraspEnv(hands.load(args.hand), objects, env_config)
    base = TrainConfig(
        envs=args.envs,
        batch=args.batch,
        updates=args.updates,
        buffer=args.buffer,
        expert_buffer=args.buffer,
        reset_capacity=args.reset_capacity,
    )
    counts = [int(d) for d in args.devices.split(",")]
    base = dataclasses.replace(base, shards=max(counts))  # the same shards, so the same numbers, on each
    base = overrides.apply_all({"train": base}, [s for s in args.sets if not s.startswith("env.")])["train"]
    rows = [] if args.no_env_parts else env_parts(env, args.envs, base.reset_capacity, args.repeats)
    for r in rows:
        print(f"{r[0]}: first {r[1]:.1f} s, {1e3 * r[2]:.1f} ms per call", flush=True)
    variants = [("base", base)]
    for v in args.variant:
        label, _, items = v.partition("=")
        variants.append((label, overrides.apply_all({"train": base}, items.split(","))["train"]))
    scaling = []
    for label, config in variants:
        per_count = {}
        for d in counts:
            parts = train_parts(env, config, label, args.repeats, d)
            per_count[d] = parts[1][2]  # the training step's s per call
            for r in parts:
                rows.append(r)
                print(f"{r[0]}: first {r[1]:.1f} s, {1e3 * r[2]:.1f} ms per call", flush=True)
        scaling += [(label, d, per_count[counts[0]] * counts[0] / (d * t)) for d, t in per_count.items()]
    out = args.out or REPO / "experiments" / "results" / f"train_step_split_{device.lower().replace(' ', '_')}.md"
    lines = [
        f"# Where a train step's time goes: {device}",
        "",
        f"- date: {datetime.date.today()}; jax {jax.__version__}; `python experiments/bench/train_step_split.py "
        + " ".join(f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if v not in (None, [], False))
        + "`",
        (
            f"- {args.hand}, objects {args.objects}, {args.envs} envs, N {args.points}; the base config's settings"
            f" that differ from TrainConfig(): {' '.join(overrides.changed(base, TrainConfig())) or 'none'}"
        ),
        "",
        "| program | compile + first call (s) | per call (ms) |",
        "|---|---|---|",
        *(f"| {n} | {f:.1f} | {1e3 * s:.1f} |" for n, f, s in rows),
        "",
    ]
    if len(counts) > 1:
        lines += [
            f"Scaling of the training step over devices (efficiency t_{counts[0]} {counts[0]} / (D t_D)):",
            "",
            "| config | devices | efficiency |",
            "|---|---|---|",
            *(f"| {label} | {d} | {e:.2f} |" for label, d, e in scaling),
            "",
        ]
    out.write_text("\n".join(lines))
    print(f"written to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
