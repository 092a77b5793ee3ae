"""Per-env objects in one scene model, checked object by object against their own models.

    python experiments/probes/check_object_batching.py                 # every built-in test object
    python experiments/probes/check_object_batching.py --objects mug,bowl --hand allegro
    python experiments/probes/check_object_batching.py --jobs 8       # own models in 8 processes
    python experiments/probes/check_object_batching.py --x64          # in float64 (see below)
    python experiments/probes/check_object_batching.py --x64 --batch 8   # the batched model in groups of 8 envs

For a hand (parked 0.5 m up, out of the way) and a set of objects, one scene model holds every
object's hulls (env.scene); the batch has one env per object (`--batch` envs at a time). Each
object is dropped 1 cm, settles, and is kicked sideways with a spin (the same rollout as
tests/test_env_scene.py).
Reported per object: the largest deviation of its trajectory in the batched model from the same
object in its own unbatched MJX model (a separately compiled program; acceptance: 1e-5 m), and,
after settling, the height and up-axis difference from C MuJoCo (1 mm, 2 degrees). Writes
experiments/results/object_batching_<device>[_x64].md.

Why float64. The batched program is a different XLA program (model leaves with an env axis), so
in float32 its rounding differs from the own model's in the last bits. A resting object's
contact set is chosen by argmax over near-tied vertices (four of a cylinder's 32 rim vertices,
mjx collision_convex._manifold_points), so a 1e-7 difference can pick other contact points and
the trajectories part by 1e-4 m within a second (box_7x7x3 and cylinder_r2.5_h6: first over 1e-6
during the settle). With the same object alone in the batch (no env axis on the model), or its
gathered model stepped unbatched, the float32 rollout is bit-identical to the own model's; in
float64 the batched and own rollouts of both agree to 1e-15 m. So --x64 tests the batching
itself; float32 shows how much rounding alone moves an object.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import datetime
import multiprocessing
import os
import shlex
import sys
import time
from pathlib import Path

# several processes may share one GPU (--jobs): none may take most of its memory up front
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
if "--x64" in sys.argv:  # before jax is imported, so that the spawned workers inherit it too
    os.environ["JAX_ENABLE_X64"] = "1"

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from xhand_mjx import hands
from xhand_mjx.env.scene import ObjectBody, build_scene, compile_scene, env_model
from xhand_mjx.objects.prepare import builtin_manifest, prepare_builtin

REPO = Path(__file__).resolve().parents[2]  # the repo root: experiments/<room>/<script>.py
# 33 programs, minutes each on a CPU: keep them in JAX's persistent cache (the tests' folder), so a
# run that is stopped or repeated does not compile them again
jax.config.update(
    "jax_compilation_cache_dir", os.environ.get("JAX_COMPILATION_CACHE_DIR", str(REPO / ".cache" / "jax"))
)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
SETTLE, PUSH = 216, 40  # 1 s of settling: the comparison with C is of objects at rest
KICK = np.array([0.3, 0.1, 0.0, 0.0, 0.0, 4.0], np.float32)


def start(m):
    d = mujoco.MjData(m)
    d.qpos[m.joint("hand_free").qposadr[0] + 2] += 0.5
    d.mocap_pos[0, 2] += 0.5
    d.qpos[m.joint("object_free").qposadr[0] + 2] += 0.01
    return d


def rollout(step, model, d, kick):
    nq = d.qpos.shape[-1]
    if jax.config.jax_enable_x64:  # put_data makes some int fields int32, the step int64
        d = jax.tree.map(lambda x: x.astype(jnp.int64) if x.dtype == jnp.int32 else x, d)
    kick = jnp.zeros(d.qvel.shape[-1]).at[-6:].set(kick)

    def body(d, t):
        d = d.replace(qvel=jnp.where(t == SETTLE, d.qvel + kick, d.qvel))
        d = step(model, d)
        return d, d.qpos[..., nq - 7 : nq]

    return jax.lax.scan(body, d, jnp.arange(SETTLE + PUSH))[1]


def up_axis(q):
    w, x, y, z = q
    return np.array([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)])


def scene_bodies(hand_name: str, names: tuple):
    """The hand, the prepared objects and their bodies, padded to one hull-slot count."""
    hand = hands.load(hand_name)
    prepared = prepare_builtin(names=names, progress=False)
    slots = max(int(o.hulls.valid.sum()) for o in prepared)
    return hand, prepared, [ObjectBody.from_prepared(o, slots) for o in prepared]


def own_rollouts(hand_name: str, names: tuple, indices: list) -> list:
    """The rollouts (T, 7) of objects `indices` of `names`, each in its own unbatched MJX model
    (one compile per object: their hull data differ in shape). Runs in a worker with --jobs."""
    hand, _, bodies = scene_bodies(hand_name, names)
    own_fn = jax.jit(lambda m, d, k: rollout(mjx.step, m, d, k))
    out = []
    t0 = time.perf_counter()
    for k, i in enumerate(indices):
        print(
            f"own model {k + 1}/{len(indices)}: {names[i]} ({time.perf_counter() - t0:.0f} s)",
            file=sys.stderr,
            flush=True,
        )
        m = compile_scene(hand, bodies[i])  # the scene's physics: PhysicsConfig()
        out.append(np.asarray(own_fn(mjx.put_model(m, impl="jax"), mjx.put_data(m, start(m), impl="jax"), KICK)))
        # each object's program is used once: free it, or 32 of them exhaust the process's memory
        # maps (LLVM "Cannot allocate memory" on a CPU host, with float64)
        jax.clear_caches()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hand", default="shadow")
    ap.add_argument("--objects", default=None, help="comma list (default: every built-in test object)")
    ap.add_argument("--jobs", type=int, default=1, help="processes compiling the objects' own models")
    ap.add_argument("--x64", action="store_true", help="run in float64 (the batching alone; see the docstring)")
    ap.add_argument(
        "--batch",
        type=int,
        default=0,
        help="envs per batched rollout (0: all objects in one batch); the model holds every object",
    )
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    if args.batch < 0:
        ap.error(f"--batch {args.batch}: want 0 (one batch) or a positive number of envs")
    names = (
        tuple(args.objects.split(","))
        if args.objects
        else tuple(e["name"] for e in builtin_manifest() if e["split"] == "test")
    )
    hand, prepared, bodies = scene_bodies(args.hand, names)
    slots = len(bodies[0].hull_valid)
    scene = build_scene(hand, bodies)
    starts, c_settled = [], []
    t0 = time.perf_counter()
    for body in bodies:  # the start states and the C MuJoCo reference (no compile)
        m = compile_scene(hand, body, scene.physics)
        d = start(m)
        starts.append(mjx.put_data(m, d, impl="jax"))
        for _ in range(SETTLE):
            mujoco.mj_step(m, d)
        c_settled.append(d.qpos[-7:].copy())
    batch = jax.tree.map(lambda *x: jnp.stack(x), *starts)
    step = jax.vmap(mjx.step, in_axes=(scene.model_axes, 0))
    batched_fn = jax.jit(lambda m, d, ids, k: rollout(step, env_model(m, scene.per_object, ids), d, k))

    def batched():
        """(T, n_objects, 7): every object's rollout in the one scene model, `--batch` envs at a
        time (each group gathers its objects from the full library; the last group is padded
        with repeats of its last object to keep one compiled shape)."""
        n = len(bodies)
        size = min(args.batch or n, n)
        out = []
        for g0 in range(0, n, size):
            ids = np.minimum(np.arange(g0, g0 + size), n - 1)
            print(
                f"batched group {g0 // size + 1}/{-(-n // size)} ({time.perf_counter() - t0:.0f} s)",
                file=sys.stderr,
                flush=True,
            )
            group = jax.tree.map(lambda x, i=ids: x[i], batch)
            out.append(np.asarray(batched_fn(scene.model, group, jnp.asarray(ids), KICK))[:, : min(size, n - g0)])
        return np.concatenate(out, axis=1)

    chunks = [list(range(len(bodies)))[k :: args.jobs] for k in range(args.jobs)]
    own_traj = [None] * len(bodies)
    if args.jobs == 1:
        own_traj = own_rollouts(args.hand, names, chunks[0])
        traj = batched()
    else:  # the workers compile the own models while this process compiles the batched one
        with concurrent.futures.ProcessPoolExecutor(args.jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(own_rollouts, args.hand, names, chunk) for chunk in chunks]
            traj = batched()
            for chunk, future in zip(chunks, futures):
                for i, tr in zip(chunk, future.result()):
                    own_traj[i] = tr
    own_s = time.perf_counter() - t0
    dev = jax.devices()[0]
    device = dev.device_kind if dev.platform != "cpu" else "CPU"
    precision = "float64" if jax.config.jax_enable_x64 else "float32"
    lines = [
        f"# Per-env objects vs their own models ({device}, {precision})",
        "",
        (
            f"- date {datetime.date.today()}, jax {jax.__version__}, mujoco {mujoco.__version__}; command "
            f"`python experiments/probes/check_object_batching.py {shlex.join(sys.argv[1:])}`"
        ),
        (
            f"- hand {args.hand} (parked), {len(bodies)} objects in one scene model, {slots} hull slots; "
            f"{SETTLE} steps of settling then a kick {KICK.tolist()} and {PUSH} steps; batched rollouts of "
            f"{min(args.batch or len(bodies), len(bodies))} envs; own and batched models took "
            f"{own_s:.0f} s with --jobs {args.jobs}"
        ),
        "",
        (
            "| object | max |batched - own| (m) | before the kick (m) | first step over 1e-6 | pushed (mm) | "
            "tilt in the push (deg) | settled z: MJX - C (mm) | up axis: MJX vs C (deg) | ok |"
        ),
        "|---|---|---|---|---|---|---|---|---|",
    ]
    bad = 0
    for i, o in enumerate(prepared):
        per_step = np.max(np.abs(traj[:, i, :3] - own_traj[i][:, :3]), axis=-1)  # (T,)
        deviation, settled_dev = float(per_step.max()), float(per_step[:SETTLE].max())
        over = np.flatnonzero(per_step > 1e-6)
        first = f"{over[0]} ({'settle' if over[0] < SETTLE else 'push'})" if len(over) else "-"
        # how far the object's up axis swings while pushed: a tipping or rocking body is chaotic
        ups = np.stack([up_axis(q[3:]) for q in own_traj[i][SETTLE - 1 :]])
        tilt = float(
            np.degrees(
                np.arccos(np.clip(ups @ ups[0] / np.linalg.norm(ups, axis=-1) / np.linalg.norm(ups[0]), -1, 1))
            ).max()
        )
        pushed = float(np.linalg.norm(own_traj[i][-1, :2] - own_traj[i][SETTLE - 1, :2])) * 1e3
        q_mjx, q_c = own_traj[i][SETTLE - 1], c_settled[i]
        dz = (q_mjx[2] - q_c[2]) * 1e3
        u, v = up_axis(q_mjx[3:]), up_axis(q_c[3:])
        angle = float(np.degrees(np.arccos(np.clip(u @ v / np.linalg.norm(u) / np.linalg.norm(v), -1, 1))))
        ok = deviation < 1e-5 and abs(dz) < 1.0 and angle < 2.0
        bad += not ok
        lines.append(
            f"| {o.name} | {deviation:.1e} | {settled_dev:.1e} | {first} | {pushed:.1f} | {tilt:.1f} | "
            f"{dz:+.2f} | {angle:.2f} | {'yes' if ok else 'NO'} |"
        )
    lines += ["", f"{len(bodies) - bad} of {len(bodies)} objects within all three bounds."]
    out = args.out or REPO / "experiments" / "results" / (
        f"object_batching_{device.lower().replace(' ', '_')}{'_x64' if args.x64 else ''}.md"
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0 if bad == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
