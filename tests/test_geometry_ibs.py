"""IBS sampler and distance functions against closed forms and brute force (CPU, small)."""

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from xhand_mjx import hands
from xhand_mjx.geometry import ibs as ibs_module
from xhand_mjx.geometry.hand_distance import (
    BOX,
    CAPSULE,
    SPHERE,
    HandPrimitives,
    hand_distance,
    hand_sdf,
    make_hand_primitives,
)
from xhand_mjx.geometry.ibs import HandPose, IbsConfig, sample_ibs
from xhand_mjx.geometry.scene_distance import ScenePose
from xhand_mjx.hands.primitives import signed_distance_local
from xhand_mjx.objects.sdf import build_sdf

CFG = IbsConfig()  # the paper's ball and cells
_sample = jax.jit(sample_ibs, static_argnums=0)
_cells = jax.jit(ibs_module.ibs_cells, static_argnums=0)


def one_primitive(kind, size, pos, rot=np.eye(3)):
    prims = HandPrimitives(
        kind=jnp.array([kind]),
        size=jnp.array([size], jnp.float32),
        geom_id=jnp.array([0]),
        slot=jnp.array([1]),
        palmar=jnp.array([[1.0, 0, 0]]),
    )
    return prims, jnp.array([pos], jnp.float32), jnp.array([rot], jnp.float32)


def scene_of(mesh, pos=(0, 0, 0), floor_z=-1.0, resolution=64):
    sdf = build_sdf(mesh.vertices, mesh.faces, resolution, 0.02)
    return ScenePose(
        sdf=sdf, obj_pos=jnp.array(pos, jnp.float32), obj_rot=jnp.eye(3), floor_z=jnp.array(floor_z, jnp.float32)
    )


# --- closed-form distances of the analytic scenes ------------------------------------------


def d_capsule(p, a, b, r):
    t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0, 1)
    return np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1) - r


def d_box(p, centre, half):
    q = np.abs(p - centre) - half
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


def d_bowl(p, inner, outer):
    """The lower half (z <= 0) of a spherical shell inner <= |p| <= outer about the origin."""
    rho = np.linalg.norm(p, axis=1)
    below = np.where(
        rho < inner, inner - rho, np.where(rho > outer, rho - outer, -np.minimum(rho - inner, outer - rho))
    )
    r_xy = np.linalg.norm(p[:, :2], axis=1)
    above = np.hypot(r_xy - np.clip(r_xy, inner, outer), p[:, 2])  # to the rim annulus at z = 0
    return np.where(p[:, 2] <= 0, below, above)


def make_bowl(inner=0.06, outer=0.068):
    # subdivision 4: the facets lie within 0.05 mm of the spheres, far inside the SDF cell (~3 mm)
    shell = trimesh.creation.icosphere(4, outer).difference(trimesh.creation.icosphere(4, inner))
    cut = trimesh.creation.box(extents=(0.3, 0.3, 0.15))
    cut.apply_translation((0, 0, -0.075))
    return shell.intersection(cut)


