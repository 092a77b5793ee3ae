"""Generalized Q1 (geometry.q1) against a scipy convex-hull reference, on CPU.

The reference is independent of the JAX code: the 6-D convex hull (qhull) of the apex 0 and the
rims of 32-edge friction cones, with the same decimetre conversion and centring; its Q1 is the
smallest facet distance from the origin. A 32-edge cone lies inside the round cone, so the
reference is a lower bound of the true Q1. It is NOT within a factor cos(pi/32) of it: that
factor scales the friction term mu w_par, but a support value w_perp + mu w_par near the minimum
is a small difference of larger terms, so its relative change is amplified. Measured: up to
2.4% below (the same grasp: 0.1% at 64 edges, 0.04% at 128). Hence the two-sided 3% check
against 32 edges, a 0.5% check of the worst grasp against 64 edges, and a bracket: exact must
not exceed the Q1 of the circumscribed 32-edge cones (an upper bound of the true Q1).
"""

import collections
import functools
import time
from concurrent.futures import ThreadPoolExecutor

import jax
import numpy as np
import pytest
from conftest import OPTIMIZED
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from xhand_mjx.geometry import q1 as q1_mod

MU, ALPHA_PER_DM, TORQUE_WEIGHT = 0.7, 6.0, 1e-3  # the spec's constants, restated on purpose
CONE_EDGES = 32
K_PAD = 10  # contact slots per grasp; 6-8 are valid, the rest padding
# each reference hull takes about 1.4 s on a CPU core, so the sample is kept small
N_ENCLOSING, N_OUTSIDE, BATCH = 24, 8, 36  # then one empty grasp, one of a single contact, and
# two repeats

TRACES = collections.Counter()


def _batched_q1(points, dist, normals, valid, mode):
    TRACES[mode] += 1  # runs only while tracing
    return jax.vmap(functools.partial(q1_mod.q1, mode=mode))(points, dist, normals, valid)


batched_q1 = jax.jit(_batched_q1, static_argnames="mode")


# --- reference ------------------------------------------------------------------------------


def tangent_frames(normals):
    """Two unit tangents (K, 3) each, orthogonal to the unit normals (K, 3)."""
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(normals, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, np.cross(normals, t1)


def reference_q1(points_m, dist_m, normals, tangents=None, edges=CONE_EDGES, outer=False):
    """Q1 of the valid contacts (K, ...) from a convex hull of polyhedral cones (float64).

    outer=False: the cone's edges lie on the round cone (inscribed: a lower bound of Q1).
    outer=True: its faces touch the round cone (circumscribed, edge radius mu / cos(pi/edges)):
    it contains the round cone, so its Q1 is an upper bound of the true Q1.
    """
    points = points_m * 10.0  # dm, as the module
    points = points - points.mean(axis=0)
    dist = dist_m * 10.0
    normals = normals / np.linalg.norm(normals, axis=1, keepdims=True)
    t1, t2 = tangent_frames(normals) if tangents is None else tangents
    angle = 2.0 * np.pi * np.arange(edges) / edges
    radius = MU / np.cos(np.pi / edges) if outer else MU
    rim = normals[:, None] + radius * (
        np.cos(angle)[None, :, None] * t1[:, None] + np.sin(angle)[None, :, None] * t2[:, None]
    )
    rim *= np.exp(-ALPHA_PER_DM * np.abs(dist))[:, None, None]
    wrenches = np.concatenate([rim, np.cross(points[:, None], rim)], axis=-1).reshape(-1, 6)
    # The hull is taken of the unscaled wrenches G f (forces and torques of similar size; qhull
    # copes badly with coordinates 1e-3 apart) and its facets are mapped by the metric M: the
    # facet a.x + b = 0 becomes (M^-1 a).y + b = 0, at distance -b / |M^-1 a| from the origin.
    # "QJ" (joggled input, ~1e-11 relative) is 2x faster than merging facets and as accurate.
    hull = ConvexHull(np.vstack([np.zeros((1, 6)), wrenches]), qhull_options="QJ")
    facet_normal, offset = hull.equations[:, :6], hull.equations[:, 6]
    metric_inv = np.array([1.0, 1.0, 1.0] + [1.0 / TORQUE_WEIGHT] * 3)
    distance = -offset / np.linalg.norm(facet_normal * metric_inv, axis=1)
    return max(0.0, float(distance.min()))  # the origin on the boundary: min ~ 0


# --- random grasps --------------------------------------------------------------------------


def random_grasp(rng, shape):
    """(points (k, 3), dist (k,), normals (k, 3)) in metres, object frame, 6 <= k <= 8.

    (Few contacts keep the hulls cheap: ~0.3 s each at 6-8 contacts, ~1 s at 12.)
    """
    k = int(rng.integers(6, 9))
    if shape == "sphere":
        normals = rng.normal(size=(k, 3))
        normals /= np.linalg.norm(normals, axis=1, keepdims=True)
        surface = rng.uniform(0.02, 0.05) * normals
    elif shape == "box":
        half = rng.uniform(0.01, 0.05, size=3)
        face = rng.integers(0, 6, size=k)
        axis, sign = face % 3, np.where(face < 3, 1.0, -1.0)
        surface = rng.uniform(-1.0, 1.0, size=(k, 3)) * half
        surface[np.arange(k), axis] = sign * half[axis]
        normals = np.zeros((k, 3))
        normals[np.arange(k), axis] = sign
    else:  # "cap": normals within 20 deg of +z, so every cone force has f.z > 0
        polar, azimuth = rng.uniform(0.0, np.radians(20.0), k), rng.uniform(0.0, 2 * np.pi, k)
        normals = np.stack([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)], axis=1)
        surface = rng.uniform(0.02, 0.05) * normals
    dist = rng.uniform(-0.003, 0.003, size=k)
    points = surface + dist[:, None] * normals + rng.uniform(-0.1, 0.1, size=3)  # off-centre
    return points, dist, normals


