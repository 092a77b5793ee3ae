"""The lift test inside the batch (env.lift, env.core.step) and the scripted expert, on CPU.

One env set of the small test-written URDF hand (tests/small_env.py, shared with test_env_step:
a 2 cm cube and the box of test_env_core) serves every stepping test here: its step limit is 4,
its Q1 capacity 1 and its lift test phases short (3 + 3 + 6 + 3 decision steps), so truncation,
the Q1 deferral and a whole lift test show within a few steps. The closing tables
of the built-in hands (Shadow's contact maps included) are read off their C models, no env step.
"""

import dataclasses
import functools
import json

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import small_env as shared
import trimesh
from conftest import TABLE1
from small_env import E
from test_env_core import made_object

from xhand_mjx.env import lift
from xhand_mjx.env.actions import (
    ACTION_DIM,
    KEYPOINTS,
    STOP,
    WRIST_ROTATION,
    WRIST_TRANSLATION,
    ActionConfig,
    keypoint_entries,
)
from xhand_mjx.env.evaluate import LIFTED, OUTCOMES, evaluate, step_budget
from xhand_mjx.env.expert import (
    ExpertConfig,
    alignment,
    expert_policy,
    finger_gaps,
    grasp_centre,
    overhead,
    scripted_expert,
    witness_points,
)
from xhand_mjx.env.rotations import rotvec_to_mat
from xhand_mjx.env.scene import DECISION_DT, ObjectBody, compile_scene
from xhand_mjx.env.state import Obs
from xhand_mjx.geometry.ibs import Ibs


@pytest.fixture(scope="module")
def env(small_env):
    return small_env


@pytest.fixture(scope="module")
def step(env):
    return shared.step(env)


@pytest.fixture(scope="module")
def init(env):
    return shared.init(env)


def _cube_scene(hand):
    """The C model of `hand` with a 2 cm cube and its closing table (no MJX, no compile)."""
    cube = made_object("cube", trimesh.creation.box((0.02, 0.02, 0.02)))
    m = compile_scene(hand, ObjectBody.from_prepared(cube))
    return m, lift.closing_table(m, hand.sidecar)


@pytest.mark.parametrize("hand_name", list(TABLE1))
def test_flexion_joints_close_toward_the_palmar_side(all_hands, hand_name):
    """Forward kinematics (C MuJoCo) as the reference: turning a flexion actuator its closing
    way moves its finger tip toward the link's palmar side; every finger has >= 2 flexion
    joints, the thumb's go at 1.2 rad/s, a finger's first two at 0.8 and the rest at 0.6."""
    hand = all_hands[hand_name]
    m, table = _cube_scene(hand)
    d = mujoco.MjData(m)
    rest = m.key("rest").qpos
    act_of = {int(j): a for a, j in enumerate(m.actuator_trnid[:, 0])}
    for f in hand.sidecar["fingers"]:
        flex = [act_of[m.joint(j).id] for j in f["actuated_joints"] if table.flex[act_of[m.joint(j).id]]]
        assert len(flex) >= 2, (f["type"], flex)
        speeds = table.speed[flex]
        if f["type"] == "thumb":
            np.testing.assert_allclose(speeds, 1.2)
        else:
            np.testing.assert_allclose(speeds, [0.8, 0.8] + [0.6] * (len(flex) - 2))
        tip = m.site(f["tip_site"]).id
        for a in flex:
            j = m.actuator_trnid[a, 0]
            body = m.jnt_bodyid[j]
            qpos = m.qpos0.copy()
            for jj in range(m.njnt):  # the hand at rest, object where it was compiled
                if m.jnt_bodyid[jj] != m.body("object").id and m.jnt_type[jj] != mujoco.mjtJoint.mjJNT_FREE:
                    qpos[m.jnt_qposadr[jj]] = rest[m.jnt_qposadr[jj]]
            d.qpos[:] = qpos
            mujoco.mj_kinematics(m, d)
            before = d.site_xpos[tip].copy()
            palmar = d.xmat[body].reshape(3, 3) @ np.asarray(hand.sidecar["palmar_axis"][m.body(body).name])
            d.qpos[m.jnt_qposadr[j]] += 0.05 * table.sign[a]
            mujoco.mj_kinematics(m, d)
            moved = d.site_xpos[tip] - before
            assert moved @ palmar > 0.8 * np.linalg.norm(moved), (hand_name, m.joint(j).name)


def test_contact_maps_of_the_shadow_index(all_hands):
    """A contact on the index distal link (moved by the coupled j3, whose leader is j2) stops
    j2, j1 and the abduction j0 of the index and nothing else; its own (contact) joint is j2."""
    m, t = _cube_scene(all_hands["shadow"])
    act = {m.actuator(a).name: a for a in range(m.nu)}
    distal = m.jnt_bodyid[m.joint("index_j3").id]
    stopped = {m.actuator(a).name for a in np.flatnonzero(t.stops[distal])}
    assert stopped == {"act_index_j0", "act_index_j1", "act_index_j2"}
    assert {m.actuator(a).name for a in np.flatnonzero(t.own[distal])} == {"act_index_j2"}
    assert not t.stops[m.body("palm").id].any()
    assert t.flex[act["act_index_j1"]] and not t.flex[act["act_index_j0"]]


