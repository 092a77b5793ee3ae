"""Benchmark: SAC gradient updates per second of the default cross-hand networks, their achieved
TFLOP/s, replay of observations against compact states, and training-time env steps per second.

    python experiments/bench/bench_learning.py                             # the issue's sizes (GPU)
    python experiments/bench/bench_learning.py --batches 32 --points 128 --buffer 512 \
        --train-hands shadow --train-envs 4 --matmul 1024                  # CPU smoke run

Four measurements, each in its own jitted program, compile time reported apart:

1. updates/s: `learn.sac.Sac.update` (networks.sac_networks) of the default NetConfig (PointNet 64-128-256, 2 layers of
   width 128, 4 heads, twin critics) on a fixed batch of B rows with N IBS points, K updates per
   call under a lax.scan (the train step's form). Half the rows have 5 fingers, half 4 (Allegro).
   Beside it the per-point MLP's forward and backward passes over the B x N points in one
   update (`point_passes`), which point_sharing=critic / all reduce.
2. TFLOP/s: the floating-point operations of one update as XLA counts them in the compiled
   program (`cost_analysis`), times updates/s; and that against the card's own rate on a square
   float32 matmul at default precision (the precision the networks run in), measured here.
3. Replay: drawing B rows of stored observations (s and s', tokens as the network reads them)
   from a ring of `--buffer` rows, against compact rows (qpos, mocap, object index and IBS key)
   whose observations are recomputed for the batch: kinematics + the IBS for s and for s'.
4. Training-time env steps/s: `learn.train.Trainer.jit_step` for `--train-hands` at
   `--train-envs` envs per hand, in training mode (policy acting, K updates of batch B), counted
   as env decision steps of all hands per second.

Writes a markdown table to --out (default experiments/results/bench_learning_<device>.md).
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
import time
from pathlib import Path

# experiments/ on the path (whether run from the repo root or from this folder): the helpers the
# scripts share are in experiments/common.py
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp
from common import net_variant, point_passes, timed, update_setup, xla_flops
from mujoco import mjx

from xhand_mjx import hands
from xhand_mjx.env import poses
from xhand_mjx.env.core import ACTION_DIM, GraspEnv, train_env_config
from xhand_mjx.env.scene import env_model
from xhand_mjx.learn import replay
from xhand_mjx.learn.networks import tokens_from_obs
from xhand_mjx.learn.sac import Batch
from xhand_mjx.learn.train import TrainConfig, Trainer
from xhand_mjx.objects.prepare import prepare_builtin

REPO = Path(__file__).resolve().parents[2]  # the repo root: experiments/<room>/<script>.py


def bench_updates(batch: int, n_points: int, per_call: int, repeats: int, variant: str = "default") -> dict:
    net = net_variant(variant)
    sac, state, rows = update_setup(net, batch, n_points)
    params = sum(x.size for x in jax.tree.leaves((state.actor, state.critic)))

    @jax.jit
    def updates(state, rows, key):  # the batch an argument, as in the flop count (not a constant)
        def one(s, kk):
            s, metrics = sac.update(s, rows, kk)
            return s, metrics["critic_loss"]

        return jax.lax.scan(one, state, jax.random.split(key, per_call))

    one_update = jax.jit(sac.update)
    flops = xla_flops(one_update, state, rows, jax.random.PRNGKey(1))
    passes = point_passes(sac.update, (state, rows, jax.random.PRNGKey(1)), batch, n_points, net)
    first, per, _ = timed(updates, state, rows, jax.random.PRNGKey(2), repeats=repeats)
    return {
        "variant": variant,
        "batch": batch,
        "N": n_points,
        "params": params,
        "updates_per_s": per_call / per,
        "update_ms": per / per_call * 1e3,
        "gflop_per_update": flops / 1e9,
        "tflops": flops * per_call / per / 1e12,
        "compile_s": first,
        "point_passes": passes,
    }


def bench_matmul(n: int, repeats: int) -> float:
    """The device's float32 matmul rate at default precision, TFLOP/s (an n x n product)."""
    a = jax.random.normal(jax.random.PRNGKey(0), (n, n), jnp.float32)
    mm = jax.jit(lambda x: x @ x)
    _, per, _ = timed(mm, a, repeats=repeats)
    return 2 * n**3 / per / 1e12