def pad(grasps):
    """Stack (points, dist, normals) triples into (B, K_PAD, ...) float32 arrays and a mask."""
    b = len(grasps)
    points, dist = np.zeros((b, K_PAD, 3), np.float32), np.zeros((b, K_PAD), np.float32)
    normals, valid = np.zeros((b, K_PAD, 3), np.float32), np.zeros((b, K_PAD), bool)
    normals[..., 2] = 1.0
    for j, grasp in enumerate(grasps):
        if grasp is not None:  # None: a grasp with no valid contact
            p, d, n = grasp
            points[j, : len(d)], dist[j, : len(d)], normals[j, : len(d)] = p, d, n
            valid[j, : len(d)] = True
    return points, dist, normals, valid


def rigid_motion(points, normals, valid, rotations, shifts):
    """Rotate each grasp about the centroid of its valid contacts, then translate it."""
    count = np.maximum(valid.sum(1), 1)[:, None, None]
    centre = (points * valid[..., None]).sum(1, keepdims=True) / count
    moved = np.einsum("bij,bkj->bki", rotations, points - centre) + centre + shifts[:, None]
    return moved.astype(np.float32), np.einsum("bij,bkj->bki", rotations, normals).astype(np.float32)


@pytest.fixture(scope="module")
def grasps():
    """BATCH padded grasps: N_ENCLOSING enclosing the origin (reference > 1e-6), N_OUTSIDE not, 4 others."""
    rng = np.random.default_rng(20240611)
    start = time.perf_counter()
    enclosing, reference, hulls = [], [], 0
    with ThreadPoolExecutor(2) as pool:  # qhull releases the GIL
        while len(enclosing) < N_ENCLOSING:
            candidates = [random_grasp(rng, ("box", "sphere")[j % 2]) for j in range(N_ENCLOSING - len(enclosing))]
            for grasp, ref in zip(candidates, pool.map(lambda g: reference_q1(*g), candidates)):
                if ref > 1e-6:  # clearly enclosing (Q1 here ~1e-5 to 3e-4); ~0 is ill-posed
                    enclosing.append(grasp)
                    reference.append(ref)
            hulls += len(candidates)
        outside = [random_grasp(rng, "cap") for _ in range(N_OUTSIDE)]
        reference += list(pool.map(lambda g: reference_q1(*g), outside))
    print(
        f"\nreference hulls: {hulls + N_OUTSIDE} in {time.perf_counter() - start:.1f} s "
        f"({hulls - N_ENCLOSING} rejected)"
    )
    single = random_grasp(rng, "sphere")
    every = enclosing + outside + [None, tuple(a[:1] for a in single)]  # None: no contact
    reference += [0.0, 0.0]
    every += every[: BATCH - len(every)]
    reference += reference[: BATCH - len(reference)]
    return {"arrays": pad(every), "raw": every, "reference": np.array(reference)}


@pytest.fixture(scope="module")
def exact(grasps):
    return np.asarray(batched_q1(*grasps["arrays"], mode="exact"))


@pytest.fixture(scope="module")
def fast(grasps):
    return np.asarray(batched_q1(*grasps["arrays"], mode="fast"))


ENCLOSING = slice(0, N_ENCLOSING)
OUTSIDE = slice(N_ENCLOSING, N_ENCLOSING + N_OUTSIDE)
EMPTY, SINGLE = N_ENCLOSING + N_OUTSIDE, N_ENCLOSING + N_OUTSIDE + 1


# --- tests ----------------------------------------------------------------------------------


