"""The hand mapping: what the rest of xhand_mjx needs to know about a hand's kinematic tree.

A mapping names, in the hand's own body frames, the palm body, the canonical palm frame, the
finger chains (pinky -> thumb), the two keypoints of every finger, and the joint couplings. It is
the one interface between "a kinematic tree" (built by `builder.py` from a spec, or read by
`external.py` from a user's MJCF/URDF) and `mount.py`, which turns any tree plus its mapping into
the same simulated hand. Built-in hands produce their mapping in code; external hands read it from
a TOML file (see `docs/hand_format.md` for the format).

Canonical palm frame (the same convention for every hand, right hands):
  x = palm normal, pointing out of the palmar (grasping) surface,
  y = toward the thumb side (radial), orthogonal to x,
  z = x cross y, roughly toward the fingers.
Its origin is the palm centre.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np

from xhand_mjx.hands.errors import HandError

FINGER_TYPES = ("pinky", "ring", "middle", "index", "thumb")
"""Finger slots in the paper's order (Table 1 lists DoF pinky -> thumb)."""


@dataclasses.dataclass(frozen=True)
class PointRef:
    """A point fixed to a body: `pos` (m) in the frame of body `body`."""

    body: str
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclasses.dataclass(frozen=True)
class FingerMap:
    """One finger chain.

    Attributes:
      type: finger slot, one of FINGER_TYPES.
      joints: every joint of the chain, base -> tip, coupled followers included.
      middle: the middle-phalanx keypoint.
      tip: the fingertip keypoint.
      palmar_axis: the direction the finger's palmar (inner) side faces at the rest pose, in the
        palm body's frame; each body of the finger keeps it fixed in its own frame. None: the palm
        normal (right for fingers; thumbs usually face the fingers instead).
    """

    type: str
    joints: tuple[str, ...]
    middle: PointRef
    tip: PointRef
    palmar_axis: tuple[float, float, float] | None = None


@dataclasses.dataclass(frozen=True)
class Coupling:
    """`joint` follows `leader`: q_joint = offset + ratio * q_leader (radians)."""

    joint: str
    leader: str
    ratio: float = 1.0
    offset: float = 0.0


@dataclasses.dataclass(frozen=True)
class Drive:
    """Finger joint drive and passive parameters applied by `mount` to every finger joint."""

    kp: float = 2.0  # N m / rad, position-actuator gain
    damping: float = 0.1  # N m s / rad, joint damping (integrated implicitly: stable at 5 ms)
    armature: float = 0.001  # kg m^2, rotor inertia; keeps light phalanges stable at 5 ms
    force_limit: float = 5.0  # N m, actuator force range +-


@dataclasses.dataclass(frozen=True)
class HandMapping:
    """Everything `mount` needs besides the kinematic tree itself. Vectors are in `palm_body`'s frame."""

    name: str
    palm_body: str
    palm_centre: tuple[float, float, float]
    palm_normal: tuple[float, float, float]
    thumb_dir: tuple[float, float, float]
    fingers: tuple[FingerMap, ...]
    couplings: tuple[Coupling, ...] = ()
    palm_root: tuple[float, float, float] | None = None  # wrist point; None -> palm body origin
    title: str = ""
    drive: Drive = Drive()

    @property
    def missing_fingers(self) -> tuple[str, ...]:
        present = {f.type for f in self.fingers}
        return tuple(t for t in FINGER_TYPES if t not in present)

    def palm_frame_matrix(self) -> np.ndarray:
        """3x3 rotation whose columns are the canonical axes (x normal, y thumb, z) in palm_body frame."""
        x = np.asarray(self.palm_normal, float)
        if np.linalg.norm(x) < 1e-9:
            raise HandError(f"hand {self.name!r}: palm_normal {list(self.palm_normal)} has no direction (zero length)")
        x = x / np.linalg.norm(x)
        y = np.asarray(self.thumb_dir, float)
        y = y - x * (x @ y)
        if np.linalg.norm(y) < 1e-6:
            raise HandError(f"hand {self.name!r}: thumb_dir is parallel to palm_normal")
        y = y / np.linalg.norm(y)
        return np.stack([x, y, np.cross(x, y)], axis=1)

    def validate(self) -> None:
        """Checks that need no model: finger types, order, empty chains, coupling sanity."""
        if not self.fingers:
            raise HandError(f"hand {self.name!r}: the mapping lists no fingers")
        types = [f.type for f in self.fingers]
        for t in types:
            if t not in FINGER_TYPES:
                raise HandError(f"hand {self.name!r}: unknown finger type {t!r}; use one of {FINGER_TYPES}")
        if len(set(types)) != len(types):
            raise HandError(f"hand {self.name!r}: finger types repeat: {types}")
        if types != sorted(types, key=FINGER_TYPES.index):
            raise HandError(f"hand {self.name!r}: list fingers pinky -> thumb, got {types}")
        for f in self.fingers:
            if not f.joints:
                raise HandError(f"hand {self.name!r}: finger {f.type!r} has no joints")
            if f.palmar_axis is not None and np.linalg.norm(f.palmar_axis) < 1e-9:
                raise HandError(f"hand {self.name!r}: finger {f.type!r}: palmar_axis has no direction (zero length)")
        finger_joints = {j for f in self.fingers for j in f.joints}
        followers = set()
        for c in self.couplings:
            for role, j in (("joint", c.joint), ("leader", c.leader)):
                if j not in finger_joints:
                    raise HandError(f"hand {self.name!r}: coupling {role} {j!r} is not a joint of any finger")
            if c.joint in followers:
                raise HandError(f"hand {self.name!r}: joint {c.joint!r} is coupled twice")
            followers.add(c.joint)
        for c in self.couplings:
            if c.leader in followers:
                raise HandError(
                    f"hand {self.name!r}: coupling leader {c.leader!r} is itself a follower; "
                    "couple to the independent joint directly"
                )
        self.palm_frame_matrix()


