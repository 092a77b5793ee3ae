"""A small 3-finger URDF hand that the tests write themselves (with its mapping file).

It exercises what real URDFs bring: a frame that is not our canonical one (fingers along +x, palm
normal -z), cylinder and mesh collision geometry, a mimic joint, fixed-joint tip links, and a
missing pinky and ring finger.
"""

from pathlib import Path

import trimesh

URDF = """<?xml version="1.0"?>
<robot name="test_hand">
  <link name="base_link">
    <inertial><mass value="0.2"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0.045 0 0"/><geometry><box size="0.09 0.08 0.02"/></geometry></collision>
  </link>
{fingers}
</robot>
"""

FINGER = """
  <joint name="{f}_j0" type="revolute">
    <parent link="base_link"/><child link="{f}_l0"/>
    <origin xyz="0.095 {y} 0"/><axis xyz="0 1 0"/><limit lower="-0.2" upper="1.5" effort="5" velocity="5"/>
  </joint>
  <link name="{f}_l0">
    <inertial><origin xyz="0.02 0 0"/><mass value="0.02"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0.02 0 0" rpy="0 1.5708 0"/><geometry><cylinder radius="0.008" length="0.04"/></geometry></collision>
  </link>
  <joint name="{f}_j1" type="revolute">
    <parent link="{f}_l0"/><child link="{f}_l1"/>
    <origin xyz="0.04 0 0"/><axis xyz="0 1 0"/><limit lower="0" upper="1.6" effort="5" velocity="5"/>
  </joint>
  <link name="{f}_l1">
    <inertial><origin xyz="0.015 0 0"/><mass value="0.015"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0.015 0 0" rpy="0 1.5708 0"/><geometry><cylinder radius="0.008" length="0.03"/></geometry></collision>
  </link>
  <joint name="{f}_j2" type="revolute">
    <parent link="{f}_l1"/><child link="{f}_l2"/>
    <origin xyz="0.03 0 0"/><axis xyz="0 1 0"/><limit lower="0" upper="1.6" effort="5" velocity="5"/>
    {mimic}
  </joint>
  <link name="{f}_l2">
    <inertial><origin xyz="0.012 0 0"/><mass value="0.01"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><mesh filename="tip.stl"/></geometry></collision>
  </link>
  <joint name="{f}_tip_fixed" type="fixed">
    <parent link="{f}_l2"/><child link="{f}_tip"/><origin xyz="0.024 0 0"/>
  </joint>
  <link name="{f}_tip"/>
"""

# The thumb sits at the palm's side and points along +y (toward the thumb side), flexing toward
# the palm (-z) about +x.
THUMB = """
  <joint name="thumb_j0" type="revolute">
    <parent link="base_link"/><child link="thumb_l0"/>
    <origin xyz="0.03 0.045 -0.005"/><axis xyz="1 0 0"/><limit lower="-0.3" upper="1.2" effort="5" velocity="5"/>
  </joint>
  <link name="thumb_l0">
    <inertial><origin xyz="0 0.02 0"/><mass value="0.02"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0.02 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.009" length="0.04"/></geometry></collision>
  </link>
  <joint name="thumb_j1" type="revolute">
    <parent link="thumb_l0"/><child link="thumb_l1"/>
    <origin xyz="0 0.04 0"/><axis xyz="1 0 0"/><limit lower="0" upper="1.4" effort="5" velocity="5"/>
  </joint>
  <link name="thumb_l1">
    <inertial><origin xyz="0 0.015 0"/><mass value="0.015"/><inertia ixx="1e-6" iyy="1e-6" izz="1e-6" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0.015 0" rpy="1.5708 0 0"/><geometry><cylinder radius="0.009" length="0.03"/></geometry></collision>
  </link>
"""

MAPPING = """
name = "urdf_hand"
title = "Test URDF hand"
palm_body = "base_link"

[palm]
centre = [0.045, 0.0, -0.01]
normal = [0.0, 0.0, -1.0]
thumb = [0.0, 1.0, 0.0]

[[fingers]]
type = "middle"
joints = ["middle_j0", "middle_j1", "middle_j2"]
middle = {{ body = "middle_l1", pos = [0.015, 0.0, 0.0] }}
tip = {{ body = "middle_tip" }}

[[fingers]]
type = "index"
joints = ["index_j0", "index_j1", "index_j2"]
middle = {{ body = "index_l1", pos = [0.015, 0.0, 0.0] }}
tip = {{ body = "index_tip" }}

[[fingers]]
type = "thumb"
joints = ["thumb_j0", "thumb_j1"]
middle = {{ body = "thumb_l0", pos = [0.0, 0.04, 0.0] }}
tip = {{ body = "thumb_l1", pos = [0.0, 0.03, 0.0] }}
palmar_axis = [0.0, 0.0, -1.0]

[[couplings]]
joint = "{coupled}"
leader = "middle_j1"
ratio = 0.9
"""


def write_urdf_hand(folder: Path, coupled: str = "middle_j2") -> tuple[Path, Path]:
    """Writes hand.urdf, tip.stl and mapping.toml into `folder`; returns (urdf, mapping)."""
    folder = Path(folder)
    tip = trimesh.creation.capsule(height=0.016, radius=0.0075)  # along z, centred at 0
    tip.apply_transform(trimesh.transformations.rotation_matrix(1.5707963, [0, 1, 0]))
    tip.apply_translation([0.012, 0, 0])
    tip.export(folder / "tip.stl")
    mimic = '<mimic joint="middle_j1" multiplier="0.9"/>'
    fingers = FINGER.format(f="middle", y=0.012, mimic=mimic) + FINGER.format(f="index", y=0.032, mimic="")
    (folder / "hand.urdf").write_text(URDF.format(fingers=fingers + THUMB))
    (folder / "mapping.toml").write_text(MAPPING.format(coupled=coupled))
    return folder / "hand.urdf", folder / "mapping.toml"
