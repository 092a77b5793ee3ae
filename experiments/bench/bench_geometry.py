"""Benchmark: full IBS evaluations per second (one env each) and Q1 evaluations per second.

    python experiments/bench/bench_geometry.py                      # the full sweep (GPU)
    python experiments/bench/bench_geometry.py --envs 1,16,64 --points 1024 --cells 0.008 --no-q1   # CPU

Scene: the Shadow hand at rest, its palm 4-12 cm from the built-in `mug` (on the floor), facing
it from a random direction of the upper hemisphere with a random roll: every env sees a different
pose, so the IBS is a real surface of ~1-2k cells. For each (cell size, N, envs) the jitted,
vmapped `sample_ibs` is compiled once (compile time reported apart) and timed over repeats; the
grid pass alone (`ibs_cells`: f at every cell and the sign-change mask) is timed too, to show
where the time goes. Envs run in chunks (`lax.map`) of at most --chunk, which bounds memory.

Roofline lower bound per IBS, from counted operations (see `ibs_costs`): flops of the grid pass
(hand primitives and the object SDF at every cell of the cube) plus those of the projection of
the IBS cells, against the card's FP32 peak; bytes: the SDF reads (8 corner values per trilinear
lookup) and the output, against its memory bandwidth. Prints JSON lines and a markdown table,
written to --out.
"""

from __future__ import annotations

import argparse
import datetime
import functools
import json
import sys
from pathlib import Path

# experiments/ on the path (whether run from the repo root or from this folder): the helpers the
# scripts share are in experiments/common.py
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp
import numpy as np
from common import timed

from xhand_mjx import hands
from xhand_mjx.geometry.hand_distance import hand_sdf, make_hand_primitives
from xhand_mjx.geometry.ibs import HandPose, IbsConfig, cell_grid, first_cells, ibs_cells, sample_ibs
from xhand_mjx.geometry.scene_distance import ScenePose, scene_sdf
from xhand_mjx.objects.meshio import load_mesh
from xhand_mjx.objects.prepare import BUILTIN_DIR
from xhand_mjx.objects.sdf import build_sdf

REPO = Path(__file__).resolve().parents[2]  # the repo root: experiments/<room>/<script>.py
# Peak FP32 (non-tensor) FLOP/s and HBM bandwidth, from the vendors' datasheets (SXM parts).
CARDS = {"H100": (67e12, 3.35e12), "H200": (67e12, 4.8e12)}


def random_hand_poses(hand, n: int, centre: np.ndarray, seed: int = 0):
    """n rigid placements of the rest hand: palm normal toward `centre` from the upper
    hemisphere at 4-12 cm, random roll. Returns a batched HandPose (world frame)."""
    data = hand.rest_data()
    prims = make_hand_primitives(hand)
    ids = np.asarray(prims.geom_id)
    pos0, rot0 = data.geom_xpos[ids], data.geom_xmat[ids].reshape(-1, 3, 3)
    palm0 = data.site_xpos[hand.model.site("kp_palm_centre").id]
    rng = np.random.default_rng(seed)
    poses = []
    for _ in range(n):
        d = rng.normal(size=3)
        d[2] = abs(d[2]) + 0.2
        d /= np.linalg.norm(d)
        x = -d  # palm normal (palm frame x) points at the object
        up = np.cross(x, rng.normal(size=3))
        y = up / np.linalg.norm(up)
        rot = np.stack([x, y, np.cross(x, y)], axis=1)  # palm frame axes in world (rest: identity)
        palm = centre + d * rng.uniform(0.04, 0.12)
        t = palm - rot @ palm0
        poses.append((t + pos0 @ rot.T, rot @ rot0, palm, rot))
    stack = lambda i, dt=jnp.float32: jnp.asarray(np.stack([p[i] for p in poses]), dt)
    return prims, HandPose(prim_pos=stack(0), prim_rot=stack(1), palm_centre=stack(2), palm_rot=stack(3))


