"""How the physics hulls (objects.physics_hulls) fit each object, beside its geometric hulls and SDF.

    python experiments/probes/physics_fit.py                      # the built-in set, budget 8 x 32
    python experiments/probes/physics_fit.py --budgets 8x32,4x32  # several budgets side by side

Per object: the prepared (geometric) hulls; per budget, the physics hulls, their largest vertex
count and largest merged face (MJX's polygon, capped at 20), the union's volume over the mesh's
(Monte Carlo, 100k points; above 1 where a cavity or a gap was filled) and the share of 10k
surface samples within 2 and 3 mm of the union (exact distance to the hulls' triangles). The SDF
columns (p95 error near the surface, mm) come from experiments/results/objects_builtin.json, made
with the same preparation settings. Writes experiments/results/physics_fit_builtin.md.
"""

from __future__ import annotations

import argparse
import datetime
import json
from pathlib import Path

import trimesh

from xhand_mjx.objects.physics_hulls import HullBudget, physics_fit, physics_hulls
from xhand_mjx.objects.prepare import prepare_builtin

REPO = Path(__file__).resolve().parents[2]  # the repo root: experiments/<room>/<script>.py
RESULTS = REPO / "experiments" / "results"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--budgets", default="8x32", help="HxV,... physics budgets")
    ap.add_argument("--out", type=Path, default=RESULTS / "physics_fit_builtin.md")
    args = ap.parse_args()
    budgets = [HullBudget(*map(int, b.split("x"))) for b in args.budgets.split(",")]
    sdf = {r["name"]: r for r in json.loads((RESULTS / "objects_builtin.json").read_text())}
    objects = prepare_builtin(progress=False)
    head = "| object | split | hulls (geometric) |"
    rule = "|---|---|---|"
    for b in budgets:
        tag = f"{b.max_hulls}x{b.max_vertices}"
        head += f" {tag}: hulls / max verts / largest face | {tag}: union/mesh | {tag}: <= 2 mm | {tag}: <= 3 mm |"
        rule += "---|---|---|---|"
    head += " SDF near p95 (mm) |"
    rule += "---|"
    lines, summary = [head, rule], {b: {"filled": 0, "cov3": 0} for b in budgets}
    for obj in objects:
        mesh = trimesh.Trimesh(obj.vertices, obj.faces, process=False)
        split = "test" if "/test/" in obj.source else "train"
        row = f"| {obj.name} | {split} | {int(obj.hulls.valid.sum())} |"
        for b in budgets:
            fit = physics_fit(mesh, physics_hulls(obj.hulls.hulls, b))
            row += (
                f" {fit['hulls']} / {fit['max_vertices']} / {fit['largest_face']} | {fit['volume_ratio']:.3f} "
                f"| {fit['coverage_2mm']:.1%} | {fit['coverage_3mm']:.1%} |"
            )
            summary[b]["filled"] += fit["volume_ratio"] > 1.15
            summary[b]["cov3"] += fit["coverage_3mm"] >= 0.99
        s = sdf.get(obj.name)
        row += f" {s['near_p95_mm']:.2f} |" if s else " - |"
        lines.append(row)
        print(row, flush=True)
    notes = [
        f"- {b.max_hulls} x {b.max_vertices}: {summary[b]['cov3']} of {len(objects)} objects with >= 99% of "
        f"the surface within 3 mm; {summary[b]['filled']} with union/mesh above 1.15 (a cavity or gap filled)"
        for b in budgets
    ]
    doc = [
        f"# Physics hulls of the built-in objects ({', '.join(f'{b.max_hulls}x{b.max_vertices}' for b in budgets)})",
        "",
        f"- date {datetime.date.today()}, command `python experiments/probes/physics_fit.py --budgets {args.budgets}`",
        (
            "- the geometric hulls are the prepared ones (objects.decompose: up to 64 x 64, fitted within "
            "[0.9, 1.15] x the volume and 99% of the surface within 2 mm); the IBS, rewards and clearance read "
            "the SDF, not these"
        ),
        *notes,
        "",
        *lines,
    ]
    args.out.write_text("\n".join(doc) + "\n")
    print("\n".join(notes))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
