"""Why the scripted experts lift more on MJX's Warp backend: the hand-object contacts of the same
grasps, computed by C MuJoCo, MJX's JAX backend and MJX's Warp backend.

On the GPU (experiments/results/backends_nvidia_h200.md) every expert episode stops the same way on
both backends, but more grasps hold through the lift test on Warp, mostly on round and tapered
objects. The contact pipelines differ: MJX-JAX collides a capsule (the hands' finger links) with a
convex hull by separating axes against the hull's faces (`collision_convex.capsule_convex`: one
face's two clipped points, or one edge point), while Warp, like C MuJoCo, runs GJK/EPA with the
multi-contact polygon step (`multiccd`). This script takes grasps from the expert's evaluation on
the JAX backend (each episode's state when its lift test enters LIFT: closed and squeezed, the
object still on the floor), puts each state into the object's own scene (scene.compile_scene, C
model) and asks each engine for the contacts of that one configuration (a forward pass: no
dynamics, so the three see exactly the same geometry). Per object and engine it reports the mean
number of hand-object contacts (dist < 0), the hand bodies touching, how many of the bodies C
MuJoCo finds touching each engine misses (and finds that C does not), and the mean over grasps of
the summed penetration; C MuJoCo is the reference.

    python experiments/bench/backend_contacts.py --hand shadow \
        --objects cone_r2.5_h12,frustum_2to4.5_h6,lemon,box_7x7x3 --out experiments/results/backend_contacts_cpu.md

Needs warp-lang for the Warp column (pip install -e '.[warp]'); without it the column is left out.
The evaluation runs on the JAX backend at the CLI's physics (train_env_config), 24 grid poses an
object in two runs of 12 envs (jax 0.10.2's CPU LAPACK can hang at 24).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import importlib.util
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from xhand_mjx import hands
from xhand_mjx.env import lift, poses
from xhand_mjx.env.core import GraspEnv
from xhand_mjx.env.evaluate import evaluate
from xhand_mjx.env.expert import expert_for, expert_policy
from xhand_mjx.env.scene import OBJECT_BODY, compile_scene
from xhand_mjx.env.state import train_env_config
from xhand_mjx.mjx_import import mjx
from xhand_mjx.objects.prepare import prepare_builtin

HAS_WARP = importlib.util.find_spec("warp") is not None


def lift_states(env: GraspEnv, index: int, expert, run: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """(qpos (K, nq), success (K,)) of the episodes of object `index` over the grid poses whose
    lift test reached LIFT, each at its first LIFT step, and whether the episode succeeded; the
    poses in runs of `run` envs (jax 0.10.2's CPU hang: under 32 in one batch)."""
    lat, lon = poses.grid_angles()
    qpos, success = [], []
    for start in range(0, len(lat), run):
        seen = {}

        def watch(step, state, obs, seen=seen):
            phase = np.asarray(state.phase)
            for e in np.nonzero(phase == lift.LIFT)[0]:
                seen.setdefault(int(e), np.asarray(state.data.qpos[e]))

        part = slice(start, start + run)
        result = evaluate(env, expert, objects=[index], latitude=lat[part], longitude=lon[part], batch=run, watch=watch)
        order = sorted(seen)
        qpos += [seen[e] for e in order]
        success += list(np.asarray(result.success).reshape(-1)[order])
    return np.stack(qpos), np.array(success)


def hand_object_pairs(m: mujoco.MjModel) -> tuple[np.ndarray, np.ndarray]:
    """(object geom mask, hand geom mask) of a compiled single-object scene: the object's geoms
    are its body's, the hand's every other geom that is not on the world body (the floor)."""
    body = m.geom_bodyid
    obj = body == m.body(OBJECT_BODY).id
    return obj, ~obj & (body != 0)


def summarise(g1, g2, dist, m: mujoco.MjModel) -> tuple[int, frozenset, float]:
    """(hand-object contacts with dist < 0, the hand bodies among them, summed penetration in mm)."""
    obj, hand = hand_object_pairs(m)
    g1, g2, dist = np.asarray(g1), np.asarray(g2), np.asarray(dist)
    pair = (obj[g1] & hand[g2]) | (obj[g2] & hand[g1])
    hit = pair & (dist < 0)
    other = np.where(obj[g1], g2, g1)[hit]
    return int(hit.sum()), frozenset(m.geom_bodyid[other].tolist()), float(-dist[hit].sum() * 1e3)


def contacts_c(m: mujoco.MjModel, qpos: np.ndarray):
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    c = d.contact[: d.ncon]
    return summarise(c.geom1, c.geom2, c.dist, m)


def jax_forward(m: mujoco.MjModel):
    """A jitted forward of `m` on MJX's JAX backend: qpos -> (geom1, geom2, dist)."""
    mx = mjx.put_model(m, impl="jax")
    d0 = mjx.make_data(mx, impl="jax")

    @jax.jit
    def run(qpos):
        c = mjx.forward(mx, d0.replace(qpos=qpos))._impl.contact
        return c.geom1, c.geom2, c.dist

    return run


def warp_forward(m: mujoco.MjModel, rows: int = 256):
    """A jitted forward of `m` on MJX's Warp backend (one world, `rows` contact rows)."""
    mx = mjx.put_model(m, impl="warp")
    d0 = mjx.make_data(m, impl="warp", naconmax=rows, njmax=1024)

    @jax.jit
    def run(qpos):
        d = mjx.forward(mx, d0.replace(qpos=qpos))._impl
        filled = np.arange(rows) < d.nacon[0]
        return d.contact__geom[:, 0], d.contact__geom[:, 1], jnp.where(filled, d.contact__dist, 1.0)

    return run


def engine_functions(m: mujoco.MjModel) -> dict:
    """Per engine: qpos -> summarise(...) of the contacts of `m` at that configuration."""
    fns = {"C MuJoCo": lambda q: contacts_c(m, q)}
    run_jax = jax_forward(m)
    fns["MJX-JAX"] = lambda q: summarise(*run_jax(q), m)
    if HAS_WARP:
        run_warp = warp_forward(m)
        fns["Warp"] = lambda q: summarise(*run_warp(q), m)
    return fns


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hand", default="shadow")
    ap.add_argument("--objects", default="cone_r2.5_h12,frustum_2to4.5_h6,lemon,box_7x7x3")
    ap.add_argument("--points", type=int, default=1024)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)

    names = args.objects.split(",")
    objects = prepare_builtin(names=tuple(names), progress=False)
    names = [o.name for o in objects]
    hand = hands.load(args.hand)
    cfg = train_env_config(args.points)
    env = GraspEnv(hand, objects, cfg)
    expert = expert_policy(expert_for(args.hand))
    # the engines' own collision functions: MJX-JAX uncapped and per slot (the env's merged
    # collisions give the same contacts, tests/test_env_merged_collision.py)
    physics = dataclasses.replace(cfg.physics, max_contact_points=-1, merge_slots=False)
    engines = ["C MuJoCo", "MJX-JAX"] + (["Warp"] if HAS_WARP else [])
    rows = []
    for i, name in enumerate(names):
        qpos, success = lift_states(env, i, expert)
        m = compile_scene(hand, env.bodies[i], physics)
        fns = engine_functions(m)
        stats = {engine: [fns[engine](q) for q in qpos] for engine in engines}  # K x (n, bodies, mm)
        reference = [bodies for _, bodies, _ in stats["C MuJoCo"]]
        for engine in engines:
            n, bodies, mm = zip(*stats[engine])
            rows.append(
                {
                    "object": name,
                    "engine": engine,
                    "grasps": len(qpos),
                    "held_jax": int(success.sum()),
                    "contacts": np.mean(n),
                    "bodies": np.mean([len(b) for b in bodies]),
                    # hand bodies C MuJoCo finds touching that this engine does not, and the reverse
                    "missed": np.mean([len(r - b) for r, b in zip(reference, bodies)]),
                    "extra": np.mean([len(b - r) for r, b in zip(reference, bodies)]),
                    "grasps_missing": int(sum(len(r - b) > 0 for r, b in zip(reference, bodies))),
                    "penetration_mm": np.mean(mm),
                }
            )
            r = rows[-1]
            print(
                f"{name} {engine}: {r['grasps']} grasps ({r['held_jax']} held on JAX), "
                f"{r['contacts']:.1f} contacts, {r['bodies']:.2f} bodies ({r['missed']:.2f} of C's missed, "
                f"{r['extra']:.2f} extra; {r['grasps_missing']} grasps miss one), {r['penetration_mm']:.2f} mm",
                flush=True,
            )

    if args.out is not None:
        lines = [
            f"# Hand-object contacts of the same grasps in three engines ({jax.devices()[0].device_kind})",
            "",
            (
                f"- date {datetime.date.today()}, jax {jax.__version__}, mujoco {mujoco.__version__}; command "
                f"`python experiments/bench/backend_contacts.py --hand {args.hand} --objects {args.objects}`"
            ),
            (
                f"- grasps: the {args.hand} expert's episodes on the JAX backend (CLI physics, 24 grid poses), "
                "each at its first LIFT step; contacts: one forward of the object's own scene (contact cap off)"
            ),
            "",
            (
                "| object | engine | grasps | held (JAX run) | hand-object contacts | hand bodies touching | "
                "of C's bodies missed | bodies C lacks | grasps missing a body | penetration sum mm |"
            ),
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            lines.append(
                f"| {r['object']} | {r['engine']} | {r['grasps']} | {r['held_jax']} | {r['contacts']:.1f} | "
                f"{r['bodies']:.2f} | {r['missed']:.2f} | {r['extra']:.2f} | {r['grasps_missing']} | "
                f"{r['penetration_mm']:.2f} |"
            )
        args.out.write_text("\n".join(lines) + "\n")
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
