"""How the physics hulls (objects.physics_hulls) fit each object, beside its geometric hulls and SDF.

    python experiments/probes/physics_fit.py                      # the built-in set, budget 8 x 32
    python experiments/probes/physics_fit.py --budgets 8x32,4x32  # several budgets side by side
    python experiments/probes/physics_fit.py --set ycb            # the 25 YCB test objects (XHAND_YCB_DIR)
    python experiments/probes/physics_fit.py --set DIR            # any folder of meshes, as prepare_objects.py

Per object: the prepared (geometric) hulls; per budget, the physics hulls, their largest vertex
count and largest merged face (MJX's polygon, capped at 20), the union's volume over the mesh's
(Monte Carlo, 100k points; above 1 where a cavity or a gap was filled) and the share of 10k
surface samples within 2 and 3 mm of the union (exact distance to the hulls' triangles). The SDF
columns (p95 error near the surface, mm) come from experiments/results/objects_<set>.json where
prepare_objects.py wrote one, with the same preparation settings (a folder's objects get the
same hull ceilings there and here, common.ycb_settings, so both read the same cache entries).
Writes experiments/results/physics_fit_<set>.md (<set>: builtin, or the folder's name).
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

# experiments/ on the path (whether run from the repo root or from this folder): the helpers the
# scripts share are in experiments/common.py
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import trimesh
from common import YCB_MAX_HULLS, ycb_folder, ycb_meshes, ycb_settings

from xhand_mjx.objects.physics_hulls import HullBudget, physics_fit, physics_hulls
from xhand_mjx.objects.prepare import PrepareSettings, prepare_builtin, prepare_loaded

REPO = Path(__file__).resolve().parents[2]  # the repo root: experiments/<room>/<script>.py
RESULTS = REPO / "experiments" / "results"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--budgets", default="8x32", help="HxV,... physics budgets")
    ap.add_argument("--set", default="builtin", help="builtin, ycb (XHAND_YCB_DIR) or a folder of meshes")
    ap.add_argument("--out", type=Path, default=None, help="default experiments/results/physics_fit_<set>.md")
    args = ap.parse_args()
    folder = None if args.set == "builtin" else ycb_folder() if args.set == "ycb" else Path(args.set)
    label = "builtin" if folder is None else folder.name
    out = args.out or RESULTS / f"physics_fit_{label}.md"
    budgets = [HullBudget(*map(int, b.split("x"))) for b in args.budgets.split(",")]
    sdf_file = RESULTS / f"objects_{label}.json"
    sdf = {r["name"]: r for r in json.loads(sdf_file.read_text())} if sdf_file.exists() else {}
    if folder is None:
        objects = prepare_builtin(progress=False)
    else:
        if not folder.is_dir():
            print(f"error: no folder {folder}", file=sys.stderr)
            return 1
        meshes, _ = ycb_meshes(folder)
        objects = [
            o for m in meshes for o in prepare_loaded([m], ycb_settings(PrepareSettings(), m.name), progress=False)[0]
        ]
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
        split = "test" if folder is not None or "/test/" in obj.source else "train"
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
        (
            f"# Physics hulls of the {'built-in' if folder is None else label} objects "
            f"({', '.join(f'{b.max_hulls}x{b.max_vertices}' for b in budgets)})"
        ),
        "",
        (
            f"- date {datetime.date.today()}, command `python experiments/probes/physics_fit.py --budgets "
            f"{args.budgets} --set {args.set}`"
        ),
        (
            "- the geometric hulls are the prepared ones (objects.decompose: up to 64 x 64"
            + "".join(f", {n} up to {h} x 64" for n, h in YCB_MAX_HULLS.items() if folder is not None)
            + ", fitted within "
            "[0.9, 1.15] x the volume and 99% of the surface within 2 mm); the IBS, rewards and clearance read "
            "the SDF, not these"
        ),
        *notes,
        "",
        *lines,
    ]
    out.write_text("\n".join(doc) + "\n")
    print("\n".join(notes))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