def ibs_costs(cfg: IbsConfig, n_prims: int, ibs_cells_found: float) -> tuple[float, float]:
    """(flops, bytes) of one IBS, counted from the code's arithmetic (lower bounds)."""
    cube = (2 * cfg.half_cells + 1) ** 3
    hand_flops = n_prims * 45  # transform 18, both local distances ~25, min 2
    # object frame 18, box clamps ~20, trilinear value ~40, far-field bound (2 points x
    # (value + 6 for the smooth gradient) trilinear) ~600, floor and min ~4
    scene_flops, scene_reads = 680, 15 * 8 * 4
    grid = cube * (hand_flops + scene_flops + 60)  # + the max filter (27 compares)
    full_point = 2 * hand_flops + scene_flops + 300  # features at the nearest primitive
    project = cfg.max_cells * (cfg.newton_steps + 1) * full_point
    flops = grid + project
    bytes_ = cube * scene_reads + cfg.max_cells * (cfg.newton_steps + 1) * scene_reads + cfg.n_points * 18 * 4
    return float(flops), float(bytes_)


def bench_ibs(args, hand, sdf, card):
    rows = []
    centre = np.zeros(3)  # the mesh is centred at its centre of mass
    variants = [
        (cell, n_points, capacity, steps, blocks, select, kernels)
        for cell in args.cells
        for n_points in args.points
        for capacity in args.max_cells
        for steps in args.newton_steps
        for blocks in args.blocks
        for select in args.select
        for kernels in args.kernels
        if capacity >= n_points
    ]
    for cell, n_points, capacity, steps, blocks, select, kernels in variants:
        cfg = IbsConfig(
            cell=cell,
            n_points=n_points,
            max_cells=capacity,
            newton_steps=steps,
            blocks=blocks,
            select=select,
            kernels=kernels,
        )
        for envs in args.envs:
            prims, poses = random_hand_poses(hand, envs, centre)
            scene = ScenePose(sdf=sdf, obj_pos=jnp.zeros(3), obj_rot=jnp.eye(3), floor_z=jnp.float32(args.floor_z))
            keys = jax.random.split(jax.random.PRNGKey(0), envs)
            chunk = min(envs, args.chunk)

            # prims and scene are arguments, not closure constants: XLA would fold them
            def run(prims, scene, poses, keys, cfg=cfg, chunk=chunk):
                one = lambda pk: sample_ibs(cfg, prims, pk[0], scene, pk[1])
                return jax.lax.map(one, (poses, keys), batch_size=chunk)

            def grid_only(prims, scene, poses, cfg=cfg, chunk=chunk):
                one = lambda p: jnp.sum(ibs_cells(cfg, prims, p, scene)[0])
                return jax.lax.map(one, poses, batch_size=chunk)

            def grid_compact(prims, scene, poses, cfg=cfg, chunk=chunk):  # + choosing the cells
                one = lambda p: jnp.sum(first_cells(cfg, *ibs_cells(cfg, prims, p, scene)[:2]))
                return jax.lax.map(one, poses, batch_size=chunk)

            def grid_part(prims, scene, poses, part, cfg=cfg, chunk=chunk):
                # one distance alone at the ball's cells: where the grid pass spends its time
                offsets = jnp.asarray(cell_grid(cfg)[0][cell_grid(cfg)[1]])

                def one(p):
                    world = p.palm_centre + offsets @ p.palm_rot.T
                    if part == "hand":
                        return jnp.sum(hand_sdf(prims, p.prim_pos, p.prim_rot, world)[0])
                    return jnp.sum(scene_sdf(scene, world))

                return jax.lax.map(one, poses, batch_size=chunk)

            repeats = max(2, min(20, int(args.budget_s * 4096 / max(envs, 1) / 10)))
            compile_s, dt, out = timed(jax.jit(run), prims, scene, poses, keys, repeats=repeats)
            _, dt_grid, _ = timed(jax.jit(grid_only), prims, scene, poses, repeats=repeats)
            _, dt_compact, _ = timed(jax.jit(grid_compact), prims, scene, poses, repeats=repeats)
            dt_part = {
                part: timed(jax.jit(functools.partial(grid_part, part=part)), prims, scene, poses, repeats=repeats)[1]
                for part in ("hand", "scene")
            }
            flops, bytes_ = ibs_costs(cfg, len(prims.kind), float(np.mean(out.n_cells)))
            row = {
                "cell_mm": cell * 1e3,
                "N": n_points,
                "envs": envs,
                "capacity": cfg.max_cells,
                "newton_steps": cfg.newton_steps,
                "blocks": cfg.blocks,
                "select": cfg.select,
                "kernels": cfg.kernels,
                "ibs_per_s": envs / dt,
                "mean_blocks": float(np.mean(out.n_blocks)),
                "block_overflow_envs": int(np.sum(np.asarray(out.n_blocks) > cfg.blocks)) if cfg.blocks else 0,
                "batch_ms": dt * 1e3,
                "grid_pass_share": dt_grid / dt,
                "compile_s": compile_s,
                "compaction_share": (dt_compact - dt_grid) / dt,
                "grid_hand_share": dt_part["hand"] / dt,
                "grid_scene_share": dt_part["scene"] / dt,
                "mean_cells": float(np.mean(out.n_cells)),
                "max_cells": int(np.max(out.n_cells)),
                "overflow_envs": int(np.sum(np.asarray(out.n_cells) > cfg.max_cells)),
                "mean_valid": float(np.mean(np.sum(out.valid, axis=-1))),
                "gflop_per_ibs": flops / 1e9,
                "mb_per_ibs": bytes_ / 1e6,
            }
            if card:
                peak_flops, bandwidth = CARDS[card]
                bound = max(flops / peak_flops, bytes_ / bandwidth)
                row |= {"roofline_ibs_per_s": 1 / bound, "share_of_roofline": (envs / dt) * bound}
            print(json.dumps(row), flush=True)
            rows.append(row)
    return rows


