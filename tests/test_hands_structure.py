"""Built-in and external hands: DoF, committed files, geometry types, frames, collision rules."""

import json

import mujoco
import numpy as np
import pytest
from conftest import HAND_NAMES, TABLE1

from xhand_mjx import hands
from xhand_mjx.hands.mapping import FINGER_TYPES

PRIMITIVES = {mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_SPHERE, mujoco.mjtGeom.mjGEOM_BOX}


def independent_dof_from_model(hand):
    """Per finger: joints driven by an actuator, counted from the compiled model, not the sidecar.

    A coupled follower (joint equality to another finger joint) must have no actuator, so it is
    counted once, through its leader.
    """
    m = hand.model
    actuated = {int(m.actuator_trnid[a, 0]) for a in range(m.nu) if m.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT}
    followers = {int(m.eq_obj1id[e]) for e in range(m.neq) if m.eq_type[e] == mujoco.mjtEq.mjEQ_JOINT}
    assert not actuated & followers, "a coupled joint also has its own actuator"
    out = []
    for f in hand.fingers:
        ids = [m.joint(j).id for j in f["joints"]]
        assert all(i in actuated or i in followers for i in ids), f"{f['type']}: joint neither driven nor coupled"
        out.append(sum(i in actuated for i in ids))
    return tuple(out)


@pytest.mark.parametrize("name", list(TABLE1))
def test_dof_equals_table1(all_hands, name):
    assert independent_dof_from_model(all_hands[name]) == TABLE1[name]
    assert all_hands[name].finger_dof == TABLE1[name]


def test_external_shadow_dof_matches_builtin_shadow(all_hands):
    assert independent_dof_from_model(all_hands["mjx_shadow"]) == TABLE1["shadow"]


@pytest.mark.parametrize("name", list(TABLE1))
def test_committed_mjcf_equals_builder(name):
    built = hands.build(name)
    xml_path = hands.HANDS_DIR / f"{name}.xml"
    assert xml_path.read_text() == built.xml, "run `xhand hands build` and commit src/xhand_mjx/data/hands_mjcf/"
    assert json.loads(xml_path.with_suffix(".json").read_text()) == json.loads(hands.sidecar_json(built.sidecar))


def test_saved_hand_round_trip(all_hands, tmp_path):
    hand = all_hands["urdf_hand"]
    xml_path, _ = hand.save(tmp_path)
    again = hands.load(str(xml_path))
    assert again.xml == hand.xml and again.sidecar == hand.sidecar


@pytest.mark.parametrize("name", HAND_NAMES)
def test_collision_geoms_are_primitives(all_hands, name):
    m = all_hands[name].model
    assert m.nmesh == 0
    assert set(m.geom_type.tolist()) <= PRIMITIVES
    # every geom of the hand is in the sidecar's component map, with a valid component
    comps = all_hands[name].sidecar["geom_component"]
    assert sorted(comps) == sorted(m.geom(g).name for g in range(m.ngeom))
    assert set(comps.values()) == set(range(len(all_hands[name].sidecar["components"])))


@pytest.mark.parametrize("name", HAND_NAMES)
def test_sidecar_structure(all_hands, name):
    hand = all_hands[name]
    side = hand.sidecar
    types = [f["type"] for f in side["fingers"]]
    assert types == [t for t in FINGER_TYPES if t in types], "fingers are ordered pinky -> thumb"
    assert "thumb" in types
    assert side["missing_fingers"] == [t for t in FINGER_TYPES if t not in types]
    assert side["components"] == ["palm"] + types
    assert len(side["keypoint_sites"]) == 2 + 2 * len(types)
    for s in side["keypoint_sites"]:
        hand.model.site(s)  # exists
    for axis in side["palmar_axis"].values():
        assert np.linalg.norm(axis) == pytest.approx(1.0, abs=1e-6)
    # contact points: on the palm and on every finger
    comps = {cp["component"] for cp in side["contact_points"]}
    assert comps == set(range(len(side["components"])))


