"""Compare the built-in hands' link lengths and joint ranges with the reference models behind them.

    .venv/bin/python experiments/probes/hands_vs_reference.py --assets DIR [--out FILE] [--hands a,b]

Ours: `hands.build(name)` at the rest pose. Reference: the MJCF/URDF compiled with MuJoCo at qpos=0,
or, for Rutgers, the GraspIt DH chains of Rutgers.xml (mm) at all DOFs = 0. Prints the markdown
report and writes it (default experiments/results/hands_vs_reference.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import os
import re
import sys
import xml.etree.ElementTree as ET
from itertools import pairwise, zip_longest
from pathlib import Path

import mujoco
import numpy as np
import trimesh

from xhand_mjx import hands

REPO = Path(__file__).resolve().parents[2]  # the repo root: experiments/<room>/<script>.py


def _shown(path: Path) -> str:
    """The assets path as a reader can reproduce it: relative to the repo when it can be."""
    try:
        return os.path.relpath(Path(path).resolve(), REPO)
    except ValueError:
        return str(path)


SAME_ANCHOR = 2e-4  # m: joints closer than this share one anchor
LEN_TOL, RANGE_TOL = 0.10, 5.0  # flag: relative length difference, degrees at a range end
STRIP = ("right_hand_", "rh_", "j_")  # reference name prefixes dropped in the tables
FIVE = ("pinky", "ring", "middle", "index", "thumb")

# Reference joints per finger, base -> tip: a name prefix (MuJoCo tree order) or an explicit list.
SVH = {
    "pinky": ("Finger_Spread", "Pinky", "j13", "j17"),
    "ring": ("ring_spread", "Ring_Finger", "j12", "j16"),
    "middle": ("Middle_Finger_Proximal", "Middle_Finger_Distal", "j15"),
    "index": ("index_spread", "Index_Finger_Proximal", "Index_Finger_Distal", "j14"),
    "thumb": ("Thumb_Opposition", "Thumb_Flexion", "j3", "j4"),
}
REFERENCES = {
    "shadow": ("shadow_hand/right_hand.xml", {f: "rh_" + p for f, p in zip(FIVE, ("LF", "RF", "MF", "FF", "TH"))}),
    "schunk": ("schunk_svh/svh_right_hand.xml", {f: ["right_hand_" + n for n in names] for f, names in SVH.items()}),
    "mano": ("mano_urdf/mano.urdf", {f: f"j_{f}" for f in FIVE}),
    "rutgers": ("rutgers_graspit/Rutgers.xml", None),  # GraspIt DH, see rutgers_reference
    "allegro": ("wonik_allegro/right_hand.xml", dict(zip(FIVE[1:], ("rf", "mf", "ff", "th")))),
}
RUTGERS_CHAINS = ("thumb", "index", "middle", "ring", "pinky")  # chain 0..4 in Rutgers.xml

NOTE = """\
Lengths are distances between consecutive joint anchors along a finger (ours at the rest pose, the
reference at qpos=0); anchors within 0.2 mm of each other count as one (e.g. MCP abduction +
flexion), so zero-length links do not appear. Reference fingertip = the far end of the distal
link's collision geometry (the last joint's body and its joint-less children; all their geoms if
none collide): its largest projection onto the last segment direction (previous anchor -> last
anchor), measured from the last anchor. Rutgers: anchors from the DH chains (A = Rz(theta) Tz(d)
Tx(a) Rx(alpha) per joint, first listed chain transform outermost), distal geometry = the distal
link's stl_mm/ mesh in the frame after the last joint. Our `tip site` row is the fingertip keypoint
site, which the builder puts one capsule radius short of the link end (centre of the end cap); our
`geom end` row applies the reference's far-end rule to our distal capsule and is the like-for-like
one. Δ = ours − reference (relative for lengths); ⚠: |Δ| > 10 % or > 5° at either range end; `(r)`:
a tip-site row off by > 10 % only through the cap radius (its geom-end row is within 10 %)."""


@dataclasses.dataclass
class Chain:
    joints: list[str]
    anchors: np.ndarray  # (n, 3) metres
    ranges: list  # (lo, hi) degrees, or None if unlimited
    tip: np.ndarray  # far end of the distal geometry
    site: np.ndarray | None = None  # ours: the fingertip keypoint site


def last_dir(anchors: np.ndarray) -> np.ndarray:
    """Unit vector from the previous distinct anchor to the last one."""
    for p in anchors[-2::-1]:
        if np.linalg.norm(v := anchors[-1] - p) > SAME_ANCHOR:
            return v / np.linalg.norm(v)
    raise ValueError("finger has a single anchor: no last segment direction")


def geom_reach(m, d, g, origin, u) -> float:
    """max over the points p of geom g of (p - origin) . u (the geom's support function)."""
    s, t, G = m.geom_size[g], int(m.geom_type[g]), mujoco.mjtGeom
    ru = d.geom_xmat[g].reshape(3, 3).T @ u  # u in the geom frame
    base = float((d.geom_xpos[g] - origin) @ u)
    if t == G.mjGEOM_MESH:
        k = m.geom_dataid[g]
        return base + float((m.mesh_vert[m.mesh_vertadr[k] :][: m.mesh_vertnum[k]] @ ru).max())
    extent = {
        int(G.mjGEOM_BOX): lambda: np.abs(ru) @ s,
        int(G.mjGEOM_SPHERE): lambda: s[0],
        int(G.mjGEOM_CAPSULE): lambda: s[1] * abs(ru[2]) + s[0],
        int(G.mjGEOM_CYLINDER): lambda: s[1] * abs(ru[2]) + s[0] * np.hypot(ru[0], ru[1]),
        int(G.mjGEOM_ELLIPSOID): lambda: np.linalg.norm(s * ru),
    }
    return base + float(extent[t]())  # KeyError: a geom type not handled here


def mj_chain(m, d, names) -> Chain:
    """The chain of the named joints in a compiled model whose kinematics `d` holds."""
    ids = [m.joint(n).id for n in names]
    anchors = np.array([d.xanchor[i] for i in ids])
    ranges = [tuple(np.degrees(m.jnt_range[i])) if m.jnt_limited[i] else None for i in ids]
    bodies = {int(m.jnt_bodyid[ids[-1]])}
    for b in range(m.nbody):  # joint-less descendants (Allegro's *_tip); parents come first
        if m.body_parentid[b] in bodies and m.body_jntnum[b] == 0:
            bodies.add(b)
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] in bodies]
    colliding = [g for g in geoms if m.geom_contype[g] or m.geom_conaffinity[g]]
    u = last_dir(anchors)
    reach = max(geom_reach(m, d, g, anchors[-1], u) for g in colliding or geoms)
    return Chain(list(names), anchors, ranges, anchors[-1] + reach * u)