def _blocks_cell(r: dict) -> str:
    """The blocks column: 'dense', or the budget with the mean blocks needed and the envs over it."""
    if not r["blocks"]:
        return "dense"
    return f"{r['blocks']} ({r['mean_blocks']:.0f}, {r['block_overflow_envs']})"


def bench_q1(args):
    from xhand_mjx.geometry.q1 import q1

    rows = []
    hand = hands.load("shadow")
    k = len(hand.sidecar["contact_points"])
    rng = np.random.default_rng(0)
    for batch in args.q1_batches:
        # contact sets on a 4 cm sphere: random points of its surface, outward normals, small gaps
        n = rng.normal(size=(batch, k, 3))
        n /= np.linalg.norm(n, axis=-1, keepdims=True)
        pts = jnp.asarray(0.04 * n, jnp.float32)
        dist = jnp.asarray(rng.uniform(-0.003, 0.01, (batch, k)), jnp.float32)
        valid = jnp.ones((batch, k), bool)
        normals = jnp.asarray(n, jnp.float32)
        out = {}
        for mode in ("fast", "exact"):
            fn = jax.jit(jax.vmap(lambda p, d, nn, v, mode=mode: q1(p, d, nn, v, mode=mode)))
            compile_s, dt, val = timed(fn, pts, dist, normals, valid, repeats=5)
            out[mode] = np.asarray(val)
            rows.append({"q1_mode": mode, "batch": batch, "q1_per_s": batch / dt, "compile_s": compile_s})
            print(json.dumps(rows[-1]), flush=True)
        ok = out["exact"] > 0
        ratio = out["fast"][ok] / out["exact"][ok]
        rows.append(
            {
                "q1_mode": "fast/exact",
                "batch": batch,
                "ratio_mean": float(ratio.mean()),
                "ratio_max": float(ratio.max()),
                "positive": int(ok.sum()),
            }
        )
        print(json.dumps(rows[-1]), flush=True)
    return rows


