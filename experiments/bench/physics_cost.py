"""What an MJX physics step of the grasping scene costs, and which knobs buy it back.

    python experiments/bench/physics_cost.py --batch 4096            # on a GPU
    python experiments/bench/physics_cost.py --batch 8 --variants base,cheap   # CPU smoke run

Scene (`xhand_mjx.env.scene`): the Shadow hand, the floor, and the built-in `mug` as its first H
hulls (the prepared object has more; a prefix keeps the geometry real while H varies). The palm
faces down 2 cm above the mug with the fingers driven to 60% of their range, so the hand presses
the object and contacts are live. Each variant is a PhysicsConfig (solver iterations, MJX's
broad-phase cap `max_geom_pairs`, the contact cap `max_contact_points`) and a hull count H. Time
per physics step (batch) is the median of 5 runs of 20 vmapped steps after compiling (compile
time apart); `contacts` is the model's static contact count, `active` the mean number of
penetrating contacts per env after the run. Writes a markdown table to --out.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import statistics
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from xhand_mjx import hands
from xhand_mjx.env.scene import ObjectBody, PhysicsConfig, build_scene, env_model
from xhand_mjx.objects.prepare import prepare_builtin

REPO = Path(__file__).resolve().parents[2]  # the repo root: experiments/<room>/<script>.py
VARIANTS = {  # name: (H, PhysicsConfig kwargs)
    "solver100": (8, {"iterations": 100, "ls_iterations": 50}),  # the hand models' own solver caps
    "base": (8, {}),
    "pairs4": (8, {"max_geom_pairs": 4}),
    "pairs2": (8, {"max_geom_pairs": 2}),
    "pairs4_con32": (8, {"max_geom_pairs": 4, "max_contact_points": 32}),
    "iters4": (8, {"iterations": 4, "ls_iterations": 4, "max_geom_pairs": 4}),
    "h16_pairs4": (16, {"max_geom_pairs": 4}),
    "h32_pairs4": (32, {"max_geom_pairs": 4}),
    "h32_pairs2_con32": (32, {"max_geom_pairs": 2, "max_contact_points": 32}),
    "h1": (1, {}),
    "cheap": (2, {"iterations": 2, "ls_iterations": 2, "max_geom_pairs": 2}),  # smoke test only
}


def pressing_state(scene, batch: int, rng: np.random.Generator):
    """A batch of mjx.Data: palm down above the object, small random offsets, fingers closing."""
    m = scene.mj_model
    d = mujoco.MjData(m)
    hand_free = m.joint("hand_free").qposadr[0]
    obj_top = float(np.max(scene.mj_model.geom_aabb[m.geom("object_hull0").id, 3:]))  # rough
    d.qpos[:] = m.qpos0
    rot = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # palm normal -> -z
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.reshape(-1))
    mujoco.mj_forward(m, d)
    obj_z = d.xpos[m.body("object").id][2]
    root_rest = np.array([-0.012, 0.0, -0.05])  # root body in the palm frame at rest (mount)
    qs, mocap = [], []
    for _ in range(batch):
        palm = np.array([0.0, 0.0, obj_z + obj_top + 0.02]) + rng.uniform(-0.01, 0.01, 3)
        q = m.qpos0.copy()
        q[hand_free : hand_free + 3] = palm + rot @ root_rest
        q[hand_free + 3 : hand_free + 7] = quat
        qs.append(q)
        mocap.append(palm)
    lo, hi = m.actuator_ctrlrange.T
    ctrl = lo + 0.6 * (hi - lo)
    dx = jax.vmap(
        lambda q, p: mjx.make_data(m, impl="jax").replace(
            qpos=q,
            ctrl=jnp.asarray(ctrl, jnp.float32),
            mocap_pos=p[None],
            mocap_quat=jnp.asarray(quat[None], jnp.float32),
        )
    )(jnp.asarray(np.array(qs), jnp.float32), jnp.asarray(np.array(mocap), jnp.float32))
    return dx


def time_variant(hand, mug, name: str, batch: int, steps: int = 20):
    slots, kwargs = VARIANTS[name]
    physics = PhysicsConfig(**kwargs)
    h = mug.hulls
    body = ObjectBody.from_prepared(mug, slots=max(slots, int(h.valid.sum())))
    body = dataclasses.replace(
        body,
        hull_vertices=body.hull_vertices[:slots],
        hull_counts=body.hull_counts[:slots],
        hull_valid=body.hull_valid[:slots],
    )
    scene = build_scene(hand, [body], physics)
    dx = pressing_state(scene, batch, np.random.default_rng(0))
    idx = jnp.zeros(batch, jnp.int32)

    @jax.jit
    def run(model, d):
        models = env_model(model, scene.per_object, idx)
        step = jax.vmap(mjx.step, in_axes=(scene.model_axes, 0))
        return jax.lax.fori_loop(0, steps, lambda _, x: step(models, x), d)

    t0 = time.perf_counter()
    out = jax.block_until_ready(run(scene.model, dx))
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        jax.block_until_ready(run(scene.model, dx))
        times.append((time.perf_counter() - t0) / steps)
    contact = out._impl.contact
    active = float(jnp.mean(jnp.sum(contact.dist < 0, axis=-1)))
    finite = bool(jnp.all(jnp.isfinite(out.qpos)))
    return {
        "variant": name,
        "H": slots,
        **dataclasses.asdict(physics),
        "batch": batch,
        "step_ms": statistics.median(times) * 1e3,
        "compile_s": compile_s,
        "contacts": int(contact.dist.shape[-1]),
        "active": active,
        "finite": finite,
    }


def write_table(out: Path, device: str, rows: list) -> None:
    base = rows[0]["step_ms"]
    lines = [
        f"# Physics step cost of the grasping scene ({device})",
        "",
        (
            f"- date {datetime.date.today()}, jax {jax.__version__}, mujoco {mujoco.__version__}, device {device}; "
            f"command `python experiments/bench/physics_cost.py {' '.join(sys.argv[1:])}`"
        ),
        (
            "- scene: Shadow hand pressing the built-in mug (its first H hulls, 64 vertices at most) on the floor; "
            "impl=jax; timestep 1/216 s"
        ),
        "",
        (
            "| variant | H | iterations / ls | max_geom_pairs | max_contact_points | step ms (batch) | vs first | "
            "physics steps/s | contacts (static) | active (mean) | finite | compile s |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['H']} | {r['iterations']} / {r['ls_iterations']} | {r['max_geom_pairs']} "
            f"| {r['max_contact_points']} | {r['step_ms']:.2f} | {r['step_ms'] / base:.2f}x "
            f"| {r['batch'] / r['step_ms'] * 1e3:,.0f} | {r['contacts']} | {r['active']:.1f} | {r['finite']} "
            f"| {r['compile_s']:.0f} |"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--variants", default=",".join(v for v in VARIANTS if v != "cheap"))
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    dev = jax.devices()[0]
    device = dev.device_kind if dev.platform != "cpu" else "CPU"
    hand = hands.load("shadow")
    (mug,) = prepare_builtin(names=("mug",), progress=False)
    dev_slug = device.lower().replace(" ", "_")
    out = args.out or REPO / "experiments" / "results" / f"physics_cost_{dev_slug}.md"
    rows = []
    for name in args.variants.split(","):
        rows.append(time_variant(hand, mug, name, args.batch))
        print(json.dumps(rows[-1]), flush=True)
        write_table(out, device, rows)  # after every row: a cut-off run keeps what it measured
    print(out.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