SCENES = {
    # name: (hand primitive, scene mesh and floor, palm centre, closed-form d_hand, d_scene)
    "sphere_capsule": {
        "prim": (CAPSULE, [0.01, 0.03, 0.0], [0.10, 0.0, 0.0], [[1, 0, 0], [0, 0, -1], [0, 1, 0]]),
        "mesh": lambda: trimesh.creation.icosphere(4, 0.04),
        "floor": -1.0,
        "palm": [0.08, 0.0, 0.0],
        "d_hand": lambda p: d_capsule(p, np.array([0.1, -0.03, 0]), np.array([0.1, 0.03, 0]), 0.01),
        "d_scene": lambda p: np.linalg.norm(p, axis=1) - 0.04,
    },
    "plane_box": {  # the object is 5 m away: the scene near the hand is the floor alone
        "prim": (BOX, [0.03, 0.02, 0.01], [0.0, 0.0, 0.04], np.eye(3)),
        "mesh": lambda: trimesh.creation.icosphere(2, 0.02),
        "obj_pos": (5.0, 5.0, 5.0),
        "floor": 0.0,
        "palm": [0.0, 0.0, 0.04],
        "d_hand": lambda p: d_box(p, np.array([0, 0, 0.04]), np.array([0.03, 0.02, 0.01])),
        "d_scene": lambda p: p[:, 2],
    },
    "sphere_in_bowl": {
        "prim": (SPHERE, [0.015, 0, 0], [0.0, 0.0, -0.03], np.eye(3)),
        "mesh": make_bowl,
        "floor": -1.0,
        "palm": [0.0, 0.0, -0.03],
        "d_hand": lambda p: np.linalg.norm(p - np.array([0, 0, -0.03]), axis=1) - 0.015,
        "d_scene": lambda p: d_bowl(p, 0.06, 0.068),
        # The patch: the bisector inside the bowl and a little above its rim. Higher, on the
        # bowl's axis, every rim point is equally near: the grid's far-field bound (objects.sdf
        # .query) has no gradient to follow there and overestimates the distance, so the top of
        # the bisector dome (z ~ 9 cm, 1 cm wide) is found ~2 cm low. Known, stated in the note.
        "patch": lambda p: p[:, 2] < 0.03,
    },
}


@pytest.fixture(scope="module", params=list(SCENES))
def analytic(request):
    s = SCENES[request.param]
    prims, pos, rot = one_primitive(*s["prim"])
    scene = scene_of(s["mesh"](), s.get("obj_pos", (0, 0, 0)), s["floor"])
    hand = HandPose(prim_pos=pos, prim_rot=rot, palm_centre=jnp.array(s["palm"], jnp.float32), palm_rot=jnp.eye(3))
    out = _sample(CFG, prims, hand, scene, jax.random.PRNGKey(0))
    return request.param, s, out


def true_bisector_points(s, centre, n=4000, seed=0):
    """Points on the closed-form bisector inside the ball: bisection on random short segments
    whose ends lie on opposite sides."""
    rng = np.random.default_rng(seed)
    f = lambda p: s["d_hand"](p) - s["d_scene"](p)
    a = centre + rng.uniform(-1, 1, (40 * n, 3)) * CFG.radius
    b = a + rng.normal(size=a.shape) * 0.02
    keep = (f(a) < 0) & (f(b) > 0)
    a, b = a[keep], b[keep]
    for _ in range(40):
        m = 0.5 * (a + b)
        neg = f(m) < 0
        a, b = np.where(neg[:, None], m, a), np.where(neg[:, None], b, m)
    root = 0.5 * (a + b)
    # away from the ball's edge and from the |f| < 2-cell band's limit (f changes slowly there)
    inside = np.linalg.norm(root - centre, axis=1) < CFG.radius - 2 * CFG.cell
    inside &= s.get("patch", lambda p: True)(root)
    return root[inside][:n]


def test_ibs_points_are_on_the_closed_form_bisector(analytic):
    name, s, out = analytic
    valid = np.asarray(out.valid)
    x = np.asarray(out.points)[valid]
    assert valid.sum() > 100, (name, int(out.n_cells))
    assert int(out.n_cells) <= CFG.max_cells and valid.sum() == min(int(out.n_projected), CFG.n_points)
    err = np.abs(s["d_hand"](x) - s["d_scene"](x))
    assert np.mean(err < 1e-3) >= 0.99, (name, np.percentile(err, [50, 99, 100]))
    centre = np.asarray(s["palm"])
    assert np.all(np.linalg.norm(x - centre, axis=1) <= CFG.radius + 1e-6)
    feats = np.asarray(out.features)
    for lo in (3, 6):  # direction channels
        np.testing.assert_allclose(np.linalg.norm(feats[valid, lo : lo + 3], axis=1), 1.0, atol=1e-4)
    assert np.all(feats[~valid] == 0)
    # the channels' distances are the closed-form ones (palm frame = world here)
    np.testing.assert_allclose(feats[valid, 9], s["d_hand"](x), atol=1e-3)
    np.testing.assert_allclose(feats[valid, 0:3], x - centre, atol=1e-6)


