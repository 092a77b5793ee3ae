"""How long JAX takes to trace and lower the train step (the part of a compile that the persistent
cache does not save), and which of the project's functions the tracing spends it in.

    python experiments/bench/trace_time.py --hand shadow --objects cube_5,box_6x4x2 --envs 16 --points 256
    python experiments/bench/trace_time.py --set env.physics.impl=warp    # MJX's Warp backend (warp-lang)
    python experiments/bench/trace_time.py --set train.updates=4 --set train.expert_labels=true   # a recipe's knobs

A warm start (the train step's program from the compilation cache) still traces and lowers the
step: on an H200's host that was 42.8 s of the train step's 70.2 s (experiments/results/
gpu_seeds_nvidia_h200.md). Tracing is Python on the host, so a CPU measures it too. Prints the
trace and lower seconds, the lowered program's size, and the cumulative seconds of the
xhand_mjx functions (and MJX's kinematics and step) that took at least --min-seconds of the trace,
from cProfile (which slows the trace itself by some 10-30%).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
from pathlib import Path

# experiments/ on the path (whether run from the repo root or from this folder): the helpers the
# scripts share are in experiments/common.py
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import common
import jax

from xhand_mjx import hands, overrides
from xhand_mjx.env.core import GraspEnv
from xhand_mjx.env.state import train_env_config
from xhand_mjx.learn.train import TrainConfig, Trainer
from xhand_mjx.objects.prepare import prepare_builtin

# the functions worth naming: the project's own, and MJX's two that it traces most
SHOWN = ("xhand_mjx", "mjx/_src/smooth.py:41(kinematics)", "mjx/_src/forward.py:514(step)")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    common.train_step_arguments(p)
    p.add_argument("--buffer", type=int, default=2048)
    p.add_argument("--min-seconds", type=float, default=1.0)
    p.add_argument(
        "--closed-library",
        action="store_true",
        help="the object library closed over (embedded as constants), as the train step did before 2026-12-25",
    )
    p.add_argument(
        "--compile", action="store_true", help="also compile the lowered step (no persistent cache) and time it"
    )
    p.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        help="env.* or train.* overrides, e.g. env.physics.impl=warp, train.updates=4",
    )
    args = p.parse_args()

    objects = prepare_builtin(names=tuple(args.objects.split(",")))
    config = TrainConfig(envs=args.envs, batch=args.batch, buffer=args.buffer, expert_buffer=args.buffer)
    roots = overrides.apply_all({"env": train_env_config(args.points), "train": config}, args.sets)
    env_config, config = roots["env"], roots["train"]
    env = GraspEnv(hands.load(args.hand), objects, env_config)
    trainer = Trainer({args.hand: env}, config)
    state = trainer.init(jax.random.PRNGKey(0), pretrain_adapters=False)
    step_args = (state, jax.numpy.asarray(False), jax.numpy.asarray(True), trainer.recipe)
    step_args += () if args.closed_library else (trainer.libraries,)

    profile = cProfile.Profile()
    t0 = time.perf_counter()
    profile.enable()
    traced = jax.jit(trainer.step).trace(*step_args)
    profile.disable()
    trace_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    lowered = traced.lower()
    lower_s = time.perf_counter() - t0
    library = "closed over" if args.closed_library else "an argument"
    print(
        f"{args.hand}, objects {args.objects}, {args.envs} envs, N {args.points}, jax {jax.__version__}, "
        f"{args.sets}, the library {library}"
    )
    print(f"trace {trace_s:.1f} s (under cProfile), lower {lower_s:.1f} s, {len(lowered.as_text()) / 1e6:.1f} M chars")

    if args.compile:
        jax.config.update("jax_enable_compilation_cache", False)
        t0 = time.perf_counter()
        lowered.compile()
        print(f"compile {time.perf_counter() - t0:.1f} s (XLA, no persistent cache)")

    stats = pstats.Stats(profile).stats  # (file, line, name) -> (calls, prim calls, tottime, cumtime, callers)
    rows = []
    for (file, line, name), (calls, _, _, cumulative, _) in stats.items():
        label = f"{file}:{line}({name})"
        if cumulative >= args.min_seconds and any(s in label for s in SHOWN):
            rows.append((cumulative, calls, label.split("site-packages/")[-1].split("src/")[-1]))
    print("| function | calls | cumulative s |\n|---|---|---|")
    for cumulative, calls, label in sorted(rows, reverse=True):
        print(f"| `{label}` | {calls} | {cumulative:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