def _hand_at(env, palm, rot, obj: int):
    """One env's mjx.Data with the hand's palm frame at (palm, rot), fingers at rest (one
    program per env and object: run op by op, the kinematics costs far more)."""
    return _placer(env, obj)(jnp.asarray(palm, jnp.float32), jnp.asarray(rot, jnp.float32))


@functools.cache
def _placer(env, obj: int):
    from mujoco import mjx

    from xhand_mjx.env.scene import env_model

    @jax.jit
    def place(palm, rot):
        model = env_model(env.library.model, env.scene.per_object, jnp.int32(obj))
        qpos = model.qpos0.at[env.obj_qadr : env.obj_qadr + 7].set(env.library.settled_qpos[obj])
        qpos = env._set_fingers(qpos, jnp.asarray(env.rest_ctrl))
        qpos, mp, mq = env.place_hand(qpos, palm, rot)
        data = mjx.make_data(model, impl="jax").replace(
            qpos=qpos, ctrl=jnp.asarray(env.rest_ctrl), mocap_pos=mp, mocap_quat=mq
        )
        return mjx.com_pos(model, mjx.kinematics(model, data))

    return place


def index_tip_on_cube(env):
    """E copies of one env's mjx.Data (JAX backend) with the index tip pressed 1 mm into the top
    of the 2 cm cube (object 0), fingers pointing down (test_env_warp starts Warp from it too)."""
    m = env.scene.mj_model
    rot = np.diag([1.0, -1.0, -1.0])  # palm normal +x, thumb -y, fingers down
    probe = _hand_at(env, np.zeros(3), rot, 0)
    top = float(env.library.settled_qpos[0, 2]) + 0.01
    target = np.array([0.0, 0.0, top - 0.001])
    # the distal link's capsule (the tip site's body is a fixed link without geoms): its lowest
    # point is a radius below its lower end-cap centre
    geom = [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body("index_l2").id]
    assert len(geom) == 1 and m.geom_type[geom[0]] == mujoco.mjtGeom.mjGEOM_CAPSULE
    radius, half = (float(x) for x in m.geom_size[geom[0], :2])
    axis = np.asarray(probe.geom_xmat[geom[0]])[:, 2]
    caps = np.asarray(probe.geom_xpos[geom[0]]) + np.array([half, -half])[:, None] * axis
    lowest = caps[np.argmin(caps[:, 2])] - np.array([0.0, 0.0, radius])
    palm = target - lowest
    return jax.tree.map(lambda x: jnp.stack([x] * E), _hand_at(env, palm, rot, 0))


def test_a_touching_finger_stops_and_holds_while_the_others_close(env, step, init):
    """The index tip pressed 1 mm into the top of the 2 cm cube, fingers pointing down, one
    CLOSE step: the index's joints (j0, j1 and j2, all flexion on this hand) stop (held where
    they are) and the distal link's own j2 is a contact joint; every other flexion target
    (middle, thumb) moved on at its closing speed."""
    m = env.scene.mj_model
    data = index_tip_on_cube(env)
    state, _ = init(env.library, jax.random.PRNGKey(0), jnp.zeros(E, jnp.int32), 0.0, 0.0, joint_noise=False)
    state = state.replace(
        data=data, phase=jnp.full(E, lift.CLOSE, jnp.int32), obj_start=data.qpos[:, env.obj_qadr : env.obj_qadr + 3]
    )
    ctrl0 = np.asarray(data.ctrl[0])
    state, _, _, flags = step(env.library, state, jnp.zeros((E, ACTION_DIM)))
    name = {m.actuator(a).name: a for a in range(m.nu)}
    stopped = np.asarray(state.stopped[0])
    index = [name[f"act_index_j{k}"] for k in (0, 1, 2)]
    assert env.closing.flex[index].all()
    assert stopped[index].all(), stopped
    assert np.asarray(state.contact_joint[0])[name["act_index_j2"]]
    others = env.closing.flex & ~np.isin(np.arange(m.nu), index)
    assert not stopped[others].any()
    dt = DECISION_DT
    moved = (np.asarray(state.data.ctrl[0]) - ctrl0) * env.closing.sign
    lo, hi = env.act_lo, env.act_hi
    # the target moved its closing way by speed x dt, clipped to the joint's range (this hand's
    # thumb closes toward negative angles; its j1 rests at its lower limit and cannot move)
    expect = (np.clip(ctrl0 + env.closing.sign * env.closing.speed * dt, lo, hi) - ctrl0) * env.closing.sign
    np.testing.assert_allclose(moved[others], expect[others], atol=1e-5)
    held = np.asarray(state.data.ctrl[0])[index]
    qpos = np.asarray(state.data.qpos[0])[env.act_qadr[index]]
    assert np.all(np.abs(held - qpos) < 0.02), (held, qpos)  # held near where they stopped
    assert not bool(flags["unstable"][0])
    # a squeezed target past the joint range keeps pressing through the lift (no clip back)
    a = name["act_index_j2"]
    past = float(env.act_hi[a]) + 0.3
    lifting = state.replace(
        data=state.data.replace(ctrl=state.data.ctrl.at[:, a].set(past)),
        phase=jnp.full(E, lift.LIFT, jnp.int32),
        phase_steps=jnp.zeros(E, jnp.int32),
    )
    lifted, _, _, _ = step(env.library, jax.device_put(lifting), jnp.zeros((E, ACTION_DIM)))
    assert float(lifted.data.ctrl[0, a]) == pytest.approx(past, abs=1e-6)