def mujoco_reference(path: Path, select: dict) -> dict[str, Chain]:
    m = mujoco.MjModel.from_xml_path(str(path))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)  # qpos0: every hinge at 0
    names = [m.joint(i).name for i in range(m.njnt)]
    pick = lambda s: [n for n in names if n.startswith(s)] if isinstance(s, str) else s
    return {f: mj_chain(m, d, pick(s)) for f, s in select.items()}


def rot(axis: str, deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    i, j = {"x": (1, 2), "y": (2, 0), "z": (0, 1)}[axis]
    T = np.eye(4)
    T[i, i], T[i, j], T[j, i], T[j, j] = c, -s, s, c
    return T


def trans(x: float, y: float, z: float) -> np.ndarray:
    return np.r_[np.c_[np.eye(3), [x, y, z]], [[0, 0, 0, 1]]]


def rutgers_reference(path: Path) -> dict[str, Chain]:
    """Forward kinematics of the GraspIt DH chains at all DOFs = 0, in metres."""
    chains = {}
    for ci, ch in enumerate(ET.parse(path).getroot().findall("chain")):
        T = np.eye(4)
        for el in ch.find("transform"):  # the first listed entry is the outermost factor
            if el.tag not in ("translation", "rotation"):
                raise ValueError(f"{path.name}: transform entry <{el.tag}> not handled")
            v = el.text.split()
            T = T @ (trans(*map(float, v)) if el.tag == "translation" else rot(v[1], float(v[0])))
        names, anchors, ranges = [], [], []
        for ji, j in enumerate(ch.findall("joint")):
            # theta "dN[*ratio][+offset]": at DOF value 0 only the offset is left
            theta = j.findtext("theta").strip()
            mt = re.fullmatch(r"d(\d+)(?:\*[-+\d.eE]+)?([-+][\d.eE]+)?", theta)
            if j.get("type") != "Revolute" or not mt:
                raise ValueError(f"{path.name} chain {ci} joint {ji}: not a plain revolute joint")
            names.append(f"chain{ci}.j{ji} (d{mt.group(1)})")
            anchors.append(T[:3, 3].copy())  # joint i turns about the z axis of the frame before it
            ranges.append((float(j.findtext("minValue")), float(j.findtext("maxValue"))))
            d, a, alpha = (float(j.findtext(k)) for k in ("d", "a", "alpha"))
            T = T @ rot("z", float(mt.group(2) or 0)) @ trans(a, 0, d) @ rot("x", alpha)
        stem = Path(ch.findall("link")[-1].text.strip()).stem  # distal link: frame after last joint
        verts = trimesh.load(path.parent / "stl_mm" / f"{stem}.stl", force="mesh").vertices
        pts = np.asarray(verts) @ T[:3, :3].T + T[:3, 3]
        anchors = np.array(anchors)
        u = last_dir(anchors / 1000.0)
        tip = anchors[-1] + float(((pts - anchors[-1]) @ u).max()) * u
        chains[RUTGERS_CHAINS[ci]] = Chain(names, anchors / 1000.0, ranges, tip / 1000.0)
    return chains


def our_chains(hand) -> dict[str, Chain]:
    m, d = hand.model, hand.rest_data()
    chains = {f["type"]: mj_chain(m, d, f["joints"]) for f in hand.sidecar["fingers"]}
    for f in hand.sidecar["fingers"]:
        chains[f["type"]].site = d.site_xpos[m.site(f["tip_site"]).id].copy()
    return chains


def short(name: str) -> str:
    return next((name[len(p) :] for p in STRIP if name.startswith(p)), name)


def anchor_groups(ch: Chain) -> list[tuple[str, np.ndarray]]:
    groups = []
    for name, a in zip(ch.joints, ch.anchors):
        if groups and np.linalg.norm(a - groups[-1][1]) < SAME_ANCHOR:
            groups[-1][0].append(short(name))
        else:
            groups.append(([short(name)], a))
    return [("+".join(n), a) for n, a in groups]


def segments(ch: Chain) -> tuple[list[tuple[str, float]], str, float, float | None]:
    """Anchor-to-anchor segments, the last anchor's label, last anchor -> tip, -> site."""
    g = anchor_groups(ch)
    inner = [(f"{la} → {lb}", float(np.linalg.norm(b - a))) for (la, a), (lb, b) in pairwise(g)]
    site = None if ch.site is None else float(np.linalg.norm(ch.site - g[-1][1]))
    return inner, g[-1][0], float(np.linalg.norm(ch.tip - g[-1][1])), site


def length_rows(ours: Chain, ref: Chain) -> tuple[list, float]:
    """Rows [ours, ref, ours mm, ref mm, Δ, flag]; the worst like-for-like |Δ| (a fraction)."""
    (oi, on, ot, site), (ri, rn, rt, _) = segments(ours), segments(ref)
    pairs = list(zip_longest(oi, ri, fillvalue=("-", None)))
    pairs += [
        ((f"{on} → geom end", ot), (f"{rn} → tip", rt)),
        (("total (base → geom end)", sum(v for _, v in oi) + ot), ("total (base → tip)", sum(v for _, v in ri) + rt)),
    ]
    rows, worst = [], 0.0
    for (lo, vo), (lr, vr) in pairs:
        rel = None if vo is None or vr is None or vr == 0 else (vo - vr) / vr
        worst = worst if rel is None else max(worst, abs(rel))
        rows.append(
            [
                lo,
                lr,
                "-" if vo is None else f"{vo * 1e3:.2f}",
                "-" if vr is None else f"{vr * 1e3:.2f}",
                "-" if rel is None else f"{rel * 100:+.1f} %",
                "⚠" if rel is None or abs(rel) > LEN_TOL else "",
            ]
        )
    rel = (site - rt) / rt
    flag = "" if abs(rel) <= LEN_TOL else "(r)" if abs(ot - rt) / rt <= LEN_TOL else "⚠"
    rows.insert(
        -2, [f"{on} → tip site", f"{rn} → tip", f"{site * 1e3:.2f}", f"{rt * 1e3:.2f}", f"{rel * 100:+.1f} %", flag]
    )
    return rows, worst


def fmt_range(r) -> str:
    return "unlimited" if r is None else f"{r[0]:.1f} .. {r[1]:.1f}"


def range_rows(ours: Chain, ref: Chain) -> tuple[list, float]:
    """Rows [ours, ref, ours deg, ref deg, max |Δ|, flag] in chain order; the worst |Δ| (deg)."""
    rows, worst = [], 0.0
    refs = [(short(n), r) for n, r in zip(ref.joints, ref.ranges)]
    for o, r in zip_longest(zip(ours.joints, ours.ranges), refs):
        diff = None
        if o and r and o[1] is not None and r[1] is not None:
            diff = max(abs(o[1][0] - r[1][0]), abs(o[1][1] - r[1][1]))
            worst = max(worst, diff)
        rows.append(
            [
                o[0] if o else "-",
                r[0] if r else "-",
                fmt_range(o[1]) if o else "-",
                fmt_range(r[1]) if r else "-",
                "-" if diff is None else f"{diff:.2f}",
                "⚠" if diff is None or diff > RANGE_TOL else "",
            ]
        )
    return rows, worst


def md_table(header: list[str], rows: list[list]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + [
        "| " + " | ".join(str(c) for c in r) + " |" for r in rows
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--assets",
        type=Path,
        required=True,
        help="folder of the reference hand models (shadow_hand/, schunk_svh/, ...)",
    )
    ap.add_argument("--out", type=Path, default=REPO / "experiments/results/hands_vs_reference.md")
    ap.add_argument("--hands", default=",".join(REFERENCES), help="comma-separated hand names")
    args = ap.parse_args()
    names = [n.strip() for n in args.hands.split(",") if n.strip()]
    if unknown := [n for n in names if n not in REFERENCES]:
        ap.error(f"no reference known for {unknown}; choose from {list(REFERENCES)}")
    paths = {n: args.assets / REFERENCES[n][0] for n in names}
    if missing := [str(p) for p in paths.values() if not p.is_file()]:
        print(
            f"error: reference hand models not found under {args.assets}:",
            *missing,
            "pass --assets DIR (the folder holding shadow_hand/, schunk_svh/, ...)",
            sep="\n  ",
            file=sys.stderr,
        )
        return 1

    argv = [os.path.relpath(sys.executable), os.path.relpath(__file__), *sys.argv[1:]]
    head = [
        "# Built-in hands vs their reference models",
        "",
        f"- date: {datetime.date.today().isoformat()}",
        f"- command: `{' '.join(argv)}`",
        f"- mujoco {mujoco.__version__}; reference models from `{_shown(args.assets)}`",
        "",
        NOTE,
        "",
    ]
    summary, body = [], []
    for name in names:
        path, select = paths[name], REFERENCES[name][1]
        ref = mujoco_reference(path, select) if select else rutgers_reference(path)
        hand = hands.build(name)
        lens, rngs = [], []
        for finger, ch in our_chains(hand).items():
            if finger not in ref:
                summary.append([name, finger, "no reference finger", "-", "-", "⚠"])
                continue
            (lr, wl), (rr, wr) = length_rows(ch, ref[finger]), range_rows(ch, ref[finger])
            lens += [[finger, *r] for r in lr]
            rngs += [[finger, *r] for r in rr]
            summary.append(
                [
                    name,
                    finger,
                    f"{len(ch.joints)} / {len(ref[finger].joints)}",
                    f"{wl * 100:.2f} %",
                    f"{wr:.2f}",
                    sum(r[-1] == "⚠" for r in lr + rr),
                ]
            )
        body += [f"## {name}: {hand.title}", "", f"Reference: `{REFERENCES[name][0]}`", "", "Link lengths:", ""]
        body += md_table(["finger", "ours", "reference", "ours mm", "ref mm", "Δ", "flag"], lens)
        body += ["", "Joint ranges, matched in chain order:", ""]
        body += md_table(["finger", "ours", "reference", "ours deg", "ref deg", "max |Δ| deg", "flag"], rngs) + [""]
    head += [
        "## Summary",
        "",
        "Per finger: worst like-for-like length Δ (tip-site rows excluded), "
        + "worst range-end Δ, and the number of ⚠ rows.",
        "",
    ]
    head += md_table(
        ["hand", "finger", "joints ours / ref", "worst |Δ| length", "worst |Δ| range (deg)", "⚠ rows"], summary
    )
    text = "\n".join(head + [""] + body)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text.rstrip("\n") + "\n")
    print(f"wrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
