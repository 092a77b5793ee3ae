"""Hands: built-in specs, the MJCF builder, external MJCF/URDF loading, and the Hand object.

from xhand_mjx import hands
hand = hands.load("shadow")                  # a built-in hand
ext = hands.load_external("right_hand.xml", "mapping.toml")
hand.finger_dof                              # (4, 3, 3, 3, 5)
"""

from __future__ import annotations

from pathlib import Path

from xhand_mjx.hands.builder import build_spec, builtin_names
from xhand_mjx.hands.errors import HandError
from xhand_mjx.hands.hand import Hand, sidecar_json  # noqa: F401 (public: hands.sidecar_json)
from xhand_mjx.hands.mapping import FINGER_TYPES, HandMapping
from xhand_mjx.hands.mount import mount

# The generated MJCF + sidecar of every built-in hand, shipped inside the package (a wheel has them too).
HANDS_DIR = Path(__file__).resolve().parents[1] / "data" / "hands_mjcf"
REPO_HANDS_DIR = HANDS_DIR  # the old name, kept for callers that still use it

__all__ = [
    "FINGER_TYPES",
    "Hand",
    "HandError",
    "HandMapping",
    "build",
    "build_all",
    "builtin_names",
    "load",
    "load_external",
]


def build(name: str) -> Hand:
    """Builds a built-in hand from its spec (deterministic: equals the committed data/hands_mjcf/)."""
    built = build_spec(name)
    spec, sidecar = mount(built.spec, built.mapping)
    sidecar["source"] = built.source
    return Hand.from_xml(spec.to_xml(), sidecar)


def load(name: str) -> Hand:
    """A built-in hand by name, or a hand saved by `Hand.save` given the path of its .xml."""
    if name.endswith(".xml"):
        return Hand.from_files(Path(name))
    return build(name)


def build_all(out_dir: Path = HANDS_DIR) -> list[Path]:
    """Regenerates `<hand>.xml` + `.json` for every built-in hand (default: the package's data/hands_mjcf/)."""
    written = []
    for name in builtin_names():
        written.extend(build(name).save(out_dir))
    return written


def load_external(model_path: str | Path, mapping_path: str | Path) -> Hand:
    """Loads an MJCF or URDF hand with a mapping TOML file (see docs/hand_format.md)."""
    from xhand_mjx.hands.external import load_external_hand

    return load_external_hand(Path(model_path), Path(mapping_path))