def test_lift_test_of_an_open_hand_far_away(env, step, init):
    """Three envs stop at once with Q1 capacity 1: one Q1 per step, lowest index first, none
    dropped; then close, squeeze, lift (0.6 m) and hold take their decision steps; the hand, 20 cm from the object, lifts nothing (S = 0) and the
    terminal reward is 1200 Q1."""
    state, _ = init(
        env.library,
        jax.random.PRNGKey(1),
        jnp.array([0, 1, 0]),
        jnp.radians(45.0),
        jnp.radians(jnp.array([0.0, 90.0, 180.0])),
        joint_noise=False,
    )
    state = state.replace(phase=jnp.full(E, lift.WAIT_Q1, jnp.int32))  # int32, not weak: no recompile
    lc = env.config.lift
    zero = jnp.zeros((3, ACTION_DIM))
    phases, done, terminal = [], [], []
    mocap0 = np.asarray(state.data.mocap_pos[:, 0])
    obj0 = np.asarray(state.data.qpos[:, env.obj_qadr : env.obj_qadr + 3])
    ctrl0 = np.asarray(state.data.ctrl)
    for _ in range(lc.post_steps + 3):
        state, _, rewards, flags = step(env.library, state, zero)
        phases.append(np.asarray(state.phase))
        done.append(np.asarray(flags["lift_done"]))
        terminal.append(np.asarray(rewards["grasp_terminal"]))
    phases = np.array(phases)
    # Q1 deferral: env 0 measured at step 1, env 1 at step 2, env 2 at step 3
    np.testing.assert_array_equal(phases[0], [lift.CLOSE, lift.WAIT_Q1, lift.WAIT_Q1])
    np.testing.assert_array_equal(phases[1], [lift.CLOSE, lift.CLOSE, lift.WAIT_Q1])
    np.testing.assert_array_equal(phases[2], [lift.CLOSE, lift.CLOSE, lift.CLOSE])
    n = {
        p: lc.steps(s)
        for p, s in (
            (lift.CLOSE, lc.close_seconds),
            (lift.SQUEEZE, lc.squeeze_seconds),
            (lift.LIFT, lc.lift_seconds),
            (lift.HOLD, lc.hold_seconds),
        )
    }
    for e in range(3):
        for p, steps in n.items():
            assert int(np.sum(phases[:, e] == p)) == steps, (e, p)
    done = np.array(done)
    assert done.sum(axis=0).tolist() == [1, 1, 1]
    assert np.all(np.asarray(state.phase) == lift.DONE)
    np.testing.assert_allclose(np.asarray(state.data.mocap_pos[:, 0]) - mocap0, [[0, 0, lc.lift_height]] * 3, atol=1e-5)
    assert not np.asarray(state.success).any()
    np.testing.assert_allclose(np.asarray(state.data.qpos[:, env.obj_qadr : env.obj_qadr + 3]), obj0, atol=0.005)
    q1 = np.asarray(state.q1)
    assert np.all(np.isfinite(q1)) and np.all(q1 >= 0)
    np.testing.assert_allclose(np.array(terminal).sum(axis=0), 1200.0 * q1, rtol=1e-6)
    # nothing touched: the flexion targets closed by speed x 0.5 s (clipped to their range)
    closed = (np.asarray(state.data.ctrl) - ctrl0) * env.closing.sign
    want = (
        np.clip(ctrl0 + env.closing.sign * env.closing.speed * n[lift.CLOSE] * DECISION_DT, env.act_lo, env.act_hi)
        - ctrl0
    )
    np.testing.assert_allclose(closed, want * env.closing.sign, atol=1e-4)


def test_a_hand_that_never_stops_times_out(env, step, init):
    state, _ = init(
        env.library,
        jax.random.PRNGKey(2),
        jnp.array([1, 1, 0]),
        jnp.radians(45.0),
        jnp.radians(jnp.array([0.0, 180.0, 90.0])),
        joint_noise=False,
    )
    never = jnp.zeros((E, ACTION_DIM)).at[:, STOP].set(-1.0)
    for k in range(env.config.rewards.max_steps):
        state, _, rewards, flags = step(env.library, state, never)
        last = k == env.config.rewards.max_steps - 1
        assert np.all(np.asarray(flags["truncated"]) == last)
        assert not np.asarray(flags["terminate"]).any() and not np.asarray(flags["lift_done"]).any()
        np.testing.assert_allclose(np.asarray(rewards["grasp_step"]), -3.0 + 0.25)
    assert np.all(np.asarray(state.phase) == lift.DONE)
    np.testing.assert_array_equal(np.asarray(state.length), env.config.rewards.max_steps)


