"""The scripted expert over the paper's 8 x 3 grid: lift success per hand and object.

    python experiments/probes/check_expert.py                                   # Shadow, Allegro; box, cylinder
    python experiments/probes/check_expert.py --hands shadow --objects test     # every built-in test object
    python experiments/probes/check_expert.py --expert "" --expert standoff=0.015 --expert stop_fingers=2

For each hand, one GraspEnv over the objects; `env.evaluate.evaluate` runs the expert
(env.expert) from all 24 start poses per object in one jitted batch. Every `--expert` variant
runs on the same env: only the small policy program is compiled again, not the env step, so a
sweep of expert settings costs one env compile per hand. Reported per object and variant:
success (the lift test: the object's centre rose > 0.2 m), mean Q1 of the stopped episodes,
mean episode length, and how many episodes stopped, timed out, went unstable or started from a
raised pose; compile and run time apart. Writes experiments/results/expert_grid_<device>.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import shlex
import sys
import time
from pathlib import Path

# experiments/ on the path (whether run from the repo root or from this folder): the helpers the
# scripts share are in experiments/common.py
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import numpy as np
from common import expert_config, overridden

from xhand_mjx import hands
from xhand_mjx.env.core import EnvConfig, GraspEnv
from xhand_mjx.env.evaluate import evaluate
from xhand_mjx.env.expert import expert_policy
from xhand_mjx.objects.prepare import builtin_manifest, prepare_builtin

REPO = Path(__file__).resolve().parents[2]  # the repo root: experiments/<room>/<script>.py


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hands", default="shadow,allegro")
    ap.add_argument("--objects", default="box_7x7x3,cylinder_r2.5_h6", help="comma list, or 'test'")
    ap.add_argument("--poses", default="grid", help="'grid' (8 x 3) or latitude:longitude degrees, comma list")
    ap.add_argument("--points", type=int, default=None, help="IBS points (default the env's)")
    ap.add_argument(
        "--expert",
        action="append",
        default=None,
        help="ExpertConfig overrides, e.g. standoff=0.015,stop_fingers=1 ('claw,...': from "
        "CLAW_EXPERT, 'allegro,...' from ALLEGRO_EXPERT, else from ExpertConfig(); none at all: "
        "the hand's expert_for); "
        "repeat for variants",
    )
    ap.add_argument("--lift", default="", help="LiftConfig overrides, e.g. close_seconds=1.0")
    ap.add_argument("--physics", default="", help="PhysicsConfig overrides, e.g. impratio=10")
    ap.add_argument("--once", action="store_true", help="skip the second (determinism) run")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    names = (
        tuple(e["name"] for e in builtin_manifest() if e["split"] == "test")
        if args.objects == "test"
        else tuple(args.objects.split(","))
    )
    objects = prepare_builtin(names=names, progress=False)
    dev = jax.devices()[0]
    device = dev.device_kind if dev.platform != "cpu" else "CPU"
    out = args.out or REPO / "experiments" / "results" / f"expert_grid_{device.lower().replace(' ', '_')}.md"
    sections = [
        f"# Scripted expert on the 8 x 3 grid ({device})",
        "",
        (
            f"- date {datetime.date.today()}, jax {jax.__version__}; command "
            f"`python experiments/probes/check_expert.py {shlex.join(sys.argv[1:])}`"
        ),
        (
            "- env defaults (EnvConfig()) but for the overrides in the command; start poses without joint noise; "
            "one batch per hand"
        ),
        "",
    ]
    config = EnvConfig()
    config = dataclasses.replace(
        config, lift=overridden(config.lift, args.lift), physics=overridden(config.physics, args.physics)
    )
    if args.points:
        config = dataclasses.replace(config, ibs=dataclasses.replace(config.ibs, n_points=args.points))
    variants = args.expert or [""]
    latitude = longitude = None
    if args.poses != "grid":
        latitude, longitude = np.radians(np.array([[float(v) for v in p.split(":")] for p in args.poses.split(",")]).T)
    summary = [
        "## Summary: success per variant",
        "",
        "| hand | expert variant | " + " | ".join(names) + " | mean |",
        "|---|---|" + "---|" * (len(names) + 1),
    ]
    for hand_name in args.hands.split(","):
        t0 = time.perf_counter()
        env = GraspEnv(hands.load(hand_name), objects, config)
        build_s = time.perf_counter() - t0
        for variant in variants:
            policy = expert_policy(expert_config(variant, hand_name))
            t0 = time.perf_counter()
            result = evaluate(env, policy, None, jax.random.PRNGKey(0), latitude=latitude, longitude=longitude)
            first_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            again = (
                result
                if args.once
                else evaluate(env, policy, None, jax.random.PRNGKey(0), latitude=latitude, longitude=longitude)
            )
            run_s = time.perf_counter() - t0
            same = "not checked (--once)" if args.once else bool((again.success == result.success).all())
            label = variant or "expert_for"
            first = len(sections)
            sections += [
                result.table(f"## {hand_name}, expert {label}"),
                "",
                (
                    f"- {result.success.size} episodes, {result.decision_steps} decision steps; env build "
                    f"{build_s:.0f} s, first evaluation (compile + run) {first_s:.0f} s, second {run_s:.1f} s; "
                    f"second run identical: {same}"
                ),
            ]
            for name, won in zip(result.names, result.success):
                lat, lon = np.degrees(result.latitude[won]), np.degrees(result.longitude[won])
                sections.append(
                    f"- {name} lifted from (latitude:longitude) "
                    + (" ".join(f"{a:.0f}:{o:.0f}" for a, o in zip(lat, lon)) or "no pose")
                )
            sections.append("")
            rates = result.per_object()
            summary.append(
                f"| {hand_name} | {label} | "
                + " | ".join(f"{rates[n]['success']:.1%}" for n in names)
                + f" | {result.success.mean():.1%} |"
            )
            print("\n".join(sections[first:]), flush=True)
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_text("\n".join(sections + [""] + summary) + "\n")
    print(out.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