def write_table(path: Path, args, device: str, ibs_rows, q1_rows):
    lines = [
        f"# Geometry benchmark ({device})",
        "",
        (
            f"- date {datetime.date.today()}, jax {jax.__version__}, device {device}; command "
            f"`python experiments/bench/bench_geometry.py {' '.join(args.argv)}`"
        ),
        (
            "- scene: Shadow hand (18 primitives) at random poses 4-12 cm from the built-in mug, floor; "
            "ball 16 cm; one IBS = one env"
        ),
        "",
        (
            "Shares are of the full IBS time: the grid pass (f at the ball's cells and the IBS-cell mask), and within "
            "it the hand distance and the scene distance alone at those cells; compaction: choosing the cells to "
            "project (`first_cells`); the rest is the projection, the counts and the sampling. Valid: mean valid "
            "points of the N returned."
        ),
        "",
        (
            "| cell mm | N | capacity | Newton steps | blocks (mean needed, envs over) | select | kernels | envs | IBS/s | batch ms | grid pass share | hand / scene share | compaction share | "
            "cells found (mean / max) | valid of N | GFLOP / IBS | MB / IBS | roofline IBS/s | share of roofline | compile s |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in ibs_rows:
        lines.append(
            f"| {r['cell_mm']:.0f} | {r['N']} | {r['capacity']} | {r['newton_steps']} | {_blocks_cell(r)} "
            f"| {r['select']} | {r.get('kernels', 'jax')} | {r['envs']} | {r['ibs_per_s']:,.0f} | {r['batch_ms']:.1f} "
            f"| {r['grid_pass_share']:.0%} | {r['grid_hand_share']:.0%} / {r['grid_scene_share']:.0%} "
            f"| {r['compaction_share']:.0%} "
            f"| {r['mean_cells']:.0f} / {r['max_cells']} | {r['mean_valid']:.0f} | {r['gflop_per_ibs']:.3f} "
            f"| {r['mb_per_ibs']:.1f} | {r.get('roofline_ibs_per_s', float('nan')):,.0f} "
            f"| {r.get('share_of_roofline', float('nan')):.1%} | {r['compile_s']:.1f} |"
        )
    if q1_rows:
        lines += ["", "| Q1 mode | batch | Q1/s | compile s | fast/exact mean / max |", "|---|---|---|---|---|"]
        for r in q1_rows:
            if r["q1_mode"] == "fast/exact":
                lines.append(
                    f"| fast/exact | {r['batch']} | | | {r['ratio_mean']:.3f} / {r['ratio_max']:.3f} "
                    f"({r['positive']} grasps with Q1 > 0) |"
                )
            else:
                lines.append(f"| {r['q1_mode']} | {r['batch']} | {r['q1_per_s']:,.0f} | {r['compile_s']:.1f} | |")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--envs", default="1,1024,4096,16384")
    ap.add_argument("--points", default="1024,4096")
    ap.add_argument("--cells", default="0.008,0.006")
    ap.add_argument(
        "--max-cells",
        default=str(IbsConfig().max_cells),
        help="IBS cells projected (capacity), comma list; values below N are skipped",
    )
    ap.add_argument("--newton-steps", default=str(IbsConfig().newton_steps), help="comma list")
    ap.add_argument("--blocks", default="0", help="comma list of IbsConfig.blocks (0: the dense grid pass)")
    ap.add_argument("--select", default=IbsConfig().select, help="comma list of IbsConfig.select (sort, rank)")
    ap.add_argument("--kernels", default=IbsConfig().kernels, help="comma list of IbsConfig.kernels (jax, warp)")
    ap.add_argument("--chunk", type=int, default=4096, help="envs per lax.map step (bounds memory)")
    ap.add_argument("--budget-s", type=float, default=1.0, help="rough seconds of timing per row")
    ap.add_argument("--floor-z", type=float, default=None)
    ap.add_argument("--no-q1", action="store_true")
    ap.add_argument("--q1-batches", default="1024,4096")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    args.argv = sys.argv[1:]
    args.envs = [int(v) for v in args.envs.split(",")]
    args.points = [int(v) for v in args.points.split(",")]
    args.cells = [float(v) for v in args.cells.split(",")]
    args.q1_batches = [int(v) for v in args.q1_batches.split(",")]
    args.max_cells = [int(v) for v in args.max_cells.split(",")]
    args.newton_steps = [int(v) for v in args.newton_steps.split(",")]
    args.blocks = [int(v) for v in args.blocks.split(",")]
    args.select = args.select.split(",")
    args.kernels = args.kernels.split(",")

    dev = jax.devices()[0]
    device = dev.device_kind if dev.platform != "cpu" else f"CPU ({__import__('os').cpu_count()} cores)"
    card = next((c for c in CARDS if c in device), None)
    hand = hands.load("shadow")
    mug = load_mesh(BUILTIN_DIR / "test" / "mug.obj", units="m")
    sdf = build_sdf(mug.vertices, mug.faces, 64, 0.02)
    if args.floor_z is None:
        args.floor_z = float(mug.vertices[:, 2].min())
    ibs_rows = bench_ibs(args, hand, sdf, card)
    q1_rows = [] if args.no_q1 else bench_q1(args)
    slug = device.lower().replace(" ", "_").replace("(", "").replace(")", "")
    write_table(
        args.out or REPO / "experiments" / "results" / f"bench_geometry_{slug}.md", args, device, ibs_rows, q1_rows
    )


if __name__ == "__main__":
    main()
