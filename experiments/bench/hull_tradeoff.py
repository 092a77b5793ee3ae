"""Hull budget trade-off: fit of the hulls to the mesh vs the cost of an MJX step.

    python experiments/bench/hull_tradeoff.py                 # CPU, built-in objects
    python experiments/bench/hull_tradeoff.py --batch 4096    # on a GPU

For each (max_hulls H, max_vertices V): the hull fit (union/mesh volume, surface within 2 mm) over
a set of built-in objects that need several hulls, and the time of one batched MJX step
(impl="jax") of a scene with the Rutgers hand, a floor and one free object made of H convex mesh
geoms of V vertices (the hulls of `--scene-object`, padded like the environment will), the object
resting on the floor. Times are the median of 5 runs of 20 steps after compiling; compile time
is reported apart. Writes experiments/results/hull_tradeoff_<device>.md.
"""

from __future__ import annotations

import argparse
import datetime
import statistics
import sys
import time
from pathlib import Path

import jax
import mujoco
import numpy as np
from mujoco import mjx

from xhand_mjx import hands
from xhand_mjx.objects.decompose import DecomposeSettings
from xhand_mjx.objects.prepare import PrepareSettings, prepare_builtin

REPO = Path(__file__).resolve().parents[2]  # the repo root: experiments/<room>/<script>.py
OBJECTS = ("mug", "hammer", "horn", "l_thick_short", "torus_R3.5_r1.5", "handle_c300", "lemon", "s_bend")
BUDGETS = ((4, 16), (8, 32), (16, 32), (8, 64))


def scene(hulls: np.ndarray, hand: hands.Hand) -> mujoco.MjModel:
    """Hand + floor + one free object whose geoms are the given hulls (H, V, 3)."""
    spec = mujoco.MjSpec.from_string(hand.xml)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1], pos=[0, 0, -0.15])
    body = spec.worldbody.add_body(name="object", pos=[0.12, 0, -0.15 - hulls[..., 2].min() + 1e-3])
    body.add_freejoint()
    for h, verts in enumerate(hulls):
        spec.add_mesh(name=f"hull{h}", uservert=verts.reshape(-1).tolist())
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"hull{h}", mass=0.1 / len(hulls))
    return spec.compile()


def step_time(model: mujoco.MjModel, batch: int) -> tuple[float, float]:
    mx = mjx.put_model(model, impl="jax")
    dx = jax.vmap(lambda _: mjx.make_data(model, impl="jax"))(np.arange(batch))
    qpos0 = np.tile(model.qpos0, (batch, 1))
    dx = dx.replace(qpos=qpos0)

    @jax.jit
    def run(d):
        return jax.lax.fori_loop(0, 20, lambda _, x: jax.vmap(mjx.step, in_axes=(None, 0))(mx, x), d)

    t0 = time.perf_counter()
    jax.block_until_ready(run(dx))
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        jax.block_until_ready(run(dx))
        times.append((time.perf_counter() - t0) / 20)
    return statistics.median(times), compile_s


def default_out(device: str) -> Path:
    return REPO / "experiments" / "results" / f"hull_tradeoff_{device.replace(' ', '_').lower()}.md"


def write(args, device: str, rows: list) -> None:
    base = rows[0][6]
    lines = [
        f"# Hull budget: fit vs MJX step cost ({device})",
        "",
        (
            f"- date {datetime.date.today()}, jax {jax.__version__}, mujoco {mujoco.__version__}, device {device}, "
            f"batch {args.batch}; command `python experiments/bench/hull_tradeoff.py --batch {args.batch}`"
        ),
        (
            f"- fit over {len(OBJECTS)} built-in objects: {', '.join(OBJECTS)}; step scene: Rutgers hand + floor + "
            f"`{args.scene_object}` as H mesh geoms (all H slots, fillers included)"
        ),
        "",
        (
            "| H | V | objects fitting [0.9, 1.15] and ≥ 99% within 2 mm | median union/mesh | worst coverage "
            "| step (ms, batch) | step vs first row | compile (s) |"
        ),
        "|---|---|---|---|---|---|---|---|",
    ]
    for H, V, ok, n, ratio, cov, t, c in rows:
        lines.append(
            f"| {H} | {V} | {ok} / {n} | {ratio:.3f} | {cov:.1%} | {t * 1e3:.2f} | {t / base:.2f}x | {c:.0f} |"
        )
    out = args.out or default_out(device)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--scene-object", default="mug")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    hand = hands.build("rutgers")
    device = jax.devices()[0].device_kind
    rows = []
    for H, V in BUDGETS:
        settings = PrepareSettings(decompose=DecomposeSettings(max_hulls=H, max_vertices=V))
        objs = prepare_builtin(settings=settings, names=OBJECTS, progress=False)
        fits = [o.fit for o in objs]
        passing = sum(0.9 <= f["volume_ratio"] <= 1.15 and f["coverage_2mm"] >= 0.99 for f in fits)
        scene_obj = next(o for o in objs if o.name == args.scene_object)
        t, c = step_time(scene(scene_obj.hulls.vertices, hand), args.batch)
        rows.append(
            (
                H,
                V,
                passing,
                len(objs),
                statistics.median(f["volume_ratio"] for f in fits),
                min(f["coverage_2mm"] for f in fits),
                t,
                c,
            )
        )
        print(rows[-1], flush=True)
        write(args, device, rows)
    print((args.out or default_out(device)).read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
