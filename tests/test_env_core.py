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

from xhand_mjx.env import poses
from xhand_mjx.env.core import EnvConfig, GraspEnv, mat_to_quat, quat_to_mat, rotvec_to_mat
from xhand_mjx.objects.decompose import pad_hulls
from xhand_mjx.objects.prepare import PreparedObject
from xhand_mjx.objects.sdf import build_sdf

from conftest import TABLE1


def made_object(name, mesh: trimesh.Trimesh) -> PreparedObject:
    mesh.apply_translation(-mesh.center_mass)
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    hull = np.asarray(mesh.convex_hull.vertices)
    return PreparedObject(name=name, source="test", vertices=v, faces=f,
                          hulls=pad_hulls([hull], 1, max(len(hull), 8), np.zeros(3)),
                          sdf=build_sdf(v, f, 24, 0.02), volume=float(mesh.volume), mass=0.1, friction=1.0,
                          fit={}, seconds=0.0)


@pytest.fixture(scope="module")
def objects():
    return [made_object("box", trimesh.creation.box((0.06, 0.04, 0.05))),
            made_object("cyl", trimesh.creation.cylinder(0.03, 0.08, sections=16))]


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
    print(f"\n{hand_name}: |palm - centre| {dist.min():.4f}..{dist.max():.4f} m, min facing {facing.min():.4f}, "
          f"min thumb-up {thumb_up.min():.3f}, raised {int((lift > 0).sum())} of 24 (max {lift.max() * 100:.1f} cm)")
    np.testing.assert_allclose(dist, poses.RADIUS, atol=2e-3)  # the weld holds the palm within 2 mm
    assert facing.min() > 0.999
    assert thumb_up.min() >= -1e-3  # thumb as high as facing allows (>= 0; 0 only at the pole)
    assert bool(np.all(info["clear"]))
    # a raised pose is raised straight up, and only as far as the first clear height
    assert np.all(lift <= env.config.raise_max + 1e-6)