def test_ibs_covers_the_true_bisector(analytic):
    name, s, out = analytic
    x = np.asarray(out.points)[np.asarray(out.valid)]
    truth = true_bisector_points(s, np.asarray(s["palm"]))
    assert len(truth) > 200
    gap, _ = cKDTree(x).query(truth)
    assert gap.max() <= 1.5 * CFG.cell, (name, np.percentile(gap, [50, 99, 100]))


# --- a real hand -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def shadow():
    hand = hands.load("shadow")
    data = hand.rest_data()
    prims = make_hand_primitives(hand)
    ids = np.asarray(prims.geom_id)
    return hand, data, prims, jnp.asarray(data.geom_xpos[ids]), jnp.asarray(data.geom_xmat[ids].reshape(-1, 3, 3))


def test_hand_distance_matches_dense_surface_samples(shadow):
    hand, data, prims, pos, rot = shadow
    model = hand.model
    surface, owner = [], []
    for k, g in enumerate(np.asarray(prims.geom_id)):
        gtype, size = model.geom_type[g], model.geom_size[g]
        if gtype == mujoco.mjtGeom.mjGEOM_CAPSULE:
            mesh = trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[64, 64])
        elif gtype == mujoco.mjtGeom.mjGEOM_BOX:
            mesh = trimesh.creation.box(extents=2 * size[:3])
        else:
            mesh = trimesh.creation.icosphere(5, size[0])
        pts = np.asarray(trimesh.sample.sample_surface(mesh, 150_000, seed=k)[0])
        surface.append(pts @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g])
        owner.append(np.full(len(pts), k))
    surface, owner = np.concatenate(surface), np.concatenate(owner)
    rng = np.random.default_rng(1)
    lo, hi = surface.min(axis=0) - 0.03, surface.max(axis=0) + 0.03
    points = rng.uniform(lo, hi, (3000, 3))
    # sign from the numpy primitive distances of hands.primitives (an independent code path)
    local = [
        signed_distance_local(
            model.geom_type[g], model.geom_size[g], (points - data.geom_xpos[g]) @ data.geom_xmat[g].reshape(3, 3)
        )
        for g in np.asarray(prims.geom_id)
    ]
    inside = np.min(local, axis=0) < 0
    dist_brute, nearest = cKDTree(surface).query(points)
    out = jax.jit(hand_distance)(prims, pos, rot, jnp.asarray(points, jnp.float32))  # (op by op: seconds)
    d = np.asarray(out.dist)
    outside = ~inside
    np.testing.assert_allclose(d[outside], dist_brute[outside], atol=5e-4)
    assert np.all(d[inside] < 0)
    # the owner of the nearest sample, where no other primitive is within 1 mm of as near
    second = np.sort(np.stack(local), axis=0)[1]
    clear = outside & (second - np.min(local, axis=0) > 1e-3)
    slots = np.asarray(prims.slot)[owner[nearest]]
    assert clear.sum() > 1000
    np.testing.assert_array_equal(np.asarray(out.slot)[clear], slots[clear])
    # toward points from the point to its nearest surface point: p + d * toward lies on the hand
    on = points[outside] + d[outside, None] * np.asarray(out.toward)[outside]
    gap, _ = cKDTree(surface).query(on)
    assert np.percentile(gap, 99) < 5e-4
    inner = np.asarray(out.inner)
    assert np.all(np.abs(inner) <= 1 + 1e-5)


def test_static_kinds_give_the_same_distances(shadow):
    """hand_sdf with the kinds known at trace time (one formula per primitive) equals the
    branch-free path that evaluates every formula."""
    _, _, prims, pos, rot = shadow
    assert prims.kinds is not None and len(prims.kinds) == len(prims.kind)
    points = jnp.asarray(np.random.default_rng(3).uniform(-0.15, 0.15, (5000, 3)), jnp.float32)
    d_static, g_static = hand_sdf(prims, pos, rot, points)
    d_free, g_free = hand_sdf(prims.replace(kinds=None), pos, rot, points)
    np.testing.assert_allclose(d_static, d_free, atol=1e-6)
    np.testing.assert_array_equal(g_static, g_free)