def test_fast_directions_are_the_cube_surface_grid():
    dirs = q1_mod.fast_directions()
    assert dirs.shape == (4**6 - 2**6, 6) == (4032, 6)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0, atol=1e-12)
    cube = dirs / np.max(np.abs(dirs), axis=1, keepdims=True)  # back onto the cube surface
    np.testing.assert_allclose(np.abs(cube) * 3.0, np.round(np.abs(cube) * 3.0), atol=1e-9)
    assert set(np.round(np.abs(cube) * 3.0).ravel()) == {1.0, 3.0}  # |coords| in {1/3, 1}
    assert len(np.unique(np.round(dirs, 9), axis=0)) == len(dirs)


def test_exact_matches_hull_reference(grasps, exact):
    ref = grasps["reference"][ENCLOSING]
    rel = exact[ENCLOSING] / ref - 1.0
    worst = int(np.argmax(rel))
    ref_fine = reference_q1(*grasps["raw"][worst], edges=2 * CONE_EDGES)
    rel_fine = exact[worst] / ref_fine - 1.0
    print(
        f"\nexact vs 32-edge reference, relative: max {rel.max():+.4%}, "
        f"mean {rel.mean():+.4%}, min {rel.min():+.4%}; worst grasp vs 64 edges "
        f"{rel_fine:+.4%}"
    )
    # exact is H at a unit direction, so >= the round-cone Q1 >= the polyhedral reference.
    assert np.all(rel >= -1e-4)
    assert np.all(rel <= 0.03)  # the 32-edge reference's own gap (module docstring)
    assert abs(rel_fine) <= 0.005


def test_exact_with_polyhedral_cones_matches_the_hull_within_2pct(grasps):
    """The acceptance check proper: `exact` over the same 32-edge inscribed cones as the scipy
    hull (q1(cone_edges=32)) matches the hull's Q1 within 2% on the enclosing grasps, and is
    0 on those that do not enclose the origin."""
    arrays = [a[: N_ENCLOSING + N_OUTSIDE] for a in grasps["arrays"]]
    fn = jax.jit(
        jax.vmap(functools.partial(q1_mod.q1, mode="exact", cone_edges=CONE_EDGES)), compiler_options=OPTIMIZED
    )
    got = np.asarray(fn(*arrays))
    ref = grasps["reference"][ENCLOSING]
    rel = got[ENCLOSING] / ref - 1.0
    print(
        f"\nexact over 32-edge cones vs the 32-edge hull: max |rel| {np.max(np.abs(rel)):.4%}, mean {rel.mean():+.4%}"
    )
    assert np.all(np.abs(rel) <= 0.02)
    np.testing.assert_allclose(got[OUTSIDE], 0.0, atol=1e-9)


def test_exact_is_bracketed_by_inner_and_outer_cones(grasps, exact):
    """The round-cone Q1 lies between the inscribed and the circumscribed 32-edge hulls' Q1;
    exact (H at one direction, so >= the true Q1) must not exceed the outer bound: a search
    that stopped short of the minimum would."""
    raw = grasps["raw"][ENCLOSING]
    with ThreadPoolExecutor(2) as pool:
        outer = np.array(list(pool.map(lambda g: reference_q1(*g, outer=True), raw)))
    inner = grasps["reference"][ENCLOSING]
    within_2pct = np.mean(np.abs(exact[ENCLOSING] / inner - 1.0) <= 0.02)
    print(
        f"\nouter/inner 32-edge gap: max {np.max(outer / inner - 1):+.3%}; exact within 2% "
        f"of the inner hull on {within_2pct:.0%} of the grasps"
    )
    assert np.all(outer >= inner * (1 - 1e-9))
    assert np.all(exact[ENCLOSING] <= outer * (1 + 1e-4))


def test_not_enclosing_is_zero(grasps, exact, fast):
    assert np.all(grasps["reference"][OUTSIDE] <= 1e-9)
    assert np.all(np.abs(exact[OUTSIDE]) <= 1e-9)
    assert np.all(np.abs(fast[OUTSIDE]) <= 1e-9)


def test_no_or_one_contact_is_zero(exact, fast):
    assert exact[EMPTY] == 0.0 and fast[EMPTY] == 0.0
    assert exact[SINGLE] == 0.0 and fast[SINGLE] == 0.0


def test_fast_bounds_exact(exact, fast):
    assert np.all(fast >= exact - 1e-7)
    ratio = fast[ENCLOSING] / exact[ENCLOSING]
    print(f"\nfast / exact on enclosing grasps: mean {ratio.mean():.0f}, min {ratio.min():.0f}, max {ratio.max():.0f}")
    assert np.all(ratio >= 1.0 - 1e-6)


