"""Prepare an object set and report, per object, how well hulls and SDF grid fit the mesh.

    python experiments/prep/prepare_objects.py --set ycb        # the 25 YCB test objects (XHAND_YCB_DIR)
    python experiments/prep/prepare_objects.py --set builtin    # the built-in set in src/xhand_mjx/data/objects/
    python experiments/prep/prepare_objects.py --set DIR        # any folder of meshes

Columns: hulls and their largest vertex count; mesh volume; union-of-hulls volume / mesh volume
(Monte Carlo, 200k points); share of 20k surface samples within 2 mm of the union (exact distance
to the hulls' triangles); the two parts of the symmetric difference, union outside the mesh and
mesh outside the union, as shares of the mesh volume (points labelled inside the mesh exactly, by
ray parity, 60k of them inside; the hulls' facets are moved in where that lowers their sum, so
the union/mesh ratio alone can hide a trade of one for the other); SDF error against the exact mesh distance (brute force over all
triangles) at 2,000 points near the surface (offset along the normal by U(-1, 1) cm; median and
95th percentile, mm, and as a fraction of a grid cell) and at 2,000 points 5-15 cm out by exact
distance, drawn in the box grown by 15 cm (relative error, median and 95th percentile); time to
prepare (s, 0 when it came from the cache).
Writes experiments/results/objects_<set>.md and .json.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
import sys
from pathlib import Path

# experiments/ on the path (whether run from the repo root or from this folder): the helpers the
# scripts share are in experiments/common.py
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax.numpy as jnp
import numpy as np
import trimesh
from common import YCB_MAX_HULLS, ycb_folder, ycb_meshes, ycb_settings

from xhand_mjx.objects.decompose import SolidSamples, inside_union
from xhand_mjx.objects.prepare import PrepareSettings, prepare_loaded
from xhand_mjx.objects.sdf import mesh_sdf, query, sdf_distance

REPO = Path(__file__).resolve().parents[2]  # the repo root: experiments/<room>/<script>.py


def sdf_errors(obj, seed: int = 0) -> dict:
    """SDF grid vs exact mesh distance, near the surface and 5-15 cm away."""
    rng = np.random.default_rng(seed)
    mesh = trimesh.Trimesh(obj.vertices, obj.faces, process=False)
    surface, face = trimesh.sample.sample_surface(mesh, 4000, seed=seed)
    normals = mesh.face_normals[face]
    near = surface[:2000] + normals[:2000] * rng.uniform(-0.01, 0.01, (2000, 1))
    # Points 5-15 cm from the surface by exact distance (an offset along the normal can come
    # back near the surface of a concave object, where a relative error means nothing).
    lo, hi = mesh.bounds
    candidates = rng.uniform(lo - 0.15, hi + 0.15, (40_000, 3))
    d = mesh_sdf(obj.vertices, obj.faces, candidates)
    in_range = (d >= 0.05) & (d <= 0.15)
    cell = float(obj.sdf.spacing)
    out = {}
    for label, pts, exact in (
        ("near", near, mesh_sdf(obj.vertices, obj.faces, near)),
        ("far", candidates[in_range][:2000], d[in_range][:2000]),
    ):
        approx = np.asarray(query(obj.sdf, jnp.asarray(pts, jnp.float32))[0])
        err = np.abs(approx - exact)
        if label == "near":
            out |= {
                "near_median_mm": 1e3 * float(np.median(err)),
                "near_p95_mm": 1e3 * float(np.percentile(err, 95)),
                "near_p95_cells": float(np.percentile(err, 95)) / cell,
            }
        else:
            rel = err / np.abs(exact)
            out |= {"far_median_rel": float(np.median(rel)), "far_p95_rel": float(np.percentile(rel, 95))}
    return out


def difference(obj, seed: int = 12345) -> dict:
    """The union of hulls outside the mesh and the mesh outside the union, / the mesh volume, on
    points independent of those the decomposition used (its seed is 0)."""
    mesh = trimesh.Trimesh(obj.vertices, obj.faces, process=False)
    solid = SolidSamples(mesh, lambda p: sdf_distance(obj.sdf, p), seed=seed)
    held = inside_union(obj.hulls.hulls, solid.points)
    share = solid.volume_per_point / obj.volume
    return {
        "outside": float(np.sum(held & ~solid.inside) * share),
        "uncovered": float(np.sum(~held & solid.inside) * share),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--set", default="ycb", help="ycb, builtin, or a folder of meshes")
    ap.add_argument("--max-hulls", type=int, default=PrepareSettings().decompose.max_hulls)
    ap.add_argument(
        "--max-hulls-for",
        action="append",
        default=None,
        metavar="NAME=N",
        help="a hull ceiling for one object (repeatable; ycb default: "
        + ", ".join(f"{k}={v}" for k, v in YCB_MAX_HULLS.items())
        + ")",
    )
    ap.add_argument("--max-vertices", type=int, default=PrepareSettings().decompose.max_vertices)
    ap.add_argument("--sdf-resolution", type=int, default=PrepareSettings().sdf_resolution)
    ap.add_argument(
        "--out", type=Path, default=None, help="markdown file (default experiments/results/objects_<set>.md)"
    )
    args = ap.parse_args()
    from xhand_mjx.objects.decompose import DecomposeSettings

    settings = PrepareSettings(DecomposeSettings(args.max_hulls, args.max_vertices), args.sdf_resolution)
    ceilings = dict(YCB_MAX_HULLS) if args.set == "ycb" else {}
    ceilings.update({k: int(v) for k, v in (a.split("=") for a in args.max_hulls_for or [])})
    if args.set == "builtin":
        from xhand_mjx.objects.meshio import load_mesh
        from xhand_mjx.objects.prepare import BUILTIN_DIR, builtin_manifest

        entries = builtin_manifest()
        meshes = [dataclasses.replace(load_mesh(BUILTIN_DIR / e["file"], units="m"), name=e["name"]) for e in entries]
        skipped, label = [], "builtin"
    else:
        folder = ycb_folder() if args.set == "ycb" else Path(args.set)
        if not folder.is_dir():
            print(f"error: no folder {folder}", file=sys.stderr)
            return 1
        meshes, skipped = ycb_meshes(folder)
        label = folder.name
    out = args.out or REPO / "experiments" / "results" / f"objects_{label}.md"
    rows, n_failed = [], 0
    for mesh in meshes:  # one at a time, the report rewritten after each: a long run keeps its work
        done, failed = prepare_loaded([mesh], ycb_settings(settings, mesh.name, ceilings), progress=False)
        skipped += failed
        n_failed += len(failed)
        for o in done:
            valid = o.hulls.valid
            rows.append(
                {
                    "name": o.name,
                    "hulls": int(valid.sum()),
                    "max_vertices": int(o.hulls.counts[valid].max()),
                    "volume_cm3": o.volume * 1e6,
                    **o.fit,
                    **difference(o),
                    **sdf_errors(o),
                    "cached": o.from_cache,
                    "prepare_s_first": o.seconds,
                }
            )
            print(f"{o.name}: {rows[-1]}", flush=True)
        write_report(
            out, label, args, settings, rows, skipped, done=len(rows) + n_failed, total=len(meshes), ceilings=ceilings
        )
    if not meshes:
        write_report(out, label, args, settings, rows, skipped, done=0, total=0, ceilings=ceilings)
    print(out.read_text())
    return 0


def write_report(
    out: Path,
    label: str,
    args,
    settings,
    rows: list[dict],
    skipped,
    done: int,
    total: int,
    ceilings: dict | None = None,
) -> None:
    ok_fit = [r for r in rows if 0.9 <= r["volume_ratio"] <= 1.15 and r["coverage_2mm"] >= 0.99]
    import jax

    lines = [
        f"# Prepared objects: {label}",
        "",
        f"- date: {datetime.date.today()}, command: `python experiments/prep/prepare_objects.py --set {args.set}`",
        (
            f"- settings: {settings.decompose.coacd_hulls} CoACD parts, split further where they do not fit up to "
            f"max_hulls {args.max_hulls}; max_vertices {args.max_vertices}, SDF {args.sdf_resolution} "
            f"samples on the longest side, margin 2 cm; jax {jax.__version__} on {jax.devices()[0].device_kind}, "
            f"{os.cpu_count()} CPU cores (times: wall clock, with whatever else the machine ran)"
            + (
                "; max_hulls for single objects (YCB_MAX_HULLS in experiments/common.py says why): "
                + ", ".join(f"{k} {v}" for k, v in ceilings.items())
                if ceilings
                else ""
            )
        ),
        f"- hull fit within [0.9, 1.15] x volume and >= 99% of the surface within 2 mm: {len(ok_fit)} of {len(rows)}"
        + ("" if done == total else f" (partial: {done} of {total} objects so far)"),
        "",
        (
            "| object | hulls | max verts | cm³ | union/mesh | surface ≤ 2 mm | outside / uncovered "
            "| SDF near median / p95 (mm) | p95 (cells) | SDF 5-15 cm median / p95 (rel) | prepare (s) |"
        ),
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        flag = "" if r in ok_fit else " ⚠"
        lines.append(
            f"| {r['name']}{flag} | {r['hulls']} | {r['max_vertices']} | {r['volume_cm3']:.1f} | {r['volume_ratio']:.3f} "
            f"| {r['coverage_2mm']:.1%} | {r['outside']:.3f} / {r['uncovered']:.3f} "
            f"| {r['near_median_mm']:.2f} / {r['near_p95_mm']:.2f} | {r['near_p95_cells']:.2f} "
            f"| {r['far_median_rel']:.4f} / {r['far_p95_rel']:.4f} | {r['prepare_s_first']:.1f} |"
        )
    if skipped:
        lines += ["", "Skipped:", ""] + [f"- `{s.path.name}` ({s.path.parent.name}): {s.reason}" for s in skipped]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    sys.exit(main())