def _obs(near, gap_hand_dist, n=1):
    """An Obs with given per-component counts m_i and one IBS point between palm and object at
    hand distance `gap_hand_dist`, keypoints of an open hand (fingers along +z)."""
    f = jnp.zeros((n, 4, 18)).at[:, 0, 9].set(gap_hand_dist).at[:, 0, 12].set(1.0)
    f = f.at[:, 0, 0].set(0.03).at[:, 0, 6].set(1.0).at[:, 0, 10].set(gap_hand_dist)
    ibs = Ibs(
        features=f,
        points=jnp.zeros((n, 4, 3)),
        valid=jnp.zeros((n, 4), bool).at[:, 0].set(True),
        slot=jnp.zeros((n, 4), jnp.int32),
        near_object=jnp.asarray(near, jnp.int32).reshape(n, 6),
        penetrating=jnp.zeros((n, 6), jnp.int32),
        n_cells=jnp.zeros(n, jnp.int32),
        n_projected=jnp.zeros(n, jnp.int32),
        n_blocks=jnp.zeros(n, jnp.int32),
    )
    kp = jnp.zeros((n, 12, 3)).at[:, 2:, 2].set(jnp.tile(jnp.array([0.06, 0.1]), 5))
    return Obs(
        ibs=ibs,
        keypoints=kp,
        keypoint_mask=jnp.ones((n, 12), bool).at[:, 2:4].set(False),
        joints=jnp.zeros((n, 18)),
        up=jnp.zeros((n, 3)),
    )


def test_scripted_expert_approaches_closes_and_stops():
    cfg = ExpertConfig()
    far = scripted_expert(_obs([0] * 6, 0.05))
    assert float(far[0, 0]) == pytest.approx(cfg.approach) and float(far[0, -1]) == -1.0
    assert np.all(np.asarray(far[0, WRIST_TRANSLATION.start + 1 : STOP]) == 0)  # by default only the approach moves
    # the pre-shaping options: approaching, only the thumb moves (its tip is in the palm plane:
    # it opposes), palmar; an opposed thumb stays
    shaping = ExpertConfig(centre_fraction=0.3, oppose_thumb=True)
    far = scripted_expert(_obs([0] * 6, 0.05), shaping)
    far_kp = keypoint_entries(np.asarray(far[0]))
    assert np.all(far_kp[:4] == 0) and far_kp[4, 0, 0] > 0.9
    opposed = _obs([0] * 6, 0.05)
    opposed = opposed.replace(keypoints=opposed.keypoints.at[:, 11, 0].set(shaping.thumb_depth + 0.01))
    assert np.all(np.asarray(scripted_expert(opposed, shaping)[0, KEYPOINTS]) == 0)
    # centring: the object point seen at (0.03, 0, 0) lies short of its target z = 0.3 x 0.06 m
    # (the mean middle keypoint); the wrist moves -z, by the gain x the error over the range
    assert float(far[0, 1]) == pytest.approx(0.0, abs=1e-6)
    assert float(far[0, 2]) == pytest.approx(-shaping.centre_gain * 0.3 * 0.06 / 0.025, rel=1e-5)
    near = scripted_expert(_obs([10, 0, 0, 0, 0, 0], 0.01))  # palm 2 cm off: close the fingers
    a = np.asarray(near[0])
    assert a[0] == 0 and a[-1] == -1.0
    kp = keypoint_entries(a)
    assert np.all(kp[0] == 0)  # the absent pinky asks for nothing
    assert np.all(kp[1:, 0, 0] > 0.9)  # middle keypoints along the palm normal
    tip = kp[1:, 0] + kp[1:, 1]  # the tip moves toward the object points (x 0.03 + 0.01 ahead)
    assert np.all(tip[:, 2] < 0) and np.all(tip[:, 0] < 1.0)
    stop = scripted_expert(_obs([10, 0, 4, 3, 0, 5], 0.01))  # three fingers close
    assert float(stop[0, -1]) == 1.0


def test_expert_stop_gap_counts_fingers_by_their_gap():
    """With stop_gap > 0 the stop counts fingers nearer than it to the object (twice the hand
    distance of their IBS points on the object), whatever their counts m_i."""
    obs = _obs([10, 0, 4, 3, 0, 5], 0.01)  # three fingers close by the counts ...
    f = obs.ibs.features.at[:, 1:4, 12].set(1.0)  # ... and IBS points of ring, middle, thumb
    f = f.at[:, 1, 9].set(0.001).at[:, 2, 9].set(0.002).at[:, 3, 9].set(0.004)  # gaps 2, 4, 8 mm
    obs = obs.replace(
        ibs=obs.ibs.replace(
            features=f, valid=obs.ibs.valid.at[:, 1:4].set(True), slot=obs.ibs.slot.at[:, 1:4].set(jnp.array([2, 3, 5]))
        )
    )
    np.testing.assert_allclose(np.asarray(finger_gaps(obs))[0], [np.inf, 0.002, 0.004, np.inf, 0.008])
    stop_at = lambda gap, fingers: float(scripted_expert(obs, ExpertConfig(stop_gap=gap, stop_fingers=fingers))[0, -1])
    assert stop_at(0.005, 2) == 1.0 and stop_at(0.005, 3) == -1.0 and stop_at(0.009, 3) == 1.0
    assert stop_at(0.0, 3) == 1.0  # 0: by the counts, as before


def test_lift_config_rejects_an_unknown_squeeze():
    with pytest.raises(ValueError, match="squeeze_joints"):
        lift.LiftConfig(squeeze_joints="everything")