def bench_replay(env: GraspEnv, batch: int, n_points: int, buffer_rows: int, repeats: int) -> dict:
    """Stored observations against recomputed ones, for one sampled batch of B (s, s') pairs."""
    obj = jnp.arange(batch) % len(env.object_names)
    lat, lon, radius, roll = poses.random_angles(jax.random.PRNGKey(0), (batch,))
    state, obs = env.jit_init(env.library, jax.random.PRNGKey(1), obj, lat, lon, radius, roll)
    row = jax.tree.map(lambda x: x[0], tokens_from_obs(obs))
    example = Batch(
        obs=row,
        action=jnp.zeros(ACTION_DIM),
        reward_g=jnp.zeros(()),
        reward_c=jnp.zeros(6),
        done=jnp.zeros(()),
        next_obs=row,
    )
    # a full ring (zeros: the gather costs the same), so draws spread over all of it
    stored = replay.init(example, buffer_rows).replace(size=jnp.int32(buffer_rows))
    row_bytes = sum(x.nbytes for x in jax.tree.leaves(example))
    sample_obs = jax.jit(lambda buf, key: replay.sample(buf, key, batch))
    obs_first, obs_per, _ = timed(sample_obs, stored, jax.random.PRNGKey(2), repeats=repeats)
    del stored

    # compact rows: what the IBS needs to be recomputed (positions, the object, the IBS key)
    data = state.data
    compact_example = {
        "qpos": data.qpos[0],
        "mocap_pos": data.mocap_pos[0],
        "mocap_quat": data.mocap_quat[0],
        "obj": obj[0],
        "key": state.key[0],
    }
    compact_example = {
        "s": compact_example,
        "next": compact_example,
        "action": jnp.zeros(ACTION_DIM),
        "reward_g": jnp.zeros(()),
        "reward_c": jnp.zeros(6),
        "done": jnp.zeros(()),
    }
    compact_bytes = sum(x.nbytes for x in jax.tree.leaves(compact_example))
    compact = replay.init(compact_example, buffer_rows)

    def observe_one(library, c):
        model = env_model(library.model, env.scene.per_object, c["obj"])
        d = mjx.make_data(model, impl="jax").replace(
            qpos=c["qpos"], mocap_pos=c["mocap_pos"], mocap_quat=c["mocap_quat"]
        )
        return env.observe(library, c["obj"], mjx.kinematics(model, d), c["key"])

    def sample_compact(library, buf, key):
        rows = replay.sample(buf, key, batch)
        see = jax.vmap(observe_one, in_axes=(None, 0))
        return tokens_from_obs(see(library, rows["s"])), tokens_from_obs(see(library, rows["next"]))

    # the compact ring holds zeros; fill it with the real start states so that the IBS runs on
    # real scenes (the cost of the IBS depends on the geometry)
    first_rows = {
        "qpos": data.qpos,
        "mocap_pos": data.mocap_pos,
        "mocap_quat": data.mocap_quat,
        "obj": obj,
        "key": state.key,
    }
    fill = {
        "s": first_rows,
        "next": first_rows,
        "action": jnp.zeros((batch, ACTION_DIM)),
        "reward_g": jnp.zeros(batch),
        "reward_c": jnp.zeros((batch, 6)),
        "done": jnp.zeros(batch),
    }
    compact = replay.add(compact, jax.tree.map(lambda x: x[: min(batch, buffer_rows)], fill))
    sample_c = jax.jit(sample_compact)
    c_first, c_per, _ = timed(sample_c, env.library, compact, jax.random.PRNGKey(3), repeats=repeats)
    return {
        "hand": env.hand.name,
        "batch": batch,
        "N": n_points,
        "buffer_rows": buffer_rows,
        "obs_row_kB": row_bytes / 1e3,
        "compact_row_kB": compact_bytes / 1e3,
        "obs_sample_ms": obs_per * 1e3,
        "compact_sample_ms": c_per * 1e3,
        "compile_s": {"obs": obs_first, "compact": c_first},
    }


def bench_train(train_envs: dict, envs: int, batch: int, updates: int, repeats: int) -> dict:
    trainer = Trainer(
        train_envs,
        TrainConfig(
            envs=envs, batch=batch, updates=updates, buffer=max(4 * batch, 1024), expert_buffer=max(4 * batch, 1024)
        ),
    )
    state = trainer.init(jax.random.PRNGKey(0))
    first = time.perf_counter()  # compiles (one program for both flags); expert rows for the sampler
    state, _ = jax.block_until_ready(trainer.jit_step(state, True))
    first = time.perf_counter() - first
    t0 = time.perf_counter()
    for _ in range(repeats):
        state, _ = trainer.jit_step(state, False)
    jax.block_until_ready(state)
    per = (time.perf_counter() - t0) / repeats
    return {
        "hands": list(train_envs),
        "envs_per_hand": envs,
        "batch": batch,
        "updates_per_step": updates,
        "env_steps_per_s": len(train_envs) * envs / per,
        "step_ms": per * 1e3,
        "compile_s": first,
    }


