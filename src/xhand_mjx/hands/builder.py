"""Built-in hands: a small TOML kinematic spec -> a bare kinematic tree (MjSpec) + its HandMapping.

Spec format (one file per hand in `xhand_mjx/hand_specs/`; all lengths in metres, angles in
degrees). Every vector is in the canonical palm frame (x palm normal, y toward the thumb, z toward
the fingers) with the origin at the wrist:

    name = "rutgers"
    title = "Rutgers Hand"
    source = "where the numbers come from"
    [palm]
    centre = [x, y, z]                      # palm-centre keypoint
    boxes = [{ pos = [..], half = [..] }]   # collision boxes (axis-aligned in the palm frame)
    [drive]                                 # optional, see mapping.Drive
    kp = 2.0
    [[fingers]]
    type = "index"                          # pinky, ring, middle, index, thumb
    base = [x, y, z]                        # where the first joint sits
    dir = [0, 0, 1]                         # finger direction at rest (default +z)
    palmar = [1, 0, 0]                      # the side the finger flexes to (default +x)
    radius = 0.009                          # capsule radius of every phalanx
    middle = { link = 1, at = 0.5 }         # middle keypoint: fraction along link `link`
    [[fingers.links]]                       # base -> tip; a link's joints sit at its start
    length = 0.045                          # to the next link's joints (last link: to the tip)
    joints = [{ name = "index_mcp_abd", axis = "abd", range = [-20, 20] },
              { name = "index_mcp", axis = "flex", range = [-15, 90] }]

Joint axes, in the link's own frame (z along the link, x palmar): "flex" = +y (positive
flexes toward the palm), "abd" = -x (positive moves toward the thumb side), "twist" = +z, or an
explicit [x, y, z]; or `axis_palm = [x, y, z]`, the axis in the palm frame at the rest pose. A
joint may add `follow = "other_joint"` and `ratio = 0.8` for a coupling. A link may set its own
rest direction `dir = [..]` (palm frame; default: the previous link's), so that curved rest poses
and thumbs whose base segment points elsewhere need no extra machinery. The rest pose (all joints
0) is the pose the numbers describe.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import mujoco
import numpy as np

from xhand_mjx.hands.errors import HandError
from xhand_mjx.hands.mapping import (
    Coupling,
    Drive,
    FingerMap,
    HandMapping,
    PointRef,
    read_toml,
)

SPEC_DIR = Path(__file__).resolve().parent.parent / "hand_specs"

AXES = {"flex": (0.0, 1.0, 0.0), "abd": (-1.0, 0.0, 0.0), "twist": (0.0, 0.0, 1.0)}


@dataclasses.dataclass(frozen=True)
class BuiltSpec:
    """A built-in hand before mounting: the bare tree, its mapping and the spec's provenance."""

    spec: mujoco.MjSpec
    mapping: HandMapping
    title: str
    source: str


def builtin_names() -> list[str]:
    """Names of the built-in hands, in the paper's order where it has them."""
    order = ["shadow", "schunk", "mano", "rutgers", "allegro"]
    names = sorted(p.stem for p in SPEC_DIR.glob("*.toml"))
    return [n for n in order if n in names] + [n for n in names if n not in order]


def _finger_frame(dir_, palmar, where: str) -> np.ndarray:
    """Columns x (palmar), y, z (distal) of a finger's base frame, in the palm frame."""
    z = np.asarray(dir_, float)
    x = np.asarray(palmar, float)
    if np.linalg.norm(z) < 1e-9 or np.linalg.norm(x) < 1e-9:
        raise HandError(f"{where}: dir and palmar must be non-zero")
    z /= np.linalg.norm(z)
    x = x - z * (x @ z)
    if np.linalg.norm(x) < 1e-6:
        raise HandError(f"{where}: palmar is parallel to dir")
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def _quat(rot: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot).reshape(9))
    return q


def build_spec(name_or_path: str | Path) -> BuiltSpec:
    """Reads a built-in spec (by name, or a path to a TOML spec) into a bare tree + mapping."""
    path = _spec_path(name_or_path)
    d = read_toml(path)
    where = str(path)
    for key in ("name", "palm", "fingers"):
        if key not in d:
            raise HandError(f"{where}: missing required key {key!r}")
    name = str(d["name"])
    spec = mujoco.MjSpec()
    spec.modelname = name
    spec.compiler.degree = False
    palm = _add_palm(spec, d["palm"], where)
    fingers, couplings = [], []
    for fi, f in enumerate(d["fingers"]):
        finger, finger_couplings = _add_finger(palm, f, f"{where}: fingers[{fi}]")
        fingers.append(finger)
        couplings.extend(finger_couplings)
    mapping = HandMapping(
        name=name,
        title=str(d.get("title", name)),
        palm_body="palm",
        palm_centre=tuple(float(v) for v in d["palm"]["centre"]),
        palm_normal=(1.0, 0.0, 0.0),
        thumb_dir=(0.0, 1.0, 0.0),
        palm_root=(0.0, 0.0, 0.0),
        fingers=tuple(fingers),
        couplings=tuple(couplings),
        drive=Drive(**{k: float(v) for k, v in d.get("drive", {}).items()}),
    )
    mapping.validate()
    return BuiltSpec(spec, mapping, mapping.title, str(d.get("source", "")))