def test_evaluate_runs_every_pose_to_its_end(env):
    """The expert on one object x three poses (E envs: the compiled step of the other tests)
    with a 4-step limit: every episode ends (stopped or truncated) within the step budget, the
    loop stops when they have; the table lists the object."""
    from xhand_mjx.env.film import Recorder

    recorder = Recorder(every=1)  # a watch changes nothing of the run (the outcomes below are compared with it)
    res = evaluate(
        env,
        expert_policy(),
        None,
        jax.random.PRNGKey(0),
        objects=["box"],
        latitude=np.radians([45.0, 89.1, 0.0]),
        longitude=np.radians([0.0, 90.0, 180.0]),
        watch=recorder,
    )
    assert res.success.shape == (1, E)
    # the watch saw the start and every step until all episodes were over
    assert recorder.steps == list(range(res.decision_steps + 1)) and recorder.frames[-1]["qpos"].shape[0] == E
    for i in range(E):
        frames, _ = recorder.episode(i)
        assert frames[-1]["phase"] == lift.DONE and frames[0]["obj"] == env.object_names.index("box")
    assert np.all(res.stopped | res.truncated | res.unstable)
    assert res.decision_steps <= step_budget(env, E)
    assert not res.success[~res.stopped].any()
    table = res.table()
    assert "box" in table and "mean" in table
    # one outcome per episode, the same in the json record (xhand evaluate's file beside the table)
    counts = res.outcome_counts()
    assert counts.sum() == E and counts[0, LIFTED] == res.success.sum()
    record = json.loads(json.dumps(res.record()))["objects"][0]
    assert record["name"] == "box" and sum(record["outcomes"].values()) == record["episodes"] == E
    assert record["poses"]["outcome"] == [OUTCOMES[k] for k in res.outcome()[0]]
    # split into runs of E envs (the CPU default's form): a fourth pose makes a second run, padded
    # to E; the first run is the unsplit one above, outcome for outcome
    split = evaluate(
        env,
        expert_policy(),
        None,
        jax.random.PRNGKey(0),
        objects=["box"],
        batch=E,
        latitude=np.radians([45.0, 89.1, 0.0, 45.0]),
        longitude=np.radians([0.0, 90.0, 180.0, 270.0]),
    )
    assert split.success.shape == (1, E + 1)
    for name in ("success", "q1", "length", "stopped", "truncated", "unstable", "raised"):
        np.testing.assert_array_equal(getattr(split, name)[:, :E], getattr(res, name), err_msg=name)
    assert np.all(split.stopped | split.truncated | split.unstable)
    with pytest.raises(ValueError, match="batch"):
        evaluate(env, expert_policy(), None, objects=["box"], batch=0)


def test_expert_shaping_knobs_aim_the_tips():
    """tip_depth moves the tips' target beyond the grasp centre along the palm normal;
    thumb_to_fingers aims the thumb at the other fingers' mean tip; preshape_depth curls the
    fingers while approaching (tip keypoints only) and sends the thumb toward the point in
    front of the palm where centre_fraction puts the object, until each tip is deep enough."""
    near = _obs([10, 0, 0, 0, 0, 0], 0.01)  # closing: the IBS point (0.03, 0, 0) sees the object at x 0.04
    flat = keypoint_entries(np.asarray(scripted_expert(near)[0]))
    deep = keypoint_entries(np.asarray(scripted_expert(near, ExpertConfig(tip_depth=0.05))[0]))
    # tips at x = 0, z = 0.1 toward (0.04, 0, 0) vs (0.09, 0, 0): a larger palm-normal share
    unit = lambda v: v / np.linalg.norm(v)
    np.testing.assert_allclose(
        (deep[1:, 0] + deep[1:, 1])[:, [0, 2]], np.tile(unit(np.array([0.09, -0.1])), (4, 1)), rtol=1e-5
    )
    assert np.all(deep[1:, 1, 0] > flat[1:, 1, 0])
    aside = near.replace(keypoints=near.keypoints.at[:, 11].set(jnp.array([0.0, 0.08, 0.02])))  # thumb tip
    thumb = keypoint_entries(np.asarray(scripted_expert(aside, ExpertConfig(thumb_to_fingers=True))[0]))
    np.testing.assert_array_equal(thumb[:4], flat[:4])  # the other fingers are unchanged
    # the thumb's tip aims at the others' mean tip (0, 0, 0.1)
    np.testing.assert_allclose(thumb[4, 0] + thumb[4, 1], unit(np.array([0.0, -0.08, 0.08])), atol=1e-6)
    far = _obs([0] * 6, 0.05)
    far = far.replace(keypoints=far.keypoints.at[:, 11].set(jnp.array([0.0, 0.08, 0.02])))  # thumb aside
    cfg = ExpertConfig(preshape_depth=0.04, centre_fraction=0.5)
    shaped = keypoint_entries(np.asarray(scripted_expert(far, cfg)[0]))
    assert float(scripted_expert(far, cfg)[0, 0]) == pytest.approx(cfg.approach)  # still approaching
    np.testing.assert_array_equal(shaped[0], 0.0)  # the absent pinky asks for nothing
    np.testing.assert_array_equal(shaped[1:4, 0], 0.0)  # the fingers hook: middle keypoints stay ...
    np.testing.assert_array_equal(shaped[1:4, 1], np.tile([1.0, 0.0, 0.0], (3, 1)))  # ... tips go palmar
    # thumb tip (0, 0.08, 0.02) toward (0.04, 0, 0.5 x 0.06 mean middle z)
    np.testing.assert_allclose(shaped[4, 0] + shaped[4, 1], unit(np.array([0.04, -0.08, 0.01])), rtol=1e-5)
    # thumb_gap: the thumb aims 1 cm short (palm -z) of the seen object point of least z: of
    # points at z 0.02 and 0.05 seen on the object, 0.02 (an invalid row at -0.05 and a floor
    # row at -0.04 do not count), so at z 0.01; where none is seen, where centring puts the object
    f = jnp.zeros((1, 4, 18)).at[0, :, 0].set(0.03).at[0, :, 2].set(jnp.array([0.02, 0.05, -0.05, -0.04]))
    f = f.at[0, :, 9].set(0.05).at[0, :, 12].set(jnp.array([1.0, 1.0, 1.0, 0.0]))
    seen = far.replace(ibs=far.ibs.replace(features=f, valid=jnp.array([[True, True, False, True]])))
    gap_cfg = dataclasses.replace(cfg, thumb_gap=0.01)
    gap = keypoint_entries(np.asarray(scripted_expert(seen, gap_cfg)[0]))
    np.testing.assert_allclose(gap[4, 0] + gap[4, 1], unit(np.array([0.04, -0.08, -0.01])), rtol=1e-5)
    np.testing.assert_array_equal(gap[:4], shaped[:4])
    unseen = far.replace(ibs=far.ibs.replace(valid=jnp.zeros((1, 4), bool)))
    fallback = keypoint_entries(np.asarray(scripted_expert(unseen, gap_cfg)[0]))
    np.testing.assert_allclose(fallback[4, 0] + fallback[4, 1], unit(np.array([0.04, -0.08, 0.01])), rtol=1e-5)
    # the fingers stop hooking once their tips are deep enough; the thumb shapes on until its tip
    # is within THUMB_REACHED of its target, then nothing moves
    deep_tips = far.replace(keypoints=far.keypoints.at[:, 3::2, 0].set(0.05))
    deep = keypoint_entries(np.asarray(scripted_expert(deep_tips, cfg)[0]))
    np.testing.assert_array_equal(deep[:4], 0.0)
    assert np.abs(deep[4]).max() > 0.5
    at_target = deep_tips.replace(keypoints=deep_tips.keypoints.at[:, 11].set(jnp.array([0.045, 0.005, 0.03])))
    np.testing.assert_array_equal(np.asarray(scripted_expert(at_target, cfg)[0, KEYPOINTS]), 0.0)


