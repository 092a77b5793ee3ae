"""Filmstrip of scripted-expert episodes: one row per start pose, one frame per phase change.

    python experiments/probes/trace_expert.py --hand shadow --object cylinder_r2.5_h6 --poses 45:0,89.1:0 \
        --out trace.png

Runs the env's compiled step with the expert (env.expert) from the given (latitude:longitude,
degrees) poses in one batch, and renders each env when its phase changes (reach -> wait_q1 ->
close -> squeeze -> lift -> hold -> done) and at the step limit. Prints per env the step of each
phase change, the object height, the palm height, the touching links and the finger tips
(palm frame, cm) there. A debugging aid for people: CPU is
fine at a few poses.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

# experiments/ on the path (whether run from the repo root or from this folder): the helpers the
# scripts share are in experiments/common.py
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp
import numpy as np
from common import expert_config, overridden

from xhand_mjx import hands
from xhand_mjx.env.core import FINGER_SLOTS, EnvConfig, GraspEnv
from xhand_mjx.env.evaluate import step_budget
from xhand_mjx.env.expert import scripted_expert
from xhand_mjx.env.lift import DONE, PHASES, touching_bodies
from xhand_mjx.env.render import render_env
from xhand_mjx.geometry.ibs import IbsConfig
from xhand_mjx.hands.render import save_png
from xhand_mjx.objects.prepare import prepare_builtin


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hand", default="shadow")
    ap.add_argument("--object", default="cylinder_r2.5_h6")
    ap.add_argument("--poses", default="45:0,89.1:0", help="latitude:longitude in degrees, comma separated")
    ap.add_argument("--points", type=int, default=256, help="IBS points (fewer is faster on CPU)")
    ap.add_argument("--size", type=int, default=320)
    ap.add_argument("--distance", type=float, default=0.3, help="camera distance, m")
    ap.add_argument(
        "--expert",
        default="",
        help="ExpertConfig overrides, e.g. standoff=0.03,grasp_depth=0.05 ('claw,...': from CLAW_EXPERT)",
    )
    ap.add_argument("--lift", default="", help="LiftConfig overrides, e.g. squeeze_joints=stopped")
    ap.add_argument("--physics", default="", help="PhysicsConfig overrides, e.g. object_condim=4")
    ap.add_argument("--every", type=int, default=0, help="also log (no frame) every K steps before the close")
    ap.add_argument("--out", type=Path, default=Path("trace.png"))
    args = ap.parse_args()
    poses = [tuple(float(v) for v in p.split(":")) for p in args.poses.split(",")]
    expert = expert_config(args.expert, args.hand)
    config = EnvConfig(ibs=IbsConfig(n_points=args.points, max_cells=2048))
    config = dataclasses.replace(
        config, lift=overridden(config.lift, args.lift), physics=overridden(config.physics, args.physics)
    )
    env = GraspEnv(hands.load(args.hand), prepare_builtin(names=(args.object,), progress=False), config)
    n = len(poses)
    lat = jnp.radians(jnp.array([p[0] for p in poses], jnp.float32))
    lon = jnp.radians(jnp.array([p[1] for p in poses], jnp.float32))
    state, obs = env.jit_init(env.library, jax.random.PRNGKey(0), jnp.zeros(n, jnp.int32), lat, lon, joint_noise=False)
    act = jax.jit(lambda o: scripted_expert(o, expert))
    frames = [[render_env(env, state, obs, i, size=args.size, distance=args.distance)] for i in range(n)]
    log = [[f"start z_obj {float(state.data.xpos[i, env.obj_body, 2]):.3f}"] for i in range(n)]
    phase = np.asarray(state.phase)
    for t in range(step_budget(env, n)):
        state, obs, _, flags = env.jit_step(env.library, state, act(obs))
        new = np.asarray(state.phase)
        changed = (new != phase) | (np.asarray(flags["truncated"]) & (phase != DONE))
        logged = changed | ((args.every > 0) & ((t + 1) % max(args.every, 1) == 0) & (new <= 1))
        for i in np.flatnonzero(logged):
            z = float(state.data.xpos[i, env.obj_body, 2])
            palm = float(state.data.xpos[i, env.palm_body, 2])
            if env.config.physics.impl == "warp":  # one contact buffer for all envs: this env's rows
                touching = touching_bodies(env.closing, state.data, 0.001, i, env.config.physics.contacts_per_env)
            else:
                touching = touching_bodies(env.closing, jax.tree.map(lambda x, i=i: x[i], state.data), 0.001)
            touch = np.flatnonzero(np.asarray(touching))
            names = ",".join(env.scene.mj_model.body(int(b)).name for b in touch)
            tips = np.asarray(obs.keypoints[i, 3::2]) * 100  # palm frame, cm: pinky .. thumb tips
            shown = " ".join(
                f"{s[0]}({','.join(f'{v:.1f}' for v in tip)})"
                for s, tip, on in zip(FINGER_SLOTS, tips, np.asarray(obs.keypoint_mask[i, 3::2]))
                if on
            )
            log[i].append(
                f"t{t + 1} {PHASES[new[i]]} z_obj {z:.3f} z_palm {palm:.3f} touching [{names}] tips cm {shown}"
            )
            if not changed[i]:
                continue
            frames[i].append(
                render_env(env, state, obs, i, size=args.size, points=bool(new[i] <= 1), distance=args.distance)
            )
        phase = new
        if (phase == DONE).all():
            break
    for i, (la, lo) in enumerate(poses):
        print(
            f"pose {la:g}:{lo:g}{' raised' if bool(state.raised[i]) else ''} success {bool(state.success[i])} "
            f"q1 {float(state.q1[i]):.3f}: " + "; ".join(log[i])
        )
    width = max(len(f) for f in frames)
    blank = np.full_like(frames[0][0], 255)
    rows = [np.concatenate(f + [blank] * (width - len(f)), axis=1) for f in frames]
    print(f"wrote {save_png(np.concatenate(rows, axis=0), args.out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
