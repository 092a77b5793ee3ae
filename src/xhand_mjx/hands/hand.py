"""The Hand object: a compiled model plus the sidecar metadata, the same for built-in and external hands."""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path

import mujoco
import numpy as np

from xhand_mjx.hands.errors import HandError
from xhand_mjx.hands.mount import SIDECAR_VERSION


@dataclasses.dataclass(frozen=True, eq=False)
class Hand:
    """A mounted hand.

    Attributes:
      name: hand name.
      xml: the self-contained MJCF of the mounted hand (no file references).
      sidecar: the metadata dict written beside the MJCF (see mount.py and docs/hand_format.md).
      model: the compiled MuJoCo model of `xml`.
    """

    name: str
    xml: str
    sidecar: dict
    model: mujoco.MjModel

    @classmethod
    def from_xml(cls, xml: str, sidecar: dict) -> Hand:
        version = sidecar.get("version")
        if version != SIDECAR_VERSION:
            raise HandError(
                f"hand sidecar version {version!r} is not the supported {SIDECAR_VERSION}; "
                "rebuild it with `xhand hands build` (or reload the external hand)"
            )
        try:
            model = mujoco.MjModel.from_xml_string(xml)
        except ValueError as e:
            raise HandError(f"hand {sidecar.get('name')!r}: MJCF does not compile: {e}") from None
        return cls(name=sidecar["name"], xml=xml, sidecar=sidecar, model=model)

    @classmethod
    def from_files(cls, xml_path: Path) -> Hand:
        """Loads a hand written by `save` (MJCF + `<name>.json` sidecar beside it)."""
        xml_path = Path(xml_path)
        side = xml_path.with_suffix(".json")
        for p in (xml_path, side):
            if not p.is_file():
                raise HandError(f"file not found: {p}")
        try:
            sidecar = json.loads(side.read_text())
        except json.JSONDecodeError as e:
            raise HandError(f"{side}: not valid JSON: {e}") from None
        return cls.from_xml(xml_path.read_text(), sidecar)

    def save(self, folder: Path) -> tuple[Path, Path]:
        """Writes `<folder>/<name>.xml` and `<name>.json`; returns both paths."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        xml_path, side = folder / f"{self.name}.xml", folder / f"{self.name}.json"
        xml_path.write_text(self.xml)
        side.write_text(sidecar_json(self.sidecar))
        return xml_path, side

    # --- structure -------------------------------------------------------------------------
    @property
    def title(self) -> str:
        return self.sidecar.get("title") or self.name

    @property
    def fingers(self) -> list[dict]:
        """Finger chains pinky -> thumb (only the fingers the hand has)."""
        return self.sidecar["fingers"]

    @property
    def finger_types(self) -> tuple[str, ...]:
        return tuple(f["type"] for f in self.fingers)

    @property
    def finger_dof(self) -> tuple[int, ...]:
        """Independent actuated DoF per finger, pinky -> thumb (coupled joints counted once)."""
        return tuple(f["dof"] for f in self.fingers)

    @property
    def total_dof(self) -> int:
        return sum(self.finger_dof)

    @functools.cached_property
    def keypoint_site_ids(self) -> np.ndarray:
        """Site ids of the keypoints: palm root, palm centre, then (middle, tip) per finger."""
        return np.array([self.model.site(s).id for s in self.sidecar["keypoint_sites"]], np.int32)

    @functools.cached_property
    def finger_qpos_adr(self) -> np.ndarray:
        """qpos addresses of every finger joint (followers included), in finger order."""
        return np.array(
            [self.model.jnt_qposadr[self.model.joint(j).id] for f in self.fingers for j in f["joints"]],
            np.int32,
        )

    @functools.cached_property
    def actuated_joint_ids(self) -> np.ndarray:
        """Joint id driven by each actuator, in actuator order."""
        return self.model.actuator_trnid[:, 0].astype(np.int32)

    @functools.cached_property
    def rest_key(self) -> int:
        return self.model.key("rest").id

    def rest_data(self) -> mujoco.MjData:
        """MjData at the rest keyframe (palm frame = world frame), kinematics computed."""
        data = mujoco.MjData(self.model)
        mujoco.mj_resetDataKeyframe(self.model, data, self.rest_key)
        mujoco.mj_forward(self.model, data)
        return data

    def summary(self) -> dict:
        return {
            "name": self.name,
            "title": self.title,
            "fingers": list(self.finger_types),
            "missing": self.sidecar["missing_fingers"],
            "dof_per_finger": list(self.finger_dof),
            "total_dof": self.total_dof,
            "joints": sum(len(f["joints"]) for f in self.fingers),
            "couplings": len(self.sidecar["couplings"]),
            "collision_geoms": len(self.sidecar["geom_component"]),
            "contact_points": len(self.sidecar["contact_points"]),
            "mass_kg": round(float(self.model.body_subtreemass[self.model.body(self.sidecar["root_body"]).id]), 4),
        }


def sidecar_json(sidecar: dict) -> str:
    """The sidecar as JSON text. Zeros are written unsigned: a rounded value of order 1e-12 gets
    the sign of its last bits, which differ between machines (CI wrote 0.0 where another
    machine wrote -0.0), and `xhand hands build` must reproduce the committed files anywhere."""

    def unsigned(x):
        if isinstance(x, float):
            return x + 0.0  # -0.0 + 0.0 == 0.0
        if isinstance(x, dict):
            return {k: unsigned(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [unsigned(v) for v in x]
        return x

    return json.dumps(unsigned(sidecar), indent=1) + "\n"
