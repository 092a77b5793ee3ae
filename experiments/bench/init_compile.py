"""Compile time of the env's reset program (`GraspEnv.jit_init`) as training and evaluation call it.

On an H200 (experiments/results/backends_nvidia_h200.md) a training start on MJX's Warp backend
compiled this program for 141.4 s, with XLA's slow-compile alarm on one fusion, while the same
program for an evaluation (joint_noise off) compiled in 18.8-27.7 s; on a CPU both take about
10 s. This script compiles it once per `--noise` value (joint_noise: training's random finger
targets), with the start poses and objects as arguments (as training passes them), and prints
lowering and compile seconds. With `--fusion NAME --dump DIR` (XLA_FLAGS set to dump into DIR
before JAX starts) it prints the optimized HLO of the named fusion's computation afterwards.
The slow fusion was `hand_sdf`'s nearest-primitive index, a running minimum unrolled into a chain of
18 dependent selects; `--nearest tournament` swaps in the same minimum taken pairwise (log2 G deep)
to tell whether the chain's depth is what XLA's GPU compiler is slow on.

    python experiments/bench/init_compile.py --impl warp --envs 512 --objects train --noise 1,0
    XLA_FLAGS="--xla_dump_to=/tmp/dump --xla_dump_hlo_as_text" python experiments/bench/init_compile.py \
        --impl warp --envs 512 --objects train --noise 1 --dump /tmp/dump --fusion loop_select_fusion.14
    python experiments/bench/init_compile.py --impl warp --noise 1 --nearest tournament
"""

from __future__ import annotations

import argparse
import re
import time
from collections import Counter
from pathlib import Path

import jax
import jax.numpy as jnp

from xhand_mjx import hands, overrides
from xhand_mjx.env import poses
from xhand_mjx.env import reset as resetting
from xhand_mjx.env.core import GraspEnv
from xhand_mjx.env.state import train_env_config
from xhand_mjx.geometry import hand_distance, ibs
from xhand_mjx.objects.prepare import prepare_builtin


def fusion_text(dump: Path, name: str, limit: int = 120) -> str:
    """The first `limit` lines of the computation that fusion `name` calls, from the optimized
    HLO modules XLA dumped into `dump` (its `calls=` target, then that computation's body)."""
    for path in sorted(dump.glob("*after_optimizations.txt")):
        text = path.read_text()
        call = re.search(rf"%{re.escape(name)} = .*?calls=(%[\w.\-]+)", text)
        if call is None:
            continue
        start = text.find(f"{call.group(1)} ")
        body = text[start : text.find("\n}\n", start) + 2]
        lines = body.splitlines()
        head = f"{path.name}: {name} calls {call.group(1)}, {len(lines)} lines"
        # where its ops come from: the JAX source names XLA keeps as metadata, most frequent first
        ops = Counter(re.findall(r'op_name="([^"]+)"', body)).most_common(12)
        sources = [f"  {n} x {op}" for op, n in ops]
        return "\n".join([head, "ops from:", *sources, *lines[:limit]])
    return f"no fusion {name} in {dump}"


def tournament_hand_sdf(prims, prim_pos, prim_rot, points):
    """`hand_distance.hand_sdf`'s (dist, nearest) with the minimum taken pairwise: the same selects,
    log2(G) deep instead of G; ties keep the lower index, as the running minimum does."""
    level = []
    for g in range(prims.kind.shape[0]):
        d = hand_distance.primitive_distance(prims, g, prim_pos, prim_rot, points)
        level.append((d, jnp.full(d.shape, g, jnp.int32)))
    while len(level) > 1:
        pairs = []
        for (d0, g0), (d1, g1) in zip(level[0::2], level[1::2]):
            closer = d1 < d0
            pairs.append((jnp.where(closer, d1, d0), jnp.where(closer, g1, g0)))
        level = pairs + level[len(pairs) * 2 :]
    return level[0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hand", default="shadow")
    ap.add_argument("--impl", default="jax")
    ap.add_argument("--envs", type=int, default=512)
    ap.add_argument("--objects", default="train", help="a split (train, test) or names")
    ap.add_argument("--noise", default="1,0", help="comma list of joint_noise values (1 training, 0 evaluation)")
    ap.add_argument("--dump", type=Path, default=None)
    ap.add_argument("--fusion", default=None)
    ap.add_argument("--nearest", default="chain", choices=("chain", "tournament"), help="hand_sdf's minimum")
    args = ap.parse_args(argv)
    if args.nearest == "tournament":
        for module in (hand_distance, ibs, resetting):
            module.hand_sdf = tournament_hand_sdf

    split = args.objects in ("train", "test")
    names = () if split else tuple(args.objects.split(","))
    objects = prepare_builtin(split=args.objects if split else None, names=names, progress=False)
    cfg = overrides.apply_all({"env": train_env_config(1024)}, [f"env.physics.impl={args.impl}"])["env"]
    t = time.perf_counter()
    env = GraspEnv(hands.load(args.hand), objects, cfg)
    print(f"{len(objects)} objects, {args.impl}: env built in {time.perf_counter() - t:.1f} s", flush=True)
    obj = jnp.arange(args.envs, dtype=jnp.int32) % len(objects)
    lat, lon, radius, roll = poses.random_angles(jax.random.PRNGKey(0), (args.envs,))
    for noise in (v == "1" for v in args.noise.split(",")):
        t = time.perf_counter()
        lowered = env.jit_init.lower(env.library, jax.random.PRNGKey(1), obj, lat, lon, radius, roll, joint_noise=noise)
        lower_s = time.perf_counter() - t
        lowered.compile()
        compile_s = time.perf_counter() - t - lower_s
        print(
            f"{jax.devices()[0].device_kind}, {args.impl}, {args.envs} envs, joint_noise {noise}, {args.nearest}: "
            f"lower {lower_s:.1f} s, compile {compile_s:.1f} s",
            flush=True,
        )
    if args.dump is not None and args.fusion:
        print(fusion_text(args.dump, args.fusion))


if __name__ == "__main__":
    main()