def _spec_path(name_or_path: str | Path) -> Path:
    """The TOML file of a built-in hand name, or `name_or_path` itself when it ends in .toml."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = SPEC_DIR / f"{name_or_path}.toml"
        if not path.is_file():
            raise HandError(f"unknown hand {str(name_or_path)!r}; built-in hands: {', '.join(builtin_names())}")
    return path


def _add_palm(spec: mujoco.MjSpec, palm_spec: dict, where: str):
    """The body `palm` at the world origin (the palm frame is the body frame), with the spec's
    collision boxes."""
    palm = spec.worldbody.add_body(name="palm")
    boxes = palm_spec.get("boxes", [])
    if not boxes:
        raise HandError(f"{where}: [palm] needs at least one collision box")
    for i, b in enumerate(boxes):
        palm.add_geom(
            name=f"palm_box{i}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=np.asarray(b["pos"], float),
            size=np.asarray(b["half"], float),
        )
    return palm


def _add_finger(palm, f: dict, fw: str) -> tuple[FingerMap, list[Coupling]]:
    """Adds one finger's chain of link bodies below `palm`; returns its FingerMap and the
    couplings its joints declare. `fw` names the finger in error messages."""
    ftype = str(f.get("type", ""))
    links = f.get("links", [])
    if not links:
        raise HandError(f"{fw} ({ftype}) has no links")
    palmar = np.asarray(f.get("palmar", (1, 0, 0)), float)
    link_dir = np.asarray(f.get("dir", (0, 0, 1)), float)
    radius = float(f["radius"])
    # Rest pose in palm coordinates: link i starts at point_i with frame_i; its body pose is
    # expressed relative to the parent link's (point, frame).
    parent, parent_point, parent_frame = palm, np.zeros(3), np.eye(3)
    point = np.asarray(f["base"], float)
    joint_names, bodies, couplings = [], [], []
    for li, link in enumerate(links):
        length = float(link["length"])
        link_dir = np.asarray(link.get("dir", link_dir), float)
        frame = _finger_frame(link_dir, palmar, f"{fw}.links[{li}]")
        body = parent.add_body(
            name=f"{ftype}_link{li}",
            pos=parent_frame.T @ (point - parent_point),
            quat=_quat(parent_frame.T @ frame),
        )
        bodies.append(body.name)
        for j in link.get("joints", []):
            _add_joint(body, j, frame)
            joint_names.append(j["name"])
            if "follow" in j:
                couplings.append(Coupling(j["name"], j["follow"], float(j.get("ratio", 1.0))))
        last = li == len(links) - 1
        seg_end = length - radius if last else length
        if seg_end > 1e-6:
            body.add_geom(
                name=f"{ftype}_link{li}_col",
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                fromto=[0, 0, 0, 0, 0, seg_end],
                size=[float(link.get("radius", radius)), 0, 0],
            )
        parent, parent_point, parent_frame = body, point, frame
        point = point + frame[:, 2] * length
    return _finger_map(f, fw, ftype, links, bodies, joint_names, palmar, radius), couplings


def _add_joint(body, j: dict, frame: np.ndarray) -> None:
    """A hinge on `body` from a joint entry: its axis from `axis` (a name of AXES or a vector in
    the link frame) or `axis_palm` (a vector in the palm frame; `frame`: the link's rest frame in
    the palm frame), its range in degrees."""
    if "axis_palm" in j:
        axis = tuple(frame.T @ np.asarray(j["axis_palm"], float))
    else:
        axis = j.get("axis", "flex")
        axis = AXES[axis] if isinstance(axis, str) else tuple(float(a) for a in axis)
    lo, hi = (np.deg2rad(float(v)) for v in j["range"])
    body.add_joint(name=j["name"], type=mujoco.mjtJoint.mjJNT_HINGE, axis=axis, range=[lo, hi])


def _finger_map(f: dict, fw: str, ftype: str, links, bodies, joint_names, palmar, radius: float) -> FingerMap:
    """The finger's mapping: its joints, the middle keypoint (a fraction `at` along link `link`,
    default halfway along link 1), the tip keypoint (the end of the last link less the capsule
    radius) and its palmar axis."""
    mid = f.get("middle", {"link": 1, "at": 0.5})
    mid_link = int(mid["link"])
    if not 0 <= mid_link < len(links):
        raise HandError(f"{fw}: middle.link {mid_link} is not a link index (0..{len(links) - 1})")
    return FingerMap(
        type=ftype,
        joints=tuple(joint_names),
        middle=PointRef(bodies[mid_link], (0.0, 0.0, float(mid.get("at", 0.5)) * float(links[mid_link]["length"]))),
        tip=PointRef(bodies[-1], (0.0, 0.0, float(links[-1]["length"]) - radius)),
        palmar_axis=tuple(float(v) for v in palmar),
    )
