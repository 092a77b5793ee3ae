"""The environment's start poses (env.core, env.poses) for every hand, on CPU.

Objects are a box and a cylinder made here (their hull is the mesh itself, their SDF a coarse
grid), so no decomposition runs. The 8 x 3 grid must put the palm centre on the 20 cm sphere
about the object's centre, the palm normal toward the centre and the thumb up, for all 24 poses
and every built-in hand; poses the start-pose test raised are reported and must be clear.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh
from conftest import TABLE1

from xhand_mjx.env import poses
from xhand_mjx.env.actions import ACTION_DIM, KEYPOINTS, WRIST_TRANSLATION
from xhand_mjx.env.core import GraspEnv
from xhand_mjx.env.rotations import mat_to_quat, quat_to_mat, rotvec_to_mat
from xhand_mjx.env.scene import env_model
from xhand_mjx.env.state import EnvConfig
from xhand_mjx.objects.decompose import pad_hulls
from xhand_mjx.objects.prepare import PreparedObject
from xhand_mjx.objects.sdf import build_sdf


def made_object(name, mesh: trimesh.Trimesh) -> PreparedObject:
    mesh.apply_translation(-mesh.center_mass)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    hull = np.asarray(mesh.convex_hull.vertices)
    return PreparedObject(
        name=name,
        source="test",
        vertices=v,
        faces=f,
        hulls=pad_hulls([hull], 1, max(len(hull), 8), np.zeros(3)),
        sdf=build_sdf(v, f, 24, 0.02),
        volume=float(mesh.volume),
        mass=0.1,
        friction=1.0,
        fit={},
        seconds=0.0,
    )


@pytest.fixture(scope="module")
def objects():
    return [
        made_object("box", trimesh.creation.box((0.06, 0.04, 0.05))),
        made_object("cyl", trimesh.creation.cylinder(0.03, 0.08, sections=16)),
    ]


def test_rotation_helpers_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        v = jnp.asarray(rng.normal(size=3) * rng.uniform(0, 3), jnp.float32)
        r = rotvec_to_mat(v)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-5)
        np.testing.assert_allclose(quat_to_mat(mat_to_quat(r)), r, atol=1e-5)
    np.testing.assert_allclose(rotvec_to_mat(jnp.zeros(3)), np.eye(3))


def test_grid_angles_are_the_predecessors():
    lat, lon = poses.grid_angles()
    assert lat.shape == lon.shape == (24,)
    np.testing.assert_allclose(np.degrees(np.unique(lat)), [0.0, 45.0, 89.1])
    np.testing.assert_allclose(np.degrees(np.unique(lon)), np.arange(-180, 180, 45))


def test_validation_poses_are_one_grid_pose_per_latitude():
    lat, lon = poses.validation_angles()
    grid = set(zip(*poses.grid_angles(), strict=True))
    assert lat.shape == lon.shape == (3,) and set(zip(lat, lon, strict=True)) <= grid  # exact grid entries
    np.testing.assert_allclose(np.degrees(lat), [0.0, 45.0, 89.1])
    np.testing.assert_allclose(np.degrees(lon), [-180.0, -45.0, 90.0])


@pytest.mark.parametrize("hand_name", list(TABLE1))
def test_grid_poses_face_the_object_thumb_up(all_hands, objects, hand_name):
    env = GraspEnv(all_hands[hand_name], objects, EnvConfig())
    lat, lon = poses.grid_angles()
    obj = jnp.array([i % 2 for i in range(24)])
    reset = jax.jit(lambda lib, key, o: env.reset(lib, key, o, lat, lon, joint_noise=False))
    data, info = reset(env.library, jax.random.PRNGKey(0), obj)
    centre = np.asarray(env.library.settled_qpos)[np.asarray(obj), :3]
    palm = np.asarray(data.site_xpos[:, env.palm_site])
    rot = np.asarray(data.xmat[:, env.palm_body]).reshape(-1, 3, 3)
    lift = np.asarray(info["lift"])
    target = palm - lift[:, None] * np.array([0.0, 0.0, 1.0])  # where the palm was put before raising
    dist = np.linalg.norm(target - centre, axis=-1)
    facing = np.einsum("ei,ei->e", rot[:, :, 0], (centre - target) / dist[:, None])
    thumb_up = rot[:, 2, 1]  # z component of the thumb axis
    print(
        f"\n{hand_name}: |palm - centre| {dist.min():.4f}..{dist.max():.4f} m, min facing {facing.min():.4f}, "
        f"min thumb-up {thumb_up.min():.3f}, raised {int((lift > 0).sum())} of 24 (max {lift.max() * 100:.1f} cm)"
    )
    np.testing.assert_allclose(dist, poses.RADIUS, atol=2e-3)  # the weld holds the palm within 2 mm
    assert facing.min() > 0.999
    assert thumb_up.min() >= -1e-3  # thumb as high as facing allows (>= 0; 0 only at the pole)
    assert bool(np.all(info["clear"]))
    # a raised pose is raised straight up, and only as far as the first clear height
    assert np.all(lift <= env.config.raise_max + 1e-6)


def test_actions_move_the_palm_in_its_own_frame_and_the_adapter_moves_keypoints(all_hands, objects):
    """A +x (palm normal) wrist translation moves the palm along its normal; a keypoint action
    moves the fingertips the asked way (the IK adapter beats no joint change); the step does
    not re-trace after the first call."""
    env = GraspEnv(all_hands["allegro"], objects, EnvConfig())
    data, _ = jax.jit(lambda lib, key, o: env.reset(lib, key, o, 0.6, 0.3, joint_noise=False))(
        env.library, jax.random.PRNGKey(1), jnp.array([0, 1])
    )
    traces = []

    def act(lib, obj, d, a):
        traces.append(1)
        return jax.vmap(env.act, in_axes=(None, 0, 0, 0))(lib, obj, d, a)[0]

    act = jax.jit(act)
    obj = jnp.array([0, 1])
    push = jnp.zeros((2, ACTION_DIM)).at[:, 0].set(1.0)  # +2.5 cm along the palm normal
    palm0 = np.asarray(data.site_xpos[:, env.palm_site])
    normal = np.asarray(data.xmat[:, env.palm_body]).reshape(-1, 3, 3)[:, :, 0]
    d1 = act(env.library, obj, data, push)
    d2 = act(env.library, obj, d1, jnp.zeros((2, ACTION_DIM)))  # hold: the weld catches up
    moved = np.asarray(d2.site_xpos[:, env.palm_site]) - palm0
    along = np.einsum("ei,ei->e", moved, normal)
    print(f"\npalm moved {along} m along its normal, {np.linalg.norm(moved, axis=-1)} in all")
    np.testing.assert_allclose(along, 0.025, atol=0.004)
    assert len(traces) == 1
    # fingertips: ask every tip to move 4 mm along the palm normal (the palmar side: closing;
    # the rest pose is open at the joint limits, so the other way is blocked)
    close = jnp.zeros((2, ACTION_DIM)).at[:, KEYPOINTS].set(jnp.tile(jnp.array([0.0, 0.0, 0.0, 1.0, 0.0, 0.0]), 5))
    tips = env.kp_sites[3::2][env.kp_mask[3::2]]
    before = np.asarray(d2.site_xpos[:, tips])
    d3 = act(env.library, obj, d2, close)
    after = np.asarray(act(env.library, obj, d3, jnp.zeros((2, ACTION_DIM))).site_xpos[:, tips])
    rot = np.asarray(d2.xmat[:, env.palm_body]).reshape(-1, 3, 3)
    along_x = np.einsum("eki,ei->ek", after - before, rot[:, :, 0])
    print(f"tips moved along the palm normal (asked +4 mm): {along_x}")
    # +-0.025 rad a step caps a fingertip at ~1.5-2.5 mm a step here: the right way, not 4 mm
    assert np.all(along_x > 0.001)
    assert len(traces) == 1
    # push straight down, into the floor, for 16 steps (40 cm asked): the wrist target stops at
    # the floor and leads the blocked palm by a bounded distance; nothing explodes
    d = d3
    c = env.config.actions
    for _ in range(16):
        down_palm = np.einsum("eij,i->ej", np.asarray(d.xmat[:, env.palm_body]).reshape(-1, 3, 3), [0, 0, -1.0])
        d = act(
            env.library, obj, d, jnp.zeros((2, ACTION_DIM)).at[:, WRIST_TRANSLATION].set(jnp.asarray(down_palm) * 1.7)
        )
    target, palm = np.asarray(d.mocap_pos[:, 0]), np.asarray(d.xpos[:, env.palm_body])
    print(f"after pushing down: target z {target[:, 2]}, palm z {palm[:, 2]}, max |qvel| {np.abs(d.qvel).max()}")
    assert np.all(target[:, 2] >= c.min_palm_z - 1e-6)
    assert np.all(np.linalg.norm(target - palm, axis=-1) <= c.max_lead + np.sqrt(3) * c.translation)
    assert np.abs(np.asarray(d.qvel)).max() < env.config.max_speed
    assert len(traces) == 1


def test_the_wrist_target_leads_the_palm_by_a_bounded_distance_and_angle(all_hands, objects):
    """bounded_target against hand values: a target 5 cm and 0.3 rad ahead comes back to
    max_lead and max_lead_rotation along the same direction and axis; one within both stays
    exactly where it was."""
    from types import SimpleNamespace

    env = GraspEnv(all_hands["allegro"], objects, EnvConfig())
    c = env.config.actions
    palm_rot = np.asarray(rotvec_to_mat(jnp.array([0.3, -0.2, 0.5])))
    xpos = np.zeros((env.palm_body + 1, 3), np.float32)
    xmat = np.tile(np.eye(3, dtype=np.float32).ravel(), (env.palm_body + 1, 1))
    xpos[env.palm_body], xmat[env.palm_body] = [0.1, -0.05, 0.2], palm_rot.ravel()
    data = SimpleNamespace(xpos=jnp.asarray(xpos), xmat=jnp.asarray(xmat))
    axis = np.array([1.0, 2.0, -2.0]) / 3.0
    far_pos = xpos[env.palm_body] + 0.05 * axis
    far_rot = palm_rot @ np.asarray(rotvec_to_mat(jnp.asarray(0.3 * axis)))
    pos, rot = env.bounded_target(data, jnp.asarray(far_pos), jnp.asarray(far_rot))
    np.testing.assert_allclose(np.asarray(pos), xpos[env.palm_body] + c.max_lead * axis, atol=1e-6)
    want = palm_rot @ np.asarray(rotvec_to_mat(jnp.asarray(c.max_lead_rotation * axis)))
    np.testing.assert_allclose(np.asarray(rot), want, atol=1e-5)
    near_pos = xpos[env.palm_body] + 0.5 * c.max_lead * axis
    near_rot = palm_rot @ np.asarray(rotvec_to_mat(jnp.asarray(0.5 * c.max_lead_rotation * axis)))
    pos, rot = env.bounded_target(data, jnp.asarray(near_pos), jnp.asarray(near_rot))
    assert np.array_equal(np.asarray(pos), near_pos.astype(np.float32))
    assert np.array_equal(np.asarray(rot), near_rot.astype(np.float32))
    # each bound on its own: a far position with a near rotation, and the other way round
    pos, rot = env.bounded_target(data, jnp.asarray(far_pos), jnp.asarray(near_rot))
    np.testing.assert_allclose(np.asarray(pos), xpos[env.palm_body] + c.max_lead * axis, atol=1e-6)
    assert np.array_equal(np.asarray(rot), near_rot.astype(np.float32))
    pos, rot = env.bounded_target(data, jnp.asarray(near_pos), jnp.asarray(far_rot))
    assert np.array_equal(np.asarray(pos), near_pos.astype(np.float32))
    np.testing.assert_allclose(np.asarray(rot), want, atol=1e-5)


@pytest.mark.parametrize("hand_name", ["shadow"])  # coupled distal joints; the others are plainer
def test_ik_adapter_reaches_reachable_keypoint_targets(all_hands, objects, hand_name):
    """Targets FK(j + dj*) with dj* in +-0.02 rad (reachable in one step): the adapter's joint
    change cuts the keypoint error by >= 80% against no change (kinematics only)."""
    from mujoco import mjx

    env = GraspEnv(all_hands[hand_name], objects, EnvConfig())
    data, _ = jax.jit(lambda lib, key: env.reset(lib, key, jnp.array([0]), 0.5, 0.0, joint_noise=True))(
        env.library, jax.random.PRNGKey(2)
    )
    data = jax.tree.map(lambda x: x[0], data)
    model = env_model(env.library.model, env.scene.per_object, 0)
    sites = env.kp_sites[2:]
    ik_adapter = jax.jit(env.ik_adapter)

    @jax.jit
    def _keypoints_after(ctrl_change, d):
        ctrl = jnp.clip(d.ctrl + ctrl_change, env.act_lo, env.act_hi)
        d = mjx.com_pos(model, mjx.kinematics(model, d.replace(qpos=env._set_fingers(d.qpos, ctrl), ctrl=ctrl)))
        return d.site_xpos[sites], d

    # arguments committed to the device (as jit outputs are): JAX compiles anew for uncommitted
    # arrays made outside jit, so one compile serves the zero change, dj and the adapter's dq
    keypoints_after = lambda c, d: _keypoints_after(*jax.device_put((c, d), jax.devices()[0]))

    base, data = keypoints_after(jnp.zeros(model.nu), data)
    rot = data.xmat[env.palm_body].reshape(3, 3)
    mask = env.kp_mask[2:]
    errors = []
    for seed in range(3):
        dj = jax.random.uniform(jax.random.PRNGKey(seed), (model.nu,), minval=-0.02, maxval=0.02)
        target, _ = keypoints_after(dj, data)
        moved = np.asarray(target - base)
        ctrl_room = np.asarray(jnp.clip(data.ctrl + dj, env.act_lo, env.act_hi) - data.ctrl)
        if np.abs(ctrl_room).max() < 1e-3:
            continue
        disp = (np.asarray(target - base) @ np.asarray(rot)).reshape(5, 2, 3)  # palm frame
        kp_action = np.stack([disp[:, 0], disp[:, 1] - disp[:, 0]], axis=1)  # middle, tip - middle
        dq = ik_adapter(model, data, jnp.asarray(kp_action, jnp.float32))
        reached, _ = keypoints_after(dq, data)
        err = np.linalg.norm(np.asarray(reached - target)[mask], axis=-1).mean()
        err0 = np.linalg.norm(moved[mask], axis=-1).mean()
        errors.append(err / err0)
    print(f"\n{hand_name}: keypoint error with the IK adapter / without: {np.round(errors, 3)}")
    assert errors and max(errors) <= 0.2


def test_grasp_quality_poses_contact_points_like_c_mujoco(all_hands, objects):
    """The virtual contact points, posed by the env's bodies, equal those from C MuJoCo's body
    frames at the same state; a hand 20 cm away from the object has Q1 = 0 (its contacts do not
    surround the object, so the origin is outside the wrench set)."""
    import mujoco

    env = GraspEnv(all_hands["allegro"], objects, EnvConfig())
    data, _ = jax.jit(lambda lib, key: env.reset(lib, key, jnp.array([0]), 0.7, 0.4, joint_noise=True))(
        env.library, jax.random.PRNGKey(0)
    )
    data = jax.tree.map(lambda x: x[0], data)
    m = env.scene.mj_model
    d = mujoco.MjData(m)
    d.qpos[:] = np.asarray(data.qpos)
    d.mocap_pos[:], d.mocap_quat[:] = np.asarray(data.mocap_pos), np.asarray(data.mocap_quat)
    mujoco.mj_kinematics(m, d)
    want = d.xpos[env.cp_body] + np.einsum("kij,kj->ki", d.xmat[env.cp_body].reshape(-1, 3, 3), env.cp_pos)
    got = np.asarray(
        data.xpos[env.cp_body]
        + jnp.einsum("kij,kj->ki", data.xmat[env.cp_body].reshape(-1, 3, 3), jnp.asarray(env.cp_pos))
    )
    np.testing.assert_allclose(got, want, atol=1e-5)
    q = jax.jit(lambda lib, d: env.grasp_quality(lib, jnp.int32(0), d))(env.library, data)
    assert float(q) == 0.0
