"""Does compiling a train step's parts in threads beat compiling them one after another?

    python experiments/bench/compile_parallel.py --envs 512 --points 1024 --batch 1024 --updates 4

The train step is one XLA program; its parts (the env step, the env reset with its first
observation, K SAC updates) are also programs of their own. This compiles the three parts
ahead of time (`jit(f).lower(...).compile()`), once one after another and once in three
threads, each mode in a fresh process with the persistent compilation cache off, and reports
the wall time of each mode beside the parts' own compile times. If threads win, a train step
split into parts that compile side by side would start sooner (XLA releases the GIL while it
compiles; how far the parts overlap depends on the host's cores and, on a GPU, on autotuning
sharing the card).

Writes a markdown table to --out (default experiments/results/compile_parallel_<device>.md).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import datetime
import json
import subprocess
import sys
import time
from pathlib import Path

# experiments/ on the path (whether run from the repo root or from this folder): the helpers the
# scripts share are in experiments/common.py
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

REPO = Path(__file__).resolve().parents[2]  # the repo root: experiments/<room>/<script>.py


def parts(args):
    """{name: (jitted fn, example args)} of the three parts at the run's sizes."""
    import jax
    import jax.numpy as jnp
    from common import update_setup

    from xhand_mjx import hands
    from xhand_mjx.env import poses
    from xhand_mjx.env.actions import ACTION_DIM
    from xhand_mjx.env.core import GraspEnv
    from xhand_mjx.env.state import train_env_config
    from xhand_mjx.learn.networks import NetConfig
    from xhand_mjx.objects.prepare import prepare_builtin

    objects = prepare_builtin(names=tuple(args.objects.split(",")), progress=False)
    env = GraspEnv(hands.load(args.hand), objects, train_env_config(args.points))
    key = jax.random.PRNGKey(0)
    obj = jnp.arange(args.envs, dtype=jnp.int32) % len(env.object_names)
    angles = poses.random_angles(key, obj.shape)
    init_args = (env.library, key, obj, *angles)
    state, _ = jax.eval_shape(env.init, *init_args)
    action = jax.ShapeDtypeStruct((args.envs, ACTION_DIM), jnp.float32)
    net = NetConfig(point_sharing=args.point_sharing)
    sac, sac_state, rows = update_setup(net, args.batch, args.points)

    def updates(s, batch, k):
        return jax.lax.scan(lambda s, kk: sac.update(s, batch, kk), s, jax.random.split(k, args.updates))

    return {
        "env.step": (jax.jit(env.step), (env.library, state, action)),
        "env.init (reset)": (jax.jit(env.init), init_args),
        f"{args.updates} SAC updates": (jax.jit(updates), (sac_state, rows, key)),
    }


def compile_one(fn, example) -> float:
    t0 = time.perf_counter()
    fn.lower(*example).compile()
    return time.perf_counter() - t0


def child(args) -> None:
    """One mode in this process: prints a JSON line of the times."""
    import jax

    jax.config.update("jax_enable_compilation_cache", False)
    built = parts(args)
    t0 = time.perf_counter()
    if args.child == "serial":
        times = {name: compile_one(fn, ex) for name, (fn, ex) in built.items()}
    else:
        with concurrent.futures.ThreadPoolExecutor(len(built)) as pool:
            futures = {name: pool.submit(compile_one, fn, ex) for name, (fn, ex) in built.items()}
            times = {name: f.result() for name, f in futures.items()}
    print(json.dumps({"mode": args.child, "wall": time.perf_counter() - t0, "parts": times}), flush=True)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    from common import train_step_arguments

    train_step_arguments(p)
    p.add_argument("--updates", type=int, default=1)
    p.add_argument("--point-sharing", default="all")
    p.add_argument("--child", choices=("serial", "threads"), help=argparse.SUPPRESS)
    p.add_argument("--out", type=Path)
    args = p.parse_args()
    if args.child:
        child(args)
        return 0
    import jax

    device = jax.devices()[0].device_kind
    results = []
    for mode in ("serial", "threads"):
        cmd = [sys.executable, __file__, *sys.argv[1:], "--child", mode]  # sets up its own sys.path
        out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
        results.append(json.loads(out.strip().splitlines()[-1]))
        print(results[-1], flush=True)
    names = list(results[0]["parts"])
    lines = [
        f"# Compiling a train step's parts one after another or in threads: {device}",
        "",
        f"- date: {datetime.date.today()}; jax {jax.__version__}; `python experiments/bench/compile_parallel.py "
        + " ".join(sys.argv[1:])
        + "`; each mode in a fresh process, no persistent cache",
        "",
        "| mode | wall (s) | " + " | ".join(f"{n} (s)" for n in names) + " |",
        "|---|---|" + "---|" * len(names),
        *(
            f"| {r['mode']} | {r['wall']:.1f} | " + " | ".join(f"{r['parts'][n]:.1f}" for n in names) + " |"
            for r in results
        ),
        "",
        f"threads / serial wall: {results[1]['wall'] / results[0]['wall']:.2f}",
        "",
    ]
    target = args.out or REPO / "experiments" / "results" / f"compile_parallel_{device.lower().replace(' ', '_')}.md"
    target.write_text("\n".join(lines))
    print(f"written to {target}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
