"""The IBS's Warp kernels (`IbsConfig.kernels="warp"`) against the JAX functions they replace.

Run on Warp's CPU device; skipped without warp-lang (CI installs none: the env's Warp physics
kernels compile for minutes cold, see tests/test_env_warp.py). These kernels compile in seconds.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

pytest.importorskip("warp")

from xhand_mjx import hands
from xhand_mjx.geometry import ibs as ibs_module
from xhand_mjx.geometry import ibs_warp
from xhand_mjx.geometry.hand_distance import hand_sdf, make_hand_primitives
from xhand_mjx.geometry.ibs import HandPose, IbsConfig, sample_ibs
from xhand_mjx.geometry.scene_distance import ScenePose, scene_sdf
from xhand_mjx.objects.sdf import build_sdf, grid_library, library_grid

CFG = IbsConfig(n_points=1024, max_cells=2048, blocks=1536)


@pytest.fixture(scope="module")
def setting():
    """The Shadow hand at rest, a library of two objects (a 4 cm ball and a 6 x 3 x 2 cm box: the
    second starts at a later row), and three envs: the hand moved a little, each env's object
    at its own pose (the box turned about two axes), the floor 6 cm below."""
    hand = hands.load("shadow")
    data = hand.rest_data()
    prims = make_hand_primitives(hand)
    ids = np.asarray(prims.geom_id)
    centre = data.site_xpos[hand.model.site("kp_palm_centre").id]
    palm_rot = data.xmat[hand.model.body(hand.sidecar["palm_frame_body"]).id].reshape(3, 3)
    ball = trimesh.creation.icosphere(3, 0.04)
    box = trimesh.creation.box(extents=(0.06, 0.03, 0.02))
    library = grid_library([build_sdf(m.vertices, m.faces, 32, 0.02) for m in (ball, box)])
    shift = np.array([[0.0, 0.0, 0.0], [0.0, 0.01, 0.005], [0.01, 0.0, -0.01]])
    obj = jnp.array([0, 1, 1])
    angle = np.array([0.0, 0.4, 1.1])
    c, s = np.cos(angle), np.sin(angle)
    rot_z = np.stack([np.stack([c, -s, 0 * c], -1), np.stack([s, c, 0 * c], -1), np.tile([0.0, 0.0, 1.0], (3, 1))], 1)
    rot_x = np.stack([np.tile([1.0, 0.0, 0.0], (3, 1)), np.stack([0 * c, c, -s], -1), np.stack([0 * c, s, c], -1)], 1)
    obj_pos = centre + palm_rot[:, 0] * np.array([0.05, 0.045, 0.03])[:, None]
    pose = HandPose(
        prim_pos=jnp.asarray(data.geom_xpos[ids][None] + shift[:, None], jnp.float32),
        prim_rot=jnp.broadcast_to(jnp.asarray(data.geom_xmat[ids].reshape(-1, 3, 3), jnp.float32), (3, len(ids), 3, 3)),
        palm_centre=jnp.asarray(centre + shift, jnp.float32),
        palm_rot=jnp.broadcast_to(jnp.asarray(palm_rot, jnp.float32), (3, 3, 3)),
    )
    floor = jnp.asarray(obj_pos[:, 2] - 0.06, jnp.float32)
    return prims, pose, library, obj, jnp.asarray(obj_pos, jnp.float32), jnp.asarray(rot_z @ rot_x, jnp.float32), floor


def _scene(library, obj, pos, rot, floor):
    return ScenePose(sdf=library_grid(library, obj), obj_pos=pos, obj_rot=rot, floor_z=floor)


def _batched(fn, setting):
    prims, pose, library, obj, pos, rot, floor = setting
    per_env = lambda hp, o, p, r, z, *rest: fn(prims, hp, _scene(library, o, p, r, z), *rest)
    return per_env, (pose, obj, pos, rot, floor)


def test_grid_pass_matches_the_jax_distances(setting):
    """f and d_scene at points inside both objects' grid boxes, near them and far outside (the
    bounds' branch), for every env's own object and pose; and the large value past the table."""
    rng = np.random.default_rng(0)
    table = rng.uniform(-0.16, 0.16, (3000, 3)).astype(np.float32)
    rows = jnp.asarray(np.concatenate([np.arange(3000), [3000, 5000]]), jnp.int32)

    def kernel(prims, hand, scene):
        return ibs_warp.grid_pass(table, prims, hand, scene, rows)

    def reference(prims, hand, scene):
        world = hand.palm_centre + jnp.asarray(table) @ hand.palm_rot.T
        d_scene = scene_sdf(scene, world)
        return hand_sdf(prims, hand.prim_pos, hand.prim_rot, world)[0] - d_scene, d_scene

    fn, args = _batched(kernel, setting)
    f, d_scene = jax.jit(jax.vmap(fn))(*args)
    fn, args = _batched(reference, setting)
    f_ref, d_ref = jax.jit(jax.vmap(fn))(*args)
    np.testing.assert_allclose(np.asarray(f[:, :3000]), np.asarray(f_ref), atol=2e-6)
    np.testing.assert_allclose(np.asarray(d_scene[:, :3000]), np.asarray(d_ref), atol=2e-6)
    assert np.all(np.asarray(f[:, 3000:]) > 1e29)
    near = np.abs(np.asarray(d_ref)) < 0.02
    assert near.sum() > 100 and (~near).sum() > 1000  # both sides of the grid box were seen


def test_projection_matches_the_jax_newton_steps(setting):
    """The projected points and every field the sample reads, at the cells the JAX pass picks."""

    def both(prims, hand, scene):
        mask, near, _ = ibs_module.ibs_cells(CFG, prims, hand, scene)
        idx = ibs_module.first_cells(CFG, mask, near)
        jax_out = ibs_module.project(CFG, prims, hand, scene, idx)
        warp_out = ibs_module.project(dataclasses.replace(CFG, kernels="warp"), prims, hand, scene, idx)
        return jnp.sum(mask), jax_out, warp_out

    fn, args = _batched(both, setting)
    n_cells, (x, h, sc), (xw, hw, scw) = jax.jit(jax.vmap(fn))(*args)
    assert np.all(np.asarray(n_cells) > 500)
    np.testing.assert_allclose(np.asarray(xw), np.asarray(x), atol=2e-6)
    for field in ("dist", "toward", "normal", "inner"):
        np.testing.assert_allclose(np.asarray(getattr(hw, field)), np.asarray(getattr(h, field)), atol=2e-5)
    np.testing.assert_array_equal(np.asarray(hw.slot), np.asarray(h.slot))
    for field in ("dist", "toward", "normal"):
        np.testing.assert_allclose(np.asarray(getattr(scw, field)), np.asarray(getattr(sc, field)), atol=2e-5)
    np.testing.assert_array_equal(np.asarray(scw.is_object), np.asarray(sc.is_object))
    assert 0 < int(np.sum(sc.is_object)) < sc.is_object.size  # the object and the floor both nearest


@pytest.mark.parametrize("blocks", [0, 1536])
def test_the_sample_is_the_jax_sample(setting, blocks):
    """The whole IBS (coarse to fine and dense): the same cells, counts and points."""
    cfg = dataclasses.replace(CFG, blocks=blocks)
    out = {}
    for kernels in ("jax", "warp"):
        c = dataclasses.replace(cfg, kernels=kernels)
        fn, args = _batched(lambda prims, hand, scene, key, c=c: sample_ibs(c, prims, hand, scene, key), setting)
        out[kernels] = jax.jit(jax.vmap(fn))(*args, jax.random.split(jax.random.PRNGKey(0), 3))
    a, b = out["jax"], out["warp"]
    for name in ("n_cells", "n_projected", "n_blocks", "near_object", "penetrating", "valid", "slot"):
        np.testing.assert_array_equal(np.asarray(getattr(b, name)), np.asarray(getattr(a, name)), err_msg=name)
    np.testing.assert_allclose(np.asarray(b.features), np.asarray(a.features), atol=2e-5)
    assert int(np.sum(a.near_object)) > 0 and int(np.sum(a.penetrating)) > 0  # contact and penetration seen


def test_a_grid_per_env_is_refused_with_a_clear_error(setting):
    prims, pose, library, _obj, pos, _rot, floor = setting
    stacked = jax.tree.map(lambda x: jnp.stack([x] * 3), library_grid(library, 0))
    cfg = dataclasses.replace(CFG, kernels="warp")
    fn = jax.vmap(lambda hp, sdf, p, key: sample_ibs(cfg, prims, hp, ScenePose(sdf, p, jnp.eye(3), floor[0]), key))
    with pytest.raises(ValueError, match="SDF values differs per env"):
        fn(pose, stacked, pos, jax.random.split(jax.random.PRNGKey(0), 3))
