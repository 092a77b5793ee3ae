"""The learned adapter: its forward kinematics against C MuJoCo, the capsule distance against
brute force, the self-collision term, and a short training that cuts the keypoint error."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.distance import cdist

from xhand_mjx import hands
from xhand_mjx.learn.adapter import (
    HandKinematics,
    init_adapter,
    keypoint_error,
    make_adapter,
    random_targets,
    segment_distance,
    train_adapter,
)


@pytest.fixture(scope="module", params=["shadow", "allegro"])
def kin(request):
    return HandKinematics(hands.load(request.param))


def c_keypoints(kin: HandKinematics, joints: np.ndarray) -> np.ndarray:
    """The same 12 keypoints by C MuJoCo (qpos from the couplings in the sidecar, by name)."""
    h = kin.hand
    m = h.model
    d = mujoco.MjData(m)
    d.qpos[:] = m.key_qpos[h.rest_key]
    for a, j in enumerate(m.actuator_trnid[:, 0]):
        d.qpos[m.jnt_qposadr[j]] = joints[a]
    for c in h.sidecar["couplings"]:
        leader = m.actuator_trnid[:, 0].tolist().index(m.joint(c["leader"]).id)
        d.qpos[m.jnt_qposadr[m.joint(c["joint"]).id]] = c["ratio"] * joints[leader]
    mujoco.mj_kinematics(m, d)
    rot = d.xmat[m.body(h.sidecar["palm_frame_body"]).id].reshape(3, 3)
    pts = d.site_xpos[kin.sites]
    return (pts - pts[1]) @ rot


def test_keypoints_match_c_mujoco(kin):
    rng = np.random.default_rng(0)
    lo, hi = np.asarray(kin.lo), np.asarray(kin.hi)
    keypoints = jax.jit(kin.keypoints)  # one program: run op by op, the kinematics costs far more
    for joints in [kin.rest_joints(), *rng.uniform(lo, hi, (3, kin.nu)).astype(np.float32)]:
        np.testing.assert_allclose(np.asarray(keypoints(jnp.asarray(joints))), c_keypoints(kin, joints), atol=2e-6)


def test_segment_distance_matches_brute_force():
    rng = np.random.default_rng(1)
    p0, p1, q0, q1 = (rng.normal(size=(50, 3)) * 0.05 for _ in range(4))
    t = np.linspace(0, 1, 2001)[:, None, None]
    a, b = p0 + t * (p1 - p0), q0 + t * (q1 - q0)
    # dense point sets: within a spacing of the true distance
    brute = np.array([cdist(a[:, i], b[:, i]).min() for i in range(50)])
    got = np.asarray(segment_distance(*(jnp.asarray(x) for x in (p0, p1, q0, q1))))
    assert np.all(got >= brute - 1e-6)
    # the sampled form is within half a sample spacing of the longer segment of the truth
    spacing = np.maximum(np.linalg.norm(p1 - p0, axis=-1), np.linalg.norm(q1 - q0, axis=-1)) / 8
    assert np.all(got - brute <= 0.5 * spacing + 1e-6)


def test_self_collision_is_zero_at_rest_and_counts_only_what_a_change_adds(kin):
    rest = jnp.asarray(kin.rest_joints())
    assert float(jax.jit(kin.self_collision)(rest)) == 0.0
    rng = np.random.default_rng(2)
    lo, hi = np.asarray(kin.lo), np.asarray(kin.hi)
    joints = jnp.asarray(rng.uniform(lo, hi, (64, kin.nu)), jnp.float32)
    batched = jax.jit(jax.vmap(kin.self_collision))  # (op by op, the batched kinematics takes minutes)
    overlap = np.asarray(batched(joints))
    assert np.any(overlap > 0)  # random poses cross fingers
    # a change that adds nothing adds no penalty, whatever the pose already overlaps
    np.testing.assert_array_equal(np.asarray(batched(joints, joints)), 0.0)


def test_a_short_training_cuts_the_keypoint_error_on_held_out_targets():
    # Allegro only: Shadow's FK gradient compiles for minutes on a CI core; every hand's full
    # training (>= 80% cut) is measured in experiments/probes/check_adapters.py
    kin = HandKinematics(hands.load("allegro"))
    adapter = make_adapter(kin)
    params = init_adapter(adapter, jax.random.PRNGKey(0))
    params, losses = train_adapter(params, adapter, kin, jax.random.PRNGKey(1), 200, 32)
    # the held-out targets and errors as programs (op by op, 256 batched kinematics take minutes)
    j, p, d, dj = jax.jit(random_targets, static_argnums=(0, 2))(kin, jax.random.PRNGKey(99), 256)
    error = jax.jit(lambda change: keypoint_error(kin, j, p, d, change).mean())
    zero = float(error(jnp.zeros_like(dj)))
    learned = float(error(adapter.apply(params, j, p, d)))
    exact = float(error(dj))
    assert exact < 1e-5 and zero > 5e-4  # the targets are reachable, and not trivially near
    assert learned < 0.5 * zero, (zero, learned)
    assert float(np.mean(losses[-50:])) < 0.5 * float(np.mean(losses[:50]))