def _number(value, where: str) -> float:
    """A finite number of the TOML (an int or a float, not a string of digits or a bool)."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
        raise HandError(f"{where}: expected a number, got {value!r}")
    return float(value)


def _vec3(value, where: str) -> tuple[float, float, float]:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise HandError(f"{where}: expected 3 numbers, got {value!r}")
    try:
        return tuple(_number(x, where) for x in value)  # type: ignore[return-value]
    except HandError:
        raise HandError(f"{where}: expected 3 numbers, got {value!r}") from None


def _table(value, where: str) -> dict:
    if not isinstance(value, dict):
        raise HandError(f"{where}: expected a table, got {value!r}")
    return value


def _names(value, where: str) -> tuple[str, ...]:
    """A list of names (a bare string would read as its letters)."""
    if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
        raise HandError(f"{where}: expected a list of names, got {value!r}")
    return tuple(value)


def _point(value, where: str) -> PointRef:
    if not isinstance(value, dict) or "body" not in value:
        raise HandError(f"{where}: expected a table with 'body' (and optional 'pos'), got {value!r}")
    return PointRef(str(value["body"]), _vec3(value.get("pos", (0, 0, 0)), f"{where}.pos"))


def mapping_from_dict(d: dict, where: str) -> HandMapping:
    """Builds a HandMapping from parsed TOML, with errors that name the file and the key."""
    known = {"name", "title", "source", "palm_body", "palm", "fingers", "couplings", "drive"}
    unknown = set(d) - known
    if unknown:
        raise HandError(f"{where}: unknown keys {sorted(unknown)}; expected some of {sorted(known)}")
    for key in ("name", "palm_body", "palm", "fingers"):
        if key not in d:
            raise HandError(f"{where}: missing required key {key!r}")
    palm = _table(d["palm"], f"{where}: palm")
    for key in ("centre", "normal", "thumb"):
        if key not in palm:
            raise HandError(f"{where}: [palm] needs {key!r}")
    fingers = []
    if not isinstance(d["fingers"], list):
        raise HandError(f"{where}: fingers: expected a list of [[fingers]] tables, got {d['fingers']!r}")
    for i, f in enumerate(d["fingers"]):
        fw = f"{where}: fingers[{i}]"
        _table(f, fw)
        for key in ("type", "joints", "middle", "tip"):
            if key not in f:
                raise HandError(f"{fw} needs {key!r}")
        fingers.append(
            FingerMap(
                type=str(f["type"]),
                joints=_names(f["joints"], f"{fw}.joints"),
                middle=_point(f["middle"], f"{fw}.middle"),
                tip=_point(f["tip"], f"{fw}.tip"),
                palmar_axis=_vec3(f["palmar_axis"], f"{fw}.palmar_axis") if "palmar_axis" in f else None,
            )
        )
    couplings = []
    for i, c in enumerate(d.get("couplings", [])):
        cw = f"{where}: couplings[{i}]"
        if "joint" not in _table(c, cw) or "leader" not in c:
            raise HandError(f"{cw} needs 'joint' and 'leader'")
        couplings.append(
            Coupling(
                str(c["joint"]),
                str(c["leader"]),
                _number(c.get("ratio", 1.0), f"{cw}.ratio"),
                _number(c.get("offset", 0.0), f"{cw}.offset"),
            )
        )
    drive_fields = {f.name for f in dataclasses.fields(Drive)}
    drive_d = _table(d.get("drive", {}), f"{where}: drive")
    if set(drive_d) - drive_fields:
        raise HandError(f"{where}: [drive] unknown keys {sorted(set(drive_d) - drive_fields)}")
    mapping = HandMapping(
        name=str(d["name"]),
        title=str(d.get("title", "")),
        palm_body=str(d["palm_body"]),
        palm_centre=_vec3(palm["centre"], f"{where}: palm.centre"),
        palm_normal=_vec3(palm["normal"], f"{where}: palm.normal"),
        thumb_dir=_vec3(palm["thumb"], f"{where}: palm.thumb"),
        palm_root=_vec3(palm["root"], f"{where}: palm.root") if "root" in palm else None,
        fingers=tuple(fingers),
        couplings=tuple(couplings),
        drive=Drive(**{k: _number(v, f"{where}: drive.{k}") for k, v in drive_d.items()}),
    )
    mapping.validate()
    return mapping


def read_toml(path: Path) -> dict:
    """Reads a TOML file; a missing or malformed file is a HandError naming it."""
    path = Path(path)
    if not path.is_file():
        raise HandError(f"file not found: {path}")
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise HandError(f"{path}: not valid TOML: {e}") from None