def test_expert_claw_waits_for_its_shape_and_brings_the_near_face_to_the_thumb():
    """shape_wait slows the approach while a finger tip is short of preshape_depth or the thumb
    tip is off its target, and not once the claw is shaped; near_to_thumb centres the object's
    near face (least seen z) near_to_thumb beyond the thumb tip (palm z), not the grasp centre
    at centre_fraction x reach, and falls back to that without a thumb."""
    cfg = ExpertConfig(preshape_depth=0.04, centre_fraction=0.5, shape_wait=0.25)
    far = _obs([0] * 6, 0.05)
    far = far.replace(keypoints=far.keypoints.at[:, 11].set(jnp.array([0.0, 0.08, 0.02])))  # thumb aside
    assert float(scripted_expert(far, cfg)[0, 0]) == pytest.approx(0.25 * cfg.approach)
    shaped = far.replace(
        keypoints=far.keypoints.at[:, 3::2, 0].set(0.05).at[:, 11].set(jnp.array([0.045, 0.005, 0.03]))
    )
    assert float(scripted_expert(shaped, cfg)[0, 0]) == pytest.approx(cfg.approach)
    thumb_off = shaped.replace(keypoints=shaped.keypoints.at[:, 11, 1].set(0.03))  # 2.5 cm off target
    assert float(scripted_expert(thumb_off, cfg)[0, 0]) == pytest.approx(0.25 * cfg.approach)
    shallow = shaped.replace(keypoints=shaped.keypoints.at[:, 11, 0].set(0.03))  # 1 cm short of the depth
    shallow_act = np.asarray(scripted_expert(shallow, cfg)[0])
    assert shallow_act[0] == pytest.approx(0.25 * cfg.approach)
    assert np.abs(keypoint_entries(shallow_act)[-1]).max() > 0.5  # ... and the thumb keeps shaping (it does not freeze)
    deeper = shaped.replace(keypoints=shaped.keypoints.at[:, 11, 0].set(0.09))  # past the depth: shaped
    assert float(scripted_expert(deeper, cfg)[0, 0]) == pytest.approx(cfg.approach)
    assert float(scripted_expert(far, dataclasses.replace(cfg, shape_wait=1.0))[0, 0]) == pytest.approx(cfg.approach)
    # seen object points at z 0.02 and 0.05 (y 0): the near face at z 0.02, the thumb tip at z 0.02
    f = jnp.zeros((1, 4, 18)).at[0, :, 0].set(0.03).at[0, :, 2].set(jnp.array([0.02, 0.05, -0.05, -0.04]))
    f = f.at[0, :, 9].set(0.05).at[0, :, 12].set(jnp.array([1.0, 1.0, 1.0, 0.0]))
    seen = far.replace(ibs=far.ibs.replace(features=f, valid=jnp.array([[True, True, False, True]])))
    near_cfg = ExpertConfig(preshape_depth=0.04, centre_fraction=0.5, near_to_thumb=0.01)
    move = np.asarray(scripted_expert(seen, near_cfg)[0, 1:3])
    # the near face 0.02 short of thumb z + 0.01 = 0.03: the wrist moves -z by gain x 0.01 / range
    np.testing.assert_allclose(move, [0.0, -near_cfg.centre_gain * 0.01 / 0.025], atol=1e-6)
    # without near_to_thumb: the grasp centre z 0.035 beyond 0.5 x 0.06, the wrist moves +z
    plain = np.asarray(scripted_expert(seen, dataclasses.replace(near_cfg, near_to_thumb=0.0))[0, 1:3])
    np.testing.assert_allclose(plain, [0.0, near_cfg.centre_gain * 0.005 / 0.025], atol=1e-6)
    no_thumb = seen.replace(keypoint_mask=seen.keypoint_mask.at[:, 10:].set(False))
    np.testing.assert_allclose(np.asarray(scripted_expert(no_thumb, near_cfg)[0, 1:3]), plain, atol=1e-6)