@pytest.mark.parametrize("name", HAND_NAMES)
def test_canonical_palm_frame(all_hands, name):
    """At rest the palm frame is the world frame: x palm normal, y thumb side, z toward fingers.

    Checked from the kinematics, not from the mapping: flexing a finger moves its tip toward +x,
    the thumb sits on the +y side of the other fingers, and fingertips lie above (+z) the palm.
    """
    hand = all_hands[name]
    m, d = hand.model, hand.rest_data()
    fid = m.body("palm_frame").id
    np.testing.assert_allclose(d.xpos[fid], 0.0, atol=1e-9)
    np.testing.assert_allclose(d.xmat[fid].reshape(3, 3), np.eye(3), atol=1e-9)
    tips = {f["type"]: d.site_xpos[m.site(f["tip_site"]).id].copy() for f in hand.fingers}
    centre = d.site_xpos[m.site("kp_palm_centre").id]
    for f in hand.fingers:
        if f["type"] == "thumb":
            continue
        assert tips[f["type"]][2] > centre[2] + 0.03
        # flex: each actuated joint halfway from rest to its upper limit (abduction-like joints
        # with a symmetric range barely move the tip sideways at the halfway point of flexion)
        d2 = hand.rest_data()
        for j in f["joints"]:
            jid = m.joint(j).id
            lo, hi = m.jnt_range[jid]
            adr = m.jnt_qposadr[jid]
            if lo < -0.5 * hi:  # symmetric side-to-side joint: leave at rest
                continue
            d2.qpos[adr] += 0.5 * (hi - d2.qpos[adr])
        mujoco.mj_kinematics(m, d2)
        moved = d2.site_xpos[m.site(f["tip_site"]).id] - tips[f["type"]]
        assert moved[0] > 0.01, f"{f['type']}: flexing moved the tip by {moved}, not toward +x"
    others = [tips[t][1] for t in tips if t != "thumb"]
    thumb_base = d.xpos[m.body(hand.fingers[-1]["bodies"][0]).id]
    assert thumb_base[1] > np.mean(others) - 1e-9 or tips["thumb"][1] > max(others)


@pytest.mark.parametrize("name", HAND_NAMES)
def test_no_self_contact_at_rest(all_hands, name):
    hand = all_hands[name]
    d = hand.rest_data()
    assert d.ncon == 0


def _world_pose(d, m, gid):
    return d.geom_xpos[gid].copy(), d.geom_xmat[gid].reshape(3, 3).copy()


@pytest.mark.parametrize("name", HAND_NAMES)
def test_fingers_collide_adjacent_links_do_not(all_hands, name):
    """Moving one finger's tip geom onto another finger's geom makes a contact; overlapping a
    link with its own parent link does not."""
    hand = all_hands[name]
    m = hand.model
    comp = hand.sidecar["geom_component"]
    by_comp = {}
    for g, c in comp.items():
        by_comp.setdefault(c, []).append(m.geom(g).id)
    a = by_comp[len(hand.fingers)][-1]  # a thumb geom (last component)
    b = by_comp[1][-1]  # a geom of the first finger
    d = hand.rest_data()

    def contacts_after_moving(g_moved, g_onto):
        # recompile with the geom moved (a model edit would leave MuJoCo's midphase tree stale)
        spec = mujoco.MjSpec.from_string(hand.xml)
        body = m.geom_bodyid[g_moved]
        target, _ = _world_pose(d, m, g_onto)
        spec.geom(m.geom(g_moved).name).pos = d.xmat[body].reshape(3, 3).T @ (target - d.xpos[body])
        mm = spec.compile()
        dd = mujoco.MjData(mm)
        mujoco.mj_resetDataKeyframe(mm, dd, hand.rest_key)
        mujoco.mj_forward(mm, dd)
        return {tuple(sorted((int(c.geom1), int(c.geom2)))) for c in dd.contact[: dd.ncon]}

    assert tuple(sorted((a, b))) in contacts_after_moving(a, b)
    # a child link moved onto its parent link: no contact (MuJoCo's parent-child filter)
    pairs = [(g, h) for g in by_comp[1] for h in by_comp[1] if m.body_parentid[m.geom_bodyid[g]] == m.geom_bodyid[h]]
    assert pairs, "the first finger has no parent-child pair of geoms"
    child_geom, parent_geom = pairs[0]
    assert tuple(sorted((child_geom, parent_geom))) not in contacts_after_moving(child_geom, parent_geom)