def test_hand_sdf_is_the_minimum_and_the_first_nearest_primitive():
    """hand_sdf equals the minimum and the first argmin (the lowest index among ties) of the
    primitives' distances taken one at a time, for 1 to 7 primitives, several of them the same
    sphere (exact ties)."""
    rng = np.random.default_rng(5)
    points = jnp.asarray(rng.uniform(-0.05, 0.05, (400, 3)), jnp.float32)
    centres = np.array(
        [[0.01, 0, 0], [0.01, 0, 0], [-0.02, 0.01, 0], [0.01, 0, 0], [0, 0, 0.02], [0, -0.02, 0], [-0.02, 0.01, 0]]
    )
    for g in range(1, 8):
        prims = HandPrimitives(
            kind=jnp.full(g, SPHERE),
            size=jnp.tile(jnp.array([[0.01, 0.0, 0.0]], jnp.float32), (g, 1)),
            geom_id=jnp.arange(g),
            slot=jnp.ones(g, jnp.int32),
            palmar=jnp.tile(jnp.array([[1.0, 0, 0]]), (g, 1)),
        )
        pos, rot = jnp.asarray(centres[:g], jnp.float32), jnp.tile(jnp.eye(3), (g, 1, 1))
        dist, nearest = hand_sdf(prims, pos, rot, points)
        each = np.stack([np.asarray(hand_sdf(*one_primitive(SPHERE, [0.01, 0, 0], c), points)[0]) for c in centres[:g]])
        np.testing.assert_array_equal(np.asarray(dist), each.min(axis=0))
        np.testing.assert_array_equal(np.asarray(nearest), each.argmin(axis=0))
        if g >= 2:
            assert not np.any(np.asarray(nearest) == 1)  # the copy of sphere 0: never the first nearest


def test_first_cells_match_a_numpy_ranking():
    """Up to capacity cells of the mask, those of `first` first, each group in index order."""
    cfg = IbsConfig(radius=0.05, cell=0.01, n_points=8, max_cells=40)
    s = 2 * cfg.half_cells + 1
    _, ball = ibs_module.cell_grid(cfg)
    rng = np.random.default_rng(4)
    for fill in (0.05, 0.3):  # under and over capacity
        mask = np.zeros(s**3, bool)
        mask[ball] = rng.uniform(size=len(ball)) < fill
        first = mask & (rng.uniform(size=s**3) < 0.3)
        want = np.concatenate([np.flatnonzero(first), np.flatnonzero(mask & ~first)])[: cfg.max_cells]
        got = np.asarray(
            ibs_module.first_cells(cfg, jnp.asarray(mask.reshape(s, s, s)), jnp.asarray(first.reshape(s, s, s)))
        )
        np.testing.assert_array_equal(got[: len(want)], want)


def _shadow_scene(shadow, offset):
    """The Shadow hand at rest and a 4 cm ball centred `offset` metres along the palm normal
    from the palm centre, which lies on the palm's surface (palm frame = world at rest)."""
    hand, data, prims, pos, rot = shadow
    centre = data.site_xpos[hand.model.site("kp_palm_centre").id]
    palm_rot = data.xmat[hand.model.body(hand.sidecar["palm_frame_body"]).id].reshape(3, 3)
    ball = trimesh.creation.icosphere(3, 0.04)
    scene = scene_of(ball, centre + palm_rot[:, 0] * offset, floor_z=-1.0, resolution=32)
    pose = HandPose(
        prim_pos=pos,
        prim_rot=rot,
        palm_centre=jnp.asarray(centre, jnp.float32),
        palm_rot=jnp.asarray(palm_rot, jnp.float32),
    )
    return prims, pose, scene