def test_expert_alignment_rolls_the_long_axis_onto_the_finger_row():
    """align_gain: the seen object points' long axis at angle a from palm y (in the palm y-z
    plane) asks for a roll of gain x a about the palm normal, the smaller turn (the axis has
    no sign: 120 degrees is -60); points not seen on the object do not count; a round patch,
    or too few points, asks for none. The roll, applied as the env applies it, turns the axis
    toward palm y."""

    def patch(angle_deg, long=0.03, short=0.005, distractors=0):
        """8 seen object points along angle_deg, then `distractors` rows of a long line at
        angle_deg + 90: half invalid, half valid but on the floor (channel 12 = 0)."""

        def line(a_deg, ln, sh):
            a = np.radians(a_deg)
            u, v = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])
            return [s * ln * u + t * sh * v for s in (-1, -0.5, 0.5, 1) for t in (-1, 1)]

        yz = line(angle_deg, long, short) + line(angle_deg + 90, 0.1, 0.0)[:distractors]
        pts = np.array([[0.04, y, z] for y, z in yz], np.float32)
        n = len(pts)
        on_obj = np.arange(n) < 8 + distractors // 2
        obs = _obs([0] * 6, 0.05)
        f = jnp.zeros((1, n, 18)).at[0, :, 0:3].set(pts).at[0, :, 12].set(on_obj.astype(np.float32))
        f = f.at[:, :, 9].set(0.05)
        valid = (np.arange(n) < 8) | (np.arange(n) >= 8 + distractors // 2)
        return obs.replace(
            ibs=obs.ibs.replace(features=f, valid=jnp.asarray(valid)[None], slot=jnp.zeros((1, n), jnp.int32))
        ), pts[:8]

    def _align(obs, cfg):  # as scripted_expert calls it: about the seen points' mean
        return alignment(obs, grasp_centre(obs, cfg.grasp_depth), cfg)[0]

    cfg = ExpertConfig(align_gain=0.02)
    per_rad = cfg.align_gain / ActionConfig.rotation
    for angle, want in ((30.0, 30.0), (-60.0, -60.0), (120.0, -60.0), (0.0, 0.0)):
        np.testing.assert_allclose(float(_align(patch(angle)[0], cfg)), per_rad * np.radians(want), atol=1e-5)
    masked = patch(30.0, distractors=8)[0]  # invalid and floor rows along -60 leave the answer
    np.testing.assert_allclose(float(_align(masked, cfg)), per_rad * np.radians(30.0), atol=1e-5)
    round_patch = patch(30.0, long=0.01, short=0.01 * np.sqrt(0.625))[0]  # equal variances
    assert float(_align(round_patch, cfg)) == 0.0
    few, _ = patch(30.0)
    few = few.replace(ibs=few.ibs.replace(valid=few.ibs.valid.at[:, 4:].set(False)))  # 4 points
    assert float(_align(few, cfg)) == 0.0
    # applied as the env applies it (the wrist frame times rotvec_to_mat of the action's rotation),
    # a roll by gain x a leaves the axis at (1 - gain) x a in the new palm frame
    gain, angle = 0.5, 0.5
    obs, pts = patch(angle)
    act = scripted_expert(obs, ExpertConfig(align_gain=gain))
    assert abs(float(act[0, 3])) < 1.0 and np.all(np.asarray(act[0, WRIST_ROTATION][1:]) == 0)  # unclipped, roll only
    r = np.asarray(rotvec_to_mat(act[0, WRIST_ROTATION] * ActionConfig.rotation))
    new = pts @ r  # palm coordinates after the roll: R^T p for each point p
    w, v = np.linalg.eigh(np.cov(new[:, 1:3].T))
    major = v[:, np.argmax(w)]
    seen_at = np.degrees(np.arctan(major[1] / major[0]))
    np.testing.assert_allclose(seen_at, (1 - gain) * angle, atol=0.01)
    assert float(scripted_expert(patch(30.0)[0], ExpertConfig(align_gain=0.5))[0, 3]) == 1.0  # clipped


def test_witness_points_reach_the_surface_from_outside_and_inside():
    """An IBS point's nearest scene point: its direction channels point at the surface from
    either side (geometry.scene_distance), its distance is signed; 1 cm outside at x 0.03 and
    1 cm inside at x 0.05, a surface at x 0.04 is reached both times."""
    f = jnp.zeros((1, 2, 18)).at[0, :, 0].set(jnp.array([0.03, 0.05]))
    f = f.at[0, 0, 6].set(1.0).at[0, 1, 6].set(-1.0).at[0, :, 10].set(jnp.array([0.01, -0.01]))
    obs = _obs([0] * 6, 0.05)
    obs = obs.replace(ibs=obs.ibs.replace(features=f))
    np.testing.assert_allclose(np.asarray(witness_points(obs))[0, :, 0], [0.04, 0.04], atol=1e-7)


def test_expert_overhead_turns_the_palm_down_and_hovers_before_descending():
    """overhead: a palm facing sideways (world up = palm y, as at latitude 0) tilts toward world
    down (checked by applying the rotation as the env does) and, with the object seen 20 cm
    ahead and 3 cm below, moves to where its lowest finger tip is `overhead` above the top
    instead of along the palm normal; a palm facing down with the object right below descends
    as without it."""

    def seen_at(obs, point, up):
        f = jnp.zeros((1, 1, 18)).at[0, 0, 0:3].set(jnp.asarray(point)).at[0, 0, 12].set(1.0).at[0, 0, 9].set(0.05)
        ibs = obs.ibs.replace(features=f, valid=jnp.ones((1, 1), bool), slot=jnp.zeros((1, 1), jnp.int32))
        return obs.replace(ibs=ibs, up=jnp.asarray(up, jnp.float32)[None])

    cfg = ExpertConfig(overhead=0.06)
    side = seen_at(_obs([0] * 6, 0.05), [0.2, -0.03, 0.0], [0.0, 1.0, 0.0])
    # the point: 0.2 ahead (palm x, horizontal here), up (palm y) by the top's -0.03, plus 0.06,
    # plus 0.03 for the lowest tip (the pinky is absent; the others' tips sit at palm y 0 but the
    # thumb's, moved to y -0.03): 0.5 x offset / range
    low_thumb = side.replace(keypoints=side.keypoints.at[:, 11, 1].set(-0.03))
    a = np.asarray(scripted_expert(low_thumb, cfg)[0])
    np.testing.assert_allclose(
        a[WRIST_TRANSLATION], np.clip(0.5 * np.array([0.2, 0.06, 0.0]) / 0.025, -1, 1), atol=1e-6
    )
    absent = low_thumb.replace(keypoint_mask=low_thumb.keypoint_mask.at[:, 10:].set(False))  # no thumb
    np.testing.assert_allclose(np.asarray(scripted_expert(absent, cfg)[0, 1]), 0.5 * 0.03 / 0.025, atol=1e-6)
    a = np.asarray(scripted_expert(side, cfg)[0])
    np.testing.assert_allclose(
        a[WRIST_TRANSLATION], np.clip(0.5 * np.array([0.2, 0.03, 0.0]) / 0.025, -1, 1), atol=1e-6
    )
    assert a[3] == 0.0 and a[5] == pytest.approx(-1.0)  # a 90-degree tilt about palm -z, clipped
    turned = np.asarray(rotvec_to_mat(jnp.asarray(a[WRIST_ROTATION]) * ActionConfig.rotation)) @ np.array(
        [1.0, 0.0, 0.0]
    )
    assert turned @ np.array([0.0, -1.0, 0.0]) > 0.02  # the palm normal turns toward world down
    below = seen_at(_obs([0] * 6, 0.05), [0.05, 0.0, 0.0], [-1.0, 0.0, 0.0])
    plain = np.asarray(scripted_expert(below, ExpertConfig())[0])
    np.testing.assert_allclose(np.asarray(scripted_expert(below, cfg)[0]), plain, atol=1e-6)
    assert plain[0] == pytest.approx(cfg.approach)


def test_expert_overhead_descent_waits_for_the_claw_and_wait_thumb_drops_the_thumb_place():
    """With the claw and overhead, a palm facing down over the object (nothing to hover for)
    with every tip deep enough but the thumb 5 cm off its place across the palm: by default the
    descent waits (the wrist moves to the hover point, not along the palm normal at the slowed
    speed); with wait_thumb=False it descends at shape_wait x approach."""
    obs = _obs([0] * 6, 0.05)
    f = jnp.zeros((1, 1, 18)).at[0, 0, 0:3].set(jnp.array([0.05, 0.0, 0.03])).at[0, 0, 12].set(1.0)
    ibs = obs.ibs.replace(
        features=f.at[0, 0, 9].set(0.05), valid=jnp.ones((1, 1), bool), slot=jnp.zeros((1, 1), jnp.int32)
    )
    kp = obs.keypoints.at[:, 3::2, 0].set(0.05).at[:, 11].set(jnp.array([0.05, 0.05, 0.03]))
    obs = obs.replace(ibs=ibs, keypoints=kp, up=jnp.array([[-1.0, 0.0, 0.0]]))
    cfg = ExpertConfig(preshape_depth=0.04, centre_fraction=0.5, shape_wait=0.25, overhead=0.015)
    waiting = np.asarray(scripted_expert(obs, cfg)[0])
    hover, move, _ = overhead(obs, grasp_centre(obs, cfg.grasp_depth), cfg)
    assert not bool(hover[0])  # facing down, over the object: only the claw's shape holds it
    np.testing.assert_allclose(waiting[WRIST_TRANSLATION], np.asarray(move[0]), atol=1e-6)
    descending = np.asarray(scripted_expert(obs, dataclasses.replace(cfg, wait_thumb=False))[0])
    assert descending[0] == pytest.approx(0.25 * cfg.approach)
    assert waiting[0] != pytest.approx(descending[0])
