"""Benchmark: decision steps per second of the batched grasping env, and where the time goes.

    python experiments/bench/bench_env.py                                  # Shadow sweep (GPU)
    python experiments/bench/bench_env.py --hands allegro --batches 4096 --points 1024
    python experiments/bench/bench_env.py --batches 4 --points 256 --objects box_7x7x3   # CPU smoke run

For each (hand, batch, N): a GraspEnv over the built-in `--objects` (envs take them in turn) under
the CLI's env config (its physics and IBS; the options and `--set env.*` items change them),
envs started on random training poses, then timed over `--steps` jitted decision steps with
random actions (a_s = -1: nobody stops, so every step is a reaching step). The whole step is
timed, and apart from it the physics of the step alone (`act`: IK adapter + substeps) and the
observation alone (`observe`: the IBS); "rest" is the remainder (rewards, termination, flags).
Compile times are reported apart. Writes a markdown table to --out.
"""

from __future__ import annotations

import argparse
import dataclasses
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
from common import timed

from xhand_mjx import hands, overrides
from xhand_mjx.env import poses
from xhand_mjx.env.core import ACTION_DIM, EnvConfig, GraspEnv
from xhand_mjx.env.state import train_env_config
from xhand_mjx.objects.prepare import prepare_builtin

REPO = Path(__file__).resolve().parents[2]  # the repo root: experiments/<room>/<script>.py


def env_config(n_points: int, args) -> EnvConfig:
    """The CLI's env config at N points (env.state.train_env_config: its physics, IBS and the
    rest), with the options given here and then the `--set env.*` items on top."""
    cfg = train_env_config(n_points)
    physics = {
        k: v
        for k, v in (
            ("max_geom_pairs", args.max_geom_pairs),
            ("max_contact_points", args.max_contact_points),
            ("max_hulls", args.max_hulls),
            ("max_hull_vertices", args.max_hull_vertices),
        )
        if v is not None
    }
    ibs = {"newton_steps": args.newton_steps} if args.newton_steps is not None else {}
    if args.capacity is not None:
        ibs["max_cells"] = max(n_points, args.capacity)
    cfg = dataclasses.replace(
        cfg,
        physics=dataclasses.replace(cfg.physics, **physics),
        ibs=dataclasses.replace(cfg.ibs, **ibs),
    )
    return overrides.apply_all({"env": cfg}, args.sets)["env"]


def bench(hand_name, objects, batch, n_points, args):
    cfg = env_config(n_points, args)
    t0 = time.perf_counter()
    env = GraspEnv(hands.load(hand_name), objects, cfg)
    build_s = time.perf_counter() - t0
    slots = len(env.bodies[0].hull_valid)
    tag = {
        "hand": hand_name,
        "batch": batch,
        "N": n_points,
        "objects": len(objects),
        "slots": slots,
        "budget": f"{cfg.physics.max_hulls}x{cfg.physics.max_hull_vertices}",
        "build_s": round(build_s, 1),
    }
    obj = jnp.arange(batch) % len(objects)
    lat, lon, radius, roll = poses.random_angles(jax.random.PRNGKey(0), (batch,))
    init = jax.jit(lambda lib, key: env.init(lib, key, obj, lat, lon, radius, roll))
    step = jax.jit(lambda lib, s, a: env.step(lib, s, a)[0])
    act = jax.jit(lambda lib, s, a: jax.vmap(env.act, in_axes=(None, 0, 0, 0))(lib, s.obj, s.data, a)[0])
    observe = jax.jit(lambda lib, s: jax.vmap(env.observe, in_axes=(None, 0, 0, 0))(lib, s.obj, s.data, s.key))
    if args.compile_only:
        # Fill the persistent compilation cache without running anything: several of these can
        # compile side by side on a many-core host, then the timed runs load from the cache.
        # The lowered text (the cache key) must match the timed run's: the state there comes out of
        # a jit, committed to the device (a sharding annotation); the action is uncommitted.
        key = jax.random.PRNGKey(1)
        device = jax.sharding.SingleDeviceSharding(jax.devices()[0])
        state = jax.tree.map(
            lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, weak_type=x.weak_type, sharding=device),
            jax.eval_shape(init, env.library, key)[0],
        )
        action = jax.ShapeDtypeStruct((batch, ACTION_DIM), jnp.float32)
        compile_s, lower_s = {}, {}
        for name, fn, fargs in (
            ("step", step, (env.library, state, action)),
            ("init", init, (env.library, key)),
            ("act", act, (env.library, state, action)),
            ("observe", observe, (env.library, state)),
        ):
            if name not in args.programs.split(","):
                continue
            t0 = time.perf_counter()
            lowered = fn.lower(*fargs)  # tracing (Python) and lowering to StableHLO
            lower_s[name] = time.perf_counter() - t0
            lowered.compile()  # XLA (or a persistent-cache load)
            compile_s[name] = time.perf_counter() - t0
            # each program as it is done: a run cut off by a time limit still says how far it got
            print(f"compiled {name}: {compile_s[name]:.1f} s (trace + lower {lower_s[name]:.1f} s)", flush=True)
        return tag | {"compile_only": True, "compile_s": compile_s, "lower_s": lower_s}
    init_s, _, (state, _) = timed(init, env.library, jax.random.PRNGKey(1), repeats=1)
    action = jax.random.uniform(jax.random.PRNGKey(2), (batch, ACTION_DIM), minval=-1, maxval=1).at[:, -1].set(-1.0)

    step_c, step_t, _ = timed(step, env.library, state, action, repeats=args.steps)
    act_c, act_t, _ = timed(act, env.library, state, action, repeats=args.steps)
    obs_c, obs_t, _ = timed(observe, env.library, state, repeats=args.steps)
    return tag | {
        "steps_per_s": batch / step_t,
        "step_ms": step_t * 1e3,
        "physics_ms": act_t * 1e3,
        "ibs_ms": obs_t * 1e3,
        "rest_ms": max(0.0, step_t - act_t - obs_t) * 1e3,
        "substeps": cfg.physics.substeps,
        "compile_s": {"init": init_s, "step": step_c, "act": act_c, "observe": obs_c},
    }