def write_table(out: Path, device: str, matmul: float, upd: list, rep: list, train: list) -> None:
    lines = [
        f"# Learning benchmark ({device})",
        "",
        (
            f"- date {datetime.date.today()}, jax {jax.__version__}, device {device}; command "
            f"`python experiments/bench/bench_learning.py {' '.join(sys.argv[1:])}`"
        ),
        f"- the device's float32 matmul at default precision: {matmul:.2f} TFLOP/s (measured here)",
        "",
        "## SAC updates (default networks)",
        "",
        (
            "| variant | batch | N | parameters | point passes fwd/bwd | updates/s | ms/update | GFLOP/update (XLA) "
            "| TFLOP/s | share of matmul | compile s |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in upd:
        fwd, bwd = r["point_passes"]
        lines.append(
            f"| {r['variant']} | {r['batch']} | {r['N']} | {r['params']:,} | {fwd}/{bwd} "
            f"| {r['updates_per_s']:,.1f} | {r['update_ms']:.2f} | {r['gflop_per_update']:.1f} "
            f"| {r['tflops']:.2f} | {r['tflops'] / matmul:.0%} | {r['compile_s']:.0f} |"
        )
    if rep:
        lines += [
            "",
            "## Replay: stored observations vs compact states (IBS recomputed)",
            "",
            ("| hand | batch | N | ring rows | obs row kB | compact row kB | draw obs ms | draw compact + IBS ms |"),
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in rep:
            lines.append(
                f"| {r['hand']} | {r['batch']} | {r['N']} | {r['buffer_rows']:,} | {r['obs_row_kB']:.1f} "
                f"| {r['compact_row_kB']:.2f} | {r['obs_sample_ms']:.2f} | {r['compact_sample_ms']:.2f} |"
            )
    if train:
        lines += [
            "",
            "## Training step (env step of every hand + K updates)",
            "",
            "| hands | envs per hand | batch | K | env steps/s | ms/step | compile + first step s |",
            "|---|---|---|---|---|---|---|",
        ]
        for r in train:
            lines.append(
                f"| {'+'.join(r['hands'])} | {r['envs_per_hand']} | {r['batch']} | {r['updates_per_step']} "
                f"| {r['env_steps_per_s']:,.0f} | {r['step_ms']:.1f} | {r['compile_s']:.0f} |"
            )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batches", default="256,1024")
    ap.add_argument("--points", type=int, default=1024)
    ap.add_argument(
        "--variants",
        default="default",
        help="comma-separated NetConfig variants for the update timing: 'default' or "
        "'field=value+field=value', e.g. default,pool_grad=autodiff,point_dtype=bfloat16",
    )
    ap.add_argument("--per-call", type=int, default=10, help="updates per jitted call (a lax.scan)")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--matmul", type=int, default=8192, help="side of the square matmul that rates the device")
    ap.add_argument("--buffer", type=int, default=100_000, help="replay ring rows for the replay comparison (0: skip)")
    ap.add_argument("--replay-hand", default="shadow")
    ap.add_argument("--objects", default="box_14x5x3,cylinder_r2.5_h6,mug")
    ap.add_argument("--train-hands", default="shadow,allegro", help="hands of the train-step timing ('' to skip)")
    ap.add_argument("--train-envs", type=int, default=1024)
    ap.add_argument("--train-updates", type=int, default=1)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    dev = jax.devices()[0]
    device = dev.device_kind if dev.platform != "cpu" else "CPU"
    out = args.out or REPO / "experiments" / "results" / f"bench_learning_{device.lower().replace(' ', '_')}.md"
    matmul = bench_matmul(args.matmul, args.repeats)
    print(json.dumps({"matmul_tflops": matmul}), flush=True)
    upd, rep, train = [], [], []
    batches = [int(b) for b in args.batches.split(",")]
    for variant in args.variants.split(","):
        for b in batches:
            upd.append(bench_updates(b, args.points, args.per_call, args.repeats, variant))
            print(json.dumps(upd[-1]), flush=True)
            write_table(out, device, matmul, upd, rep, train)
    if args.buffer > 0 or args.train_hands:  # the env measurements (the update timings above need no objects)
        objects = prepare_builtin(names=tuple(args.objects.split(",")), progress=False)
        cfg = train_env_config(args.points)  # xhand train's env
    if args.buffer > 0:
        env = GraspEnv(hands.load(args.replay_hand), objects, cfg)
        for b in batches:
            rep.append(bench_replay(env, b, args.points, args.buffer, args.repeats))
            print(json.dumps(rep[-1]), flush=True)
            write_table(out, device, matmul, upd, rep, train)
    if args.train_hands:
        train_envs = {h: GraspEnv(hands.load(h), objects, cfg) for h in args.train_hands.split(",")}
        train.append(bench_train(train_envs, args.train_envs, batches[-1], args.train_updates, args.repeats))
        print(json.dumps(train[-1]), flush=True)
        write_table(out, device, matmul, upd, rep, train)
    print(out.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
