"""Hands in simulation: holding a pose against gravity, reaching targets (C MuJoCo), and the
same models in MJX (impl="jax"): put_model, stepping without NaN, matching C MuJoCo's steps and
forward kinematics."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from conftest import HAND_NAMES
from mujoco import mjx


def random_finger_qpos(hand, rng, n):
    """n joint configurations within range; coupled followers follow their leaders."""
    m = hand.model
    q = np.tile(hand.rest_data().qpos, (n, 1))
    for f in hand.fingers:
        for j in f["actuated_joints"]:
            jid = m.joint(j).id
            lo, hi = m.jnt_range[jid]
            q[:, m.jnt_qposadr[jid]] = rng.uniform(lo, hi, n)
    for c in hand.sidecar["couplings"]:
        lead = m.jnt_qposadr[m.joint(c["leader"]).id]
        q[:, m.jnt_qposadr[m.joint(c["joint"]).id]] = c["offset"] + c["ratio"] * q[:, lead]
    return q


def in_contact(hand, qpos) -> bool:
    d = mujoco.MjData(hand.model)
    d.qpos[:] = qpos
    mujoco.mj_forward(hand.model, d)
    return d.ncon > 0


def collision_free_path(hand, q_from, q_to, checks=6) -> bool:
    return not any(in_contact(hand, q_from + t * (q_to - q_from)) for t in np.linspace(0, 1, checks))


@pytest.mark.parametrize("name", HAND_NAMES)
def test_holds_pose_against_gravity(all_hands, name):
    """A random collision-free pose, actuator targets = that pose: over 1 s the palm drifts
    < 1 mm and no finger joint moves > 0.01 rad."""
    hand = all_hands[name]
    m = hand.model
    d = hand.rest_data()
    poses = [q for q in random_finger_qpos(hand, np.random.default_rng(3), 50) if not in_contact(hand, q)]
    assert poses, "no collision-free random pose found"
    d.qpos[:] = poses[0]
    d.ctrl[:] = d.qpos[m.jnt_qposadr[hand.actuated_joint_ids]]  # targets = current pose
    mujoco.mj_forward(m, d)
    frame = m.body("palm_frame").id
    palm0 = d.xpos[frame].copy()
    q0 = d.qpos[hand.finger_qpos_adr].copy()
    for _ in range(round(1.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    assert np.linalg.norm(d.xpos[frame] - palm0) < 1e-3
    assert np.abs(d.qpos[hand.finger_qpos_adr] - q0).max() < 0.01


@pytest.mark.parametrize("name", HAND_NAMES)
def test_reaches_commanded_targets(all_hands, name):
    """Each finger in turn is commanded to a random target in the middle of its ranges (the
    others hold still; targets whose straight path collides, e.g. a thumb folded into the palm,
    are drawn again); after 0.5 s every actuated joint is within 0.02 rad of its target."""
    hand = all_hands[name]
    m = hand.model
    lo, hi = m.actuator_ctrlrange.T
    act_adr = m.jnt_qposadr[hand.actuated_joint_ids]
    act_of = {m.joint(j).name: a for a, j in enumerate(hand.actuated_joint_ids)}
    coupled = [
        (m.jnt_qposadr[m.joint(c["joint"]).id], m.jnt_qposadr[m.joint(c["leader"]).id], c)
        for c in hand.sidecar["couplings"]
    ]
    rng = np.random.default_rng(0)
    for f in hand.fingers:
        d = hand.rest_data()
        idx = [act_of[j] for j in f["actuated_joints"]]
        for _ in range(50):
            ctrl = d.ctrl.copy()
            ctrl[idx] = lo[idx] + (hi[idx] - lo[idx]) * rng.uniform(0.3, 0.7, len(idx))
            q_to = d.qpos.copy()
            q_to[act_adr] = ctrl
            for follower, leader, c in coupled:
                q_to[follower] = c["offset"] + c["ratio"] * q_to[leader]
            if collision_free_path(hand, d.qpos.copy(), q_to):
                break
        else:
            pytest.fail(f"{f['type']}: no collision-free target in 50 draws")
        d.ctrl[:] = ctrl
        for _ in range(round(0.5 / m.opt.timestep)):
            mujoco.mj_step(m, d)
        err = np.abs(d.qpos[m.jnt_qposadr[hand.actuated_joint_ids]] - d.ctrl)
        assert err.max() < 0.02, f"{f['type']}: worst joint error {err.max():.4f} rad"


@pytest.mark.parametrize("name", HAND_NAMES)
def test_mjx_steps_and_keypoints_match_c_mujoco(all_hands, name):
    hand = all_hands[name]
    m = hand.model
    mx = mjx.put_model(m, impl="jax")

    # 10 steps toward random targets: finite, and equal to C MuJoCo's 10 steps.
    d = hand.rest_data()
    lo, hi = m.actuator_ctrlrange.T
    d.ctrl[:] = np.random.default_rng(1).uniform(lo, hi)
    dx = mjx.put_data(m, d, impl="jax")
    ten = jax.jit(lambda dx: jax.lax.fori_loop(0, 10, lambda _, x: mjx.step(mx, x), dx))
    out = ten(dx)
    for _ in range(10):
        mujoco.mj_step(m, d)
    qpos = np.asarray(out.qpos)
    assert np.isfinite(qpos).all() and np.isfinite(np.asarray(out.qvel)).all()
    np.testing.assert_allclose(qpos, d.qpos, atol=2e-4)

    # keypoints from JAX forward kinematics vs C MuJoCo at 20 random configurations
    qs = random_finger_qpos(hand, np.random.default_rng(2), 20)
    kp = jnp.asarray(hand.keypoint_site_ids)
    fk = jax.jit(jax.vmap(lambda q: mjx.kinematics(mx, dx.replace(qpos=q)).site_xpos[kp]))
    got = np.asarray(fk(jnp.asarray(qs, jnp.float32)))
    want = []
    dc = mujoco.MjData(m)
    for q in qs:
        dc.qpos[:] = q
        mujoco.mj_kinematics(m, dc)
        want.append(dc.site_xpos[hand.keypoint_site_ids].copy())
    np.testing.assert_allclose(got, np.array(want), atol=1e-5)