def test_masked_contacts_are_ignored(grasps, exact, fast):
    points, dist, normals, valid = (a.copy() for a in grasps["arrays"])
    rng = np.random.default_rng(7)
    padding = ~valid
    points[padding] = rng.uniform(-1e3, 1e3, size=(padding.sum(), 3))
    dist[padding] = rng.uniform(-1e3, 1e3, size=padding.sum())
    normals[padding] = rng.uniform(-1e3, 1e3, size=(padding.sum(), 3))
    rows, slots = np.nonzero(padding)
    normals[rows[::3], slots[::3]] = 0.0  # zero "normals" too
    np.testing.assert_allclose(batched_q1(points, dist, normals, valid, mode="exact"), exact, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(batched_q1(points, dist, normals, valid, mode="fast"), fast, rtol=1e-6, atol=1e-12)


def test_support_is_invariant_under_rigid_motion(grasps):
    """H(blockdiag(R, R) s) of the moved grasp equals H(s): M weights the three force and the
    three torque axes alike, so it commutes with rotating both; centring removes translation."""
    points, dist, normals, valid = (a[:4] for a in grasps["arrays"])
    s = np.random.default_rng(4).normal(size=(4, 200, 6)).astype(np.float32)

    def h(s, points, dist, normals, valid):
        return q1_mod.wrench_support(s, q1_mod.prepare_contacts(points, dist, normals, valid))

    before = np.asarray(jax.vmap(h)(s, points, dist, normals, valid))
    assert np.all(before > 0)
    identity = np.broadcast_to(np.eye(3), (4, 3, 3))
    for rotations in (identity, Rotation.random(4, random_state=3).as_matrix()):
        moved, turned = rigid_motion(points, normals, valid, rotations, np.full((4, 3), 0.37))
        s_moved = np.concatenate(
            [np.einsum("bij,bdj->bdi", rotations, s[..., :3]), np.einsum("bij,bdj->bdi", rotations, s[..., 3:])],
            axis=-1,
        )
        after = jax.vmap(h)(s_moved.astype(np.float32), moved, dist, turned, valid)
        np.testing.assert_allclose(after, before, rtol=1e-5)


def test_reference_is_invariant_under_rigid_motion(grasps):
    """The same identity on the hull reference (tangents rotated with the normals)."""
    for points, dist, normals in grasps["raw"][:2]:
        rotation = Rotation.random(random_state=5).as_matrix()
        centre = points.mean(axis=0)
        moved = (points - centre) @ rotation.T + centre + 0.25
        tangents = tuple(t @ rotation.T for t in tangent_frames(normals))
        before = reference_q1(points, dist, normals)
        after = reference_q1(moved, dist, normals @ rotation.T, tangents)
        assert before > 0
        assert after == pytest.approx(before, rel=1e-5)


def test_q1_is_invariant_under_rigid_motion(grasps, exact):
    """Rotate each grasp about its centroid and translate it. Exact is a search from grid
    directions that do not rotate with the grasp, so it is invariant only as far as it finds
    the same minimum: to float32 rounding when it does (nearly always)."""
    points, dist, normals, valid = grasps["arrays"]
    rotations = Rotation.random(BATCH, random_state=8).as_matrix()
    shifts = np.random.default_rng(6).uniform(-0.2, 0.2, size=(BATCH, 3))
    moved, turned = rigid_motion(points, normals, valid, rotations, shifts)
    after = np.asarray(batched_q1(moved, dist, turned, valid, mode="exact"))
    rel = np.abs(after[ENCLOSING] / exact[ENCLOSING] - 1.0)
    print(f"\nrigid motion: exact relative change max {rel.max():.2e}, median {np.median(rel):.2e}")
    assert np.median(rel) <= 1e-5
    assert np.all(rel <= 1e-3)
    assert np.all(np.abs(after[N_ENCLOSING : SINGLE + 1]) <= 1e-9)  # outside, empty, single


def test_jit_does_not_retrace(grasps, exact):
    """A second call with other values of the same shapes reuses the trace (the fixture made
    the first call; other tests may have made more)."""
    points, dist, normals, valid = grasps["arrays"]
    jitter = np.random.default_rng(9).normal(scale=1e-3, size=points.shape).astype(np.float32)
    start = time.perf_counter()
    jax.block_until_ready(batched_q1(points + jitter, dist, normals, valid, mode="exact"))
    print(f"\nexact Q1 of {BATCH} grasps (compiled, CPU): {time.perf_counter() - start:.3f} s")
    assert TRACES["exact"] == 1


def test_unknown_mode_raises():
    with pytest.raises(ValueError, match="mode"):
        q1_mod.q1(np.zeros((2, 3)), np.zeros(2), np.ones((2, 3)), np.ones(2, bool), mode="slow")