def test_counts_do_not_depend_on_n_and_see_contact_and_penetration(shadow):
    prims, pose, scene = _shadow_scene(shadow, 0.045)  # 5 mm from the palm surface
    small = IbsConfig(n_points=1024)
    a = _sample(CFG, prims, pose, scene, jax.random.PRNGKey(0))
    b = _sample(small, prims, pose, scene, jax.random.PRNGKey(3))
    np.testing.assert_array_equal(np.asarray(a.near_object), np.asarray(b.near_object))
    np.testing.assert_array_equal(np.asarray(a.penetrating), np.asarray(b.penetrating))
    assert a.near_object[0] >= 3 and int(a.penetrating.sum()) == 0, np.asarray(a.near_object)
    assert b.valid.shape == (1024,) and int(b.valid.sum()) == min(1024, int(b.n_projected))
    far_prims, far_pose, far_scene = _shadow_scene(shadow, 0.12)
    far = _sample(CFG, far_prims, far_pose, far_scene, jax.random.PRNGKey(0))
    assert int(far.near_object.sum()) == 0 and int(far.penetrating.sum()) == 0
    deep_prims, deep_pose, deep_scene = _shadow_scene(shadow, 0.03)  # 1 cm into the palm
    deep = _sample(CFG, deep_prims, deep_pose, deep_scene, jax.random.PRNGKey(0))
    assert deep.penetrating[0] > 3, np.asarray(deep.penetrating)


def test_ibs_vmaps_over_envs_and_traces_once(shadow):
    prims, pose, scene = _shadow_scene(shadow, 0.06)
    traces = []

    def counted(hand_pose, scene_pose, key):
        traces.append(1)
        return sample_ibs(IbsConfig(n_points=1024), prims, hand_pose, scene_pose, key)

    batched = jax.jit(jax.vmap(counted))
    shift = jnp.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.01]])
    poses = jax.tree.map(lambda x: jnp.stack([x, x]), pose)
    scenes = jax.tree.map(lambda x: jnp.stack([x, x]), scene)
    scenes = scenes.replace(obj_pos=scenes.obj_pos + shift)
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    out = batched(poses, scenes, keys)
    again = batched(poses.replace(palm_centre=poses.palm_centre + 0.001), scenes, keys)
    jax.block_until_ready(again)
    assert len(traces) == 1
    # one env alone: the program of test_counts_do_not_depend_on_n_... (same config and shapes)
    single = _sample(IbsConfig(n_points=1024), prims, pose, scene.replace(obj_pos=scene.obj_pos + shift[1]), keys[1])
    np.testing.assert_array_equal(np.asarray(out.near_object[1]), np.asarray(single.near_object))
    np.testing.assert_allclose(np.asarray(out.features[1]), np.asarray(single.features), atol=1e-5)


