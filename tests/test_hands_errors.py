"""Bad hand input gets a HandError that names the problem, never a traceback from mujoco."""

import re

import pytest

from xhand_mjx import hands
from xhand_mjx.hands import HandError
from xhand_mjx.hands.external import MAPPING_DIR, mjx_shadow_hand_path

SHADOW_MAP = MAPPING_DIR / "mjx_shadow.toml"


def edited_mapping(tmp_path, old, new, count=1):
    text = SHADOW_MAP.read_text()
    assert old in text
    path = tmp_path / "mapping.toml"
    path.write_text(text.replace(old, new, count))
    return path


def expect_error(pattern, fn, *args):
    with pytest.raises(HandError) as info:
        fn(*args)
    assert re.search(pattern, str(info.value)), str(info.value)
    return str(info.value)


def test_missing_model_file(tmp_path):
    msg = expect_error("file not found", hands.load_external, tmp_path / "nope.xml", SHADOW_MAP)
    assert "nope.xml" in msg


def test_missing_mapping_file(tmp_path):
    expect_error("file not found.*nope.toml", hands.load_external, mjx_shadow_hand_path(), tmp_path / "nope.toml")


def test_malformed_xml(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body name='a'></worldbody>")
    expect_error(r"bad\.xml: malformed XML", hands.load_external, bad, SHADOW_MAP)


def test_not_a_model_file(tmp_path):
    bad = tmp_path / "notes.xml"
    bad.write_text("<html><body>hello</body></html>")
    expect_error("neither MJCF .* nor URDF", hands.load_external, bad, SHADOW_MAP)


def test_mjcf_mujoco_rejects(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><geom type='box'/></worldbody></mujoco>")  # box without size
    expect_error(r"bad\.xml: MuJoCo cannot load this MJCF", hands.load_external, bad, SHADOW_MAP)


def test_malformed_mapping(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text("name = [unclosed")
    expect_error(r"m\.toml: not valid TOML", hands.load_external, mjx_shadow_hand_path(), path)


def test_mapping_names_unknown_body(tmp_path):
    path = edited_mapping(tmp_path, 'body = "rh_ffmiddle"', 'body = "rh_ffmidle"')
    msg = expect_error(
        "names body 'rh_ffmidle', which does not exist", hands.load_external, mjx_shadow_hand_path(), path
    )
    assert "rh_ffmiddle" in msg  # the list of real bodies helps spot the typo


def test_mapping_unknown_palm_body(tmp_path):
    path = edited_mapping(tmp_path, 'palm_body = "rh_palm"', 'palm_body = "palm"')
    expect_error("palm_body names body 'palm'", hands.load_external, mjx_shadow_hand_path(), path)


def test_finger_with_no_joints(tmp_path):
    path = edited_mapping(tmp_path, 'joints = ["rh_RFJ4", "rh_RFJ3", "rh_RFJ2", "rh_RFJ1"]', "joints = []")
    expect_error("finger 'ring' has no joints", hands.load_external, mjx_shadow_hand_path(), path)


def test_finger_joint_not_in_model(tmp_path):
    path = edited_mapping(tmp_path, '"rh_RFJ4", "rh_RFJ3"', '"rh_RFJ9", "rh_RFJ3"')
    expect_error("joint 'rh_RFJ9', which does not exist", hands.load_external, mjx_shadow_hand_path(), path)


def test_coupling_to_unknown_joint(tmp_path):
    path = edited_mapping(tmp_path, 'leader = "rh_LFJ2"', 'leader = "rh_LFJ7"')
    expect_error(
        "coupling leader 'rh_LFJ7' is not a joint of any finger", hands.load_external, mjx_shadow_hand_path(), path
    )


def test_coupling_of_joint_in_no_finger(tmp_path):
    path = edited_mapping(tmp_path, 'joint = "rh_LFJ1"', 'joint = "rh_WRJ1"')
    expect_error(
        "coupling joint 'rh_WRJ1' is not a joint of any finger", hands.load_external, mjx_shadow_hand_path(), path
    )


def test_joint_left_out_of_every_finger(tmp_path):
    path = edited_mapping(tmp_path, '"rh_THJ5", "rh_THJ4", ', '"rh_THJ4", ')
    expect_error(
        r"joints \['rh_THJ5'\] are below the palm but in no finger", hands.load_external, mjx_shadow_hand_path(), path
    )


def test_fingers_out_of_order(tmp_path):
    text = (
        SHADOW_MAP.read_text()
        .replace('type = "pinky"', 'type = "tmp"')
        .replace('type = "ring"', 'type = "pinky"')
        .replace('type = "tmp"', 'type = "ring"')
    )
    path = tmp_path / "m.toml"
    path.write_text(text)
    expect_error("list fingers pinky -> thumb", hands.load_external, mjx_shadow_hand_path(), path)


def test_unknown_builtin_hand():
    expect_error("unknown hand 'shadw'; built-in hands: shadow", hands.load, "shadw")


def test_sidecar_from_other_version(tmp_path):
    hand = hands.build("rutgers")
    xml_path, side = hand.save(tmp_path)
    side.write_text(side.read_text().replace('"version": 1', '"version": 99'))
    expect_error("sidecar version 99 is not the supported 1", hands.load, str(xml_path))


def test_urdf_mesh_missing(tmp_path, urdf_hand_files):
    urdf, mapping = urdf_hand_files
    bad = tmp_path / "hand.urdf"
    bad.write_text(urdf.read_text().replace('filename="tip.stl"', 'filename="gone.stl"'))
    expect_error("gone.stl", hands.load_external, bad, mapping)
