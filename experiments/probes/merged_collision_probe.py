"""The hull slots collided by one function per geom type (env.merged_collision) against MJX's own
grouping (one function per slot): contacts, trajectories and compile time on the same episodes.

    python experiments/probes/merged_collision_probe.py --hand shadow --objects mug,l_boxes,hammer --steps 60

Both envs start from the same poses and the scripted expert acts on the unmerged env's
observation in both (so the actions are the same whatever the trajectories do). Reported: the
collision groups of each model, the largest object-position difference per decision step (the
contacts are the same, in another order, so the two part only by float32 round-off, which contact
amplifies: experiments/probes/check_object_batching.py explains), the phases and successes at the
end, and the env step's compile time of each.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np
from mujoco.mjx._src import collision_driver

from xhand_mjx import load_hand, prepare_objects
from xhand_mjx.env import poses
from xhand_mjx.env.core import GraspEnv
from xhand_mjx.env.expert import expert_for, scripted_expert
from xhand_mjx.env.scene import PhysicsConfig
from xhand_mjx.env.state import train_env_config


def groups(model) -> dict:
    """Collision groups of one env's model: {(types, merged?): pairs}."""
    return {
        (tuple(int(t) for t in k.types), isinstance(k.data_ids[1], tuple)): len(v)
        for k, v in collision_driver._geom_groups(model).items()
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hand", default="shadow")
    ap.add_argument("--objects", default="mug,l_boxes,hammer")
    ap.add_argument("--poses", default="0,9,17")
    ap.add_argument("--points", type=int, default=128)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--merged-first", action="store_true", help="build and compile the merged env first")
    ap.add_argument("--only", choices=("merged", "unmerged"), help="one env: its compile times only, no rollout")
    args = ap.parse_args()
    hand = load_hand(args.hand)
    names = tuple(args.objects.split(","))
    objects = prepare_objects(names=names, progress=False)
    lat_grid, lon_grid = poses.grid_angles()
    pose_ids = [int(p) for p in args.poses.split(",")]
    obj = jnp.repeat(jnp.arange(len(names)), len(pose_ids))
    lat = jnp.asarray(np.tile(lat_grid[pose_ids], len(names)), jnp.float32)
    lon = jnp.asarray(np.tile(lon_grid[pose_ids], len(names)), jnp.float32)
    expert = expert_for(args.hand)
    policy = jax.jit(lambda o: scripted_expert(o, expert))
    envs, runs = {}, {}
    order = (True, False) if args.merged_first else (False, True)
    if args.only:
        order = (args.only == "merged",)
    for merge in order:
        cfg = train_env_config(args.points, PhysicsConfig(merge_slots=merge))
        env = GraspEnv(hand, objects, cfg)
        library = env.library
        print(f"merge_slots={merge}: groups {groups(env.scene.model)}")
        t0 = time.perf_counter()
        init = jax.jit(env.init, static_argnames=("joint_noise",))
        init.lower(library, jax.random.PRNGKey(0), obj, lat, lon, joint_noise=False).compile()
        print(f"merge_slots={merge}: env.init compiled in {time.perf_counter() - t0:.1f} s")
        state, obs = env.jit_init(library, jax.random.PRNGKey(0), obj, lat, lon, joint_noise=False)
        action = policy(obs)
        t0 = time.perf_counter()
        compiled = jax.jit(env.step).lower(library, state, action).compile()
        print(f"merge_slots={merge}: env.step compiled in {time.perf_counter() - t0:.1f} s")
        envs[merge], runs[merge] = (env, library, compiled), (state, obs)
    if args.only:
        return
    worst = 0.0
    for t in range(args.steps):
        action = policy(runs[False][1])
        for merge in (False, True):
            env, library, compiled = envs[merge]
            state, obs = compiled(library, runs[merge][0], action)[:2]
            runs[merge] = (state, obs)
        a, b = (
            np.asarray(runs[m][0].data.qpos[:, envs[m][0].obj_qadr : envs[m][0].obj_qadr + 3]) for m in (False, True)
        )
        worst = max(worst, float(np.abs(a - b).max()))
        if t % 10 == 9:
            print(f"step {t + 1}: largest object position difference so far {worst:.2e} m")
    for merge in (False, True):
        s = runs[merge][0]
        print(f"merge_slots={merge}: phase {np.asarray(s.phase).tolist()} success {np.asarray(s.success).tolist()}")


if __name__ == "__main__":
    main()