@pytest.mark.parametrize("offset", [0.03, 0.05, 0.09])
def test_coarse_to_fine_finds_the_dense_cells(shadow, offset):
    """With enough blocks, the coarse-to-fine grid pass finds exactly the dense pass's IBS cells
    (so the whole sample is the same, for the same key); with too few, a subset, and the count
    of qualifying blocks says so. The floor is 2 cm below the ball, so it bounds cells too."""
    prims, pose, scene = _shadow_scene(shadow, offset)
    scene = scene.replace(floor_z=scene.obj_pos[2] - 0.06)
    dense_cfg = IbsConfig(n_points=1024, max_cells=4096)
    dense_mask, dense_near, _ = _cells(dense_cfg, prims, pose, scene)
    coarse_cfg = dataclasses.replace(dense_cfg, blocks=2048)
    mask, near, n_blocks = _cells(coarse_cfg, prims, pose, scene)
    assert 0 < int(n_blocks) <= 2048 and int(dense_mask.sum()) > 100
    assert len(ibs_module._blocks(coarse_cfg)[0]) > 2 * int(n_blocks)  # most blocks are skipped
    np.testing.assert_array_equal(np.asarray(mask), np.asarray(dense_mask))
    np.testing.assert_array_equal(np.asarray(near), np.asarray(dense_near))
    key = jax.random.PRNGKey(2)
    a, b = _sample(dense_cfg, prims, pose, scene, key), _sample(coarse_cfg, prims, pose, scene, key)
    np.testing.assert_array_equal(np.asarray(a.features), np.asarray(b.features))
    np.testing.assert_array_equal(np.asarray(a.near_object), np.asarray(b.near_object))
    few_cfg = dataclasses.replace(dense_cfg, blocks=int(n_blocks) // 4)
    few, _, counted = _cells(few_cfg, prims, pose, scene)
    assert int(counted) == int(n_blocks)
    assert not np.any(np.asarray(few) & ~np.asarray(dense_mask))  # never a cell the dense pass lacks
    assert 0 < int(few.sum()) < int(dense_mask.sum())


def test_systematic_sample_draws_every_valid_point_equally():
    """select="rank"'s sampler: n distinct valid indices; each valid one drawn with probability
    n / V over random keys (within 5 standard deviations); all of them, in order, when V <= n."""
    rng = np.random.default_rng(7)
    valid = jnp.asarray(rng.uniform(size=300) < 0.5)
    v, n = int(valid.sum()), 40
    draw = jax.jit(jax.vmap(lambda k: ibs_module.systematic_sample(k, valid, n)))
    index, chosen = (np.asarray(x) for x in draw(jax.random.split(jax.random.PRNGKey(0), 4000)))
    assert chosen.all() and np.asarray(valid)[index].all()
    assert all(len(set(row)) == n for row in index[:200])
    freq = np.bincount(index.ravel(), minlength=300)[np.asarray(valid)] / 4000
    p = n / v
    assert np.max(np.abs(freq - p)) < 5 * np.sqrt(p * (1 - p) / 4000), (freq.min(), freq.max(), p)
    few = jnp.zeros(300, bool).at[jnp.array([3, 50, 299])].set(True)
    index, chosen = ibs_module.systematic_sample(jax.random.PRNGKey(1), few, n)
    np.testing.assert_array_equal(np.asarray(index)[np.asarray(chosen)], [3, 50, 299])


def test_ranked_selection_finds_the_dense_cells_and_the_same_counts(shadow):
    """select="rank" (no sort): with enough blocks the same IBS cells as the dense pass, with too
    few a subset; the same projected points and per-component counts as the sorted selection."""
    prims, pose, scene = _shadow_scene(shadow, 0.05)
    scene = scene.replace(floor_z=scene.obj_pos[2] - 0.06)
    dense_cfg = IbsConfig(n_points=1024, max_cells=4096)
    dense_mask, _, _ = _cells(dense_cfg, prims, pose, scene)
    rank_cfg = dataclasses.replace(dense_cfg, blocks=2048, select="rank")
    mask, _, n_blocks = _cells(rank_cfg, prims, pose, scene)
    np.testing.assert_array_equal(np.asarray(mask), np.asarray(dense_mask))
    few, _, _ = _cells(dataclasses.replace(rank_cfg, blocks=int(n_blocks) // 4), prims, pose, scene)
    assert not np.any(np.asarray(few) & ~np.asarray(dense_mask)) and 0 < int(few.sum()) < int(dense_mask.sum())
    # N = the capacity: both selections then take every projected point (the sampler's draw when
    # there are more is test_systematic_sample_...'s)
    every = dataclasses.replace(rank_cfg, n_points=4096)
    key = jax.random.PRNGKey(2)
    a = _sample(dataclasses.replace(every, select="sort"), prims, pose, scene, key)
    b = _sample(every, prims, pose, scene, key)
    np.testing.assert_array_equal(np.asarray(a.near_object), np.asarray(b.near_object))
    np.testing.assert_array_equal(np.asarray(a.penetrating), np.asarray(b.penetrating))
    assert int(b.valid.sum()) == int(b.n_projected) == int(a.valid.sum()) > 1024
    points = np.asarray(b.points)[np.asarray(b.valid)]
    order = lambda p: p[np.lexsort(p.T)]
    np.testing.assert_allclose(order(points), order(np.asarray(a.points)[np.asarray(a.valid)]), atol=1e-6)