def write_table(out: Path, device: str, rows: list) -> None:
    lines = [
        f"# Env decision-step benchmark ({device})",
        "",
        (
            f"- date {datetime.date.today()}, jax {jax.__version__}, device {device}; command "
            f"`python experiments/bench/bench_env.py {' '.join(sys.argv[1:])}`"
        ),
        "- one decision step = 5/120 s simulated; physics = IK adapter + substeps; IBS = the observation",
        "",
        (
            "| hand | objects | hull budget | slots | batch | N | decision steps/s | step ms | physics ms | IBS ms "
            "| rest ms | IBS share | compile s (step) |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['hand']} | {r['objects']} | {r['budget']} | {r['slots']} | {r['batch']} | {r['N']} "
            f"| {r['steps_per_s']:,.0f} | {r['step_ms']:.1f} "
            f"| {r['physics_ms']:.1f} | {r['ibs_ms']:.1f} | {r['rest_ms']:.1f} "
            f"| {r['ibs_ms'] / r['step_ms']:.0%} | {r['compile_s']['step']:.0f} |"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hands", default="shadow")
    ap.add_argument("--batches", default="1024,4096,8192")
    ap.add_argument("--points", default="1024,4096")
    ap.add_argument("--objects", default="box_14x5x3,cylinder_r2.5_h6,mug", help="names, or a split: train, test")
    # each of these, left out, is the CLI's (env.state.train_env_config); --set env.key=value for the rest
    ap.add_argument("--max-hulls", type=int, default=None, help="physics hull budget")
    ap.add_argument("--max-hull-vertices", type=int, default=None)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--capacity", type=int, default=None, help="IBS max_cells (at least N)")
    ap.add_argument("--newton-steps", type=int, default=None)
    ap.add_argument("--max-geom-pairs", type=int, default=None)
    ap.add_argument("--max-contact-points", type=int, default=None)
    ap.add_argument("--set", dest="sets", action="append", default=[], help="env.key=value (repeatable)")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--programs", default="step,init,act,observe", help="with --compile-only: which to compile")
    ap.add_argument(
        "--compile-only",
        action="store_true",
        help="only compile (fills JAX's persistent cache); prints compile times, writes no table",
    )
    args = ap.parse_args()
    dev = jax.devices()[0]
    device = dev.device_kind if dev.platform != "cpu" else "CPU"
    split = args.objects if args.objects in ("train", "test") else None
    objects = prepare_builtin(split=split, names=() if split else tuple(args.objects.split(",")), progress=False)
    out = args.out or REPO / "experiments" / "results" / f"bench_env_{device.lower().replace(' ', '_')}.md"
    rows = []
    for hand_name in args.hands.split(","):
        for batch in (int(b) for b in args.batches.split(",")):
            for n_points in (int(n) for n in args.points.split(",")):
                rows.append(bench(hand_name, objects, batch, n_points, args))
                print(json.dumps(rows[-1]), flush=True)
                if not args.compile_only:
                    write_table(out, device, rows)
    if args.compile_only:
        return 0
    print(out.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
