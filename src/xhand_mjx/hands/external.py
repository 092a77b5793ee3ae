"""External hands: an MJCF or URDF file plus a mapping TOML -> the same Hand as a built-in one.

The mapping (format in docs/hand_format.md) names the palm body, the canonical palm frame, the
finger chains pinky -> thumb with their keypoints, and couplings. `mount` then does the rest:
the palm subtree is mounted on the 6-DoF mocap wrist, wrist joints and a fixed forearm are
removed, mesh/cylinder/ellipsoid collision geoms get primitive stand-ins, actuators are replaced
by one position actuator per independent finger joint, and the couplings become joint equalities.
"""

from __future__ import annotations

import importlib.util
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco

from xhand_mjx.hands.errors import HandError
from xhand_mjx.hands.hand import Hand
from xhand_mjx.hands.mapping import mapping_from_dict, read_toml
from xhand_mjx.hands.mount import mount

MAPPING_DIR = Path(__file__).resolve().parent.parent / "hand_specs" / "external"


def mjx_shadow_hand_path() -> Path:
    """The real Shadow hand MJCF that ships inside the mujoco-mjx package (test data)."""
    spec = importlib.util.find_spec("mujoco.mjx")
    if spec is None or not spec.submodule_search_locations:
        raise HandError("mujoco-mjx is not installed, so its Shadow hand test model is not available")
    path = Path(next(iter(spec.submodule_search_locations))) / "test_data" / "shadow_hand" / "right_hand.xml"
    if not path.is_file():
        raise HandError(f"mujoco-mjx has no Shadow hand test model at {path}")
    return path


def _read_model(path: Path) -> mujoco.MjSpec:
    """Parses and compiles MJCF or URDF into an MjSpec; every failure is a HandError naming the file."""
    if not path.is_file():
        raise HandError(f"file not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise HandError(f"{path}: malformed XML ({e})") from None
    if root.tag == "robot":
        kind = "URDF"
        # Keep bodies joined by fixed joints (keypoint bodies are often such links) and resolve
        # mesh files relative to the URDF, as ROS tools do.
        mj = root.find("mujoco")
        if mj is None:
            mj = ET.SubElement(root, "mujoco")
        compiler = mj.find("compiler")
        if compiler is None:
            compiler = ET.SubElement(mj, "compiler")
        compiler.set("fusestatic", "false")
        compiler.set("discardvisual", "true")
        compiler.set("meshdir", str(path.parent))
        for mesh in root.iter("mesh"):
            name = mesh.get("filename", "")
            if name.startswith("package://"):
                mesh.set("filename", name.split("/", 3)[-1])
        parse = lambda: mujoco.MjSpec.from_string(ET.tostring(root, encoding="unicode"))
    elif root.tag == "mujoco":
        kind = "MJCF"
        parse = lambda: mujoco.MjSpec.from_file(str(path))
    else:
        raise HandError(f"{path}: neither MJCF (<mujoco>) nor URDF (<robot>): root element <{root.tag}>")
    try:
        spec = parse()
        spec.compile()  # parse errors and compile errors (missing meshes, bad sizes) alike
    except ValueError as e:
        raise HandError(f"{path}: MuJoCo cannot load this {kind}: {e}") from None
    return spec


def load_external_hand(model_path: Path, mapping_path: Path) -> Hand:
    """Loads `model_path` (MJCF or URDF) with the mapping at `mapping_path`."""
    model_path, mapping_path = Path(model_path), Path(mapping_path)
    mapping = mapping_from_dict(read_toml(mapping_path), str(mapping_path))
    spec = _read_model(model_path)
    try:
        spec, sidecar = mount(spec, mapping)
    except HandError as e:
        raise HandError(f"{e} (model {model_path}, mapping {mapping_path})") from None
    sidecar["source"] = f"external: {model_path.name} with mapping {mapping_path.name}"
    return Hand.from_xml(spec.to_xml(), sidecar)


def load_mjx_shadow() -> Hand:
    """The real Shadow hand of the mujoco-mjx package, through the external-hand path."""
    return load_external_hand(mjx_shadow_hand_path(), MAPPING_DIR / "mjx_shadow.toml")
