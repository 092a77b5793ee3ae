"""SDF grids: build_sdf against brute force and closed forms; query near, far, signs, gradients,
jit and a vmapped batch of padded grids."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import trimesh

from xhand_mjx.objects import sdf

RADIUS = 0.04
HALF = np.array([0.03, 0.02, 0.05])  # the box's half extents
RES = 48
query = jax.jit(sdf.query)


def sphere_exact(p):
    return np.linalg.norm(p, axis=-1) - RADIUS


def box_exact(p):
    q = np.abs(p) - HALF
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def box_exact_grad(p):
    out = np.maximum(np.abs(p) - HALF, 0.0) * np.sign(p)
    norm = np.linalg.norm(out, axis=-1, keepdims=True)
    face = np.argmax(np.concatenate([p - HALF, -p - HALF], axis=-1), axis=-1)
    inner = np.zeros_like(p)
    inner[np.arange(len(p)), face % 3] = np.where(face < 3, 1.0, -1.0)
    return np.where(norm > 0, out / np.maximum(norm, 1e-30), inner)


def box_medial_margin(p):
    """Nearest minus second-nearest of the six face-plane distances: 0 on the medial planes."""
    planes = np.sort(np.concatenate([p - HALF, -p - HALF], axis=-1), axis=-1)
    return planes[:, -1] - planes[:, -2]


@pytest.fixture(scope="module")
def sphere():
    mesh = trimesh.creation.icosphere(subdivisions=4, radius=RADIUS)
    return mesh, sdf.build_sdf(mesh.vertices, mesh.faces, resolution=RES)


@pytest.fixture(scope="module")
def box():
    mesh = trimesh.creation.box(extents=2 * HALF)
    return mesh, sdf.build_sdf(mesh.vertices, mesh.faces, resolution=RES)


@pytest.fixture(params=["sphere", "box"])
def case(request, sphere, box):
    """(mesh, grid, exact distance on points, cell size) for each test mesh."""
    mesh, grid = sphere if request.param == "sphere" else box
    exact = sphere_exact if request.param == "sphere" else box_exact
    return request.param, mesh, grid, exact, float(grid.spacing)


def in_box(grid, n, seed=0):
    return np.random.default_rng(seed).uniform(grid.origin, grid.extent_max, size=(n, 3))


def grid_points(grid):
    axes = [float(grid.origin[i]) + float(grid.spacing) * np.arange(grid.values.shape[i]) for i in range(3)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)


def test_grid_layout(case):
    _, mesh, grid, _, h = case
    shape = np.array(grid.values.shape)
    size = mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0) + 2 * 0.02
    assert shape.max() == RES and shape[np.argmax(size)] == RES
    assert np.all((shape - 1) * h >= size - 1e-6) and np.all((shape - 2) * h < size)
    np.testing.assert_allclose(grid.extent_max, grid.origin + (shape - 1) * h, atol=1e-6)
    np.testing.assert_allclose(
        0.5 * (grid.origin + grid.extent_max), 0.5 * (mesh.vertices.min(axis=0) + mesh.vertices.max(axis=0)), atol=1e-6
    )


def test_values_are_exact_mesh_distances(case):
    """The culled build equals brute force over all faces, and the closed form where exact."""
    name, mesh, grid, exact, h = case
    p = grid_points(grid).reshape(-1, 3)
    v = np.asarray(grid.values).reshape(-1)
    band = np.flatnonzero(np.abs(v) < 2 * h)  # where culling and winding are the most delicate
    rng = np.random.default_rng(0)
    idx = np.concatenate([rng.choice(band, 1500, replace=False), rng.choice(len(v), 1500)])
    brute = sdf.mesh_sdf(mesh.vertices, mesh.faces, p[idx])
    np.testing.assert_allclose(v[idx], brute, atol=1e-6)
    # The icosphere is inscribed in the sphere: its faces sink below it by < 0.05 mm.
    np.testing.assert_allclose(v, exact(p), atol=5e-5 if name == "sphere" else 1e-6)


def test_near_surface_within_half_a_cell(case):
    name, mesh, grid, exact, h = case
    p = in_box(grid, 20000)
    p = p[np.abs(exact(p)) < 0.01][:3000]
    d, _ = query(grid, jnp.asarray(p, jnp.float32))
    # The mesh's own distance (brute force), not the sphere's: it is what the grid samples.
    truth = sdf.mesh_sdf(mesh.vertices, mesh.faces, p) if name == "sphere" else exact(p)
    assert np.max(np.abs(np.asarray(d) - truth)) < 0.5 * h


def test_sign_away_from_surface(case):
    _, _, grid, exact, h = case
    p = in_box(grid, 20000, seed=1)
    e = exact(p)
    p, e = p[np.abs(e) > h], e[np.abs(e) > h]
    d, _ = query(grid, jnp.asarray(p, jnp.float32))
    assert np.sum(e < 0) > 500  # both signs well represented
    np.testing.assert_array_equal(np.asarray(d) < 0, e < 0)


def test_far_field_is_a_tight_upper_bound(case):
    _, _, grid, exact, h = case
    p = np.random.default_rng(2).uniform(-0.25, 0.25, size=(100000, 3))
    e = exact(p)
    p, e = p[(e > 0.05) & (e < 0.15)][:5000], e[(e > 0.05) & (e < 0.15)][:5000]
    outside = np.any((p < grid.origin) | (p > grid.extent_max), axis=-1)
    assert outside.mean() > 0.99
    d = np.asarray(query(grid, jnp.asarray(p, jnp.float32))[0])
    assert np.max(np.abs(d - e) / e) < 0.05  # measured <= 1.1% (box), 0.1% (sphere)
    assert np.min(d - e) > -0.5 * h  # an upper bound, up to interpolation error
    # Relative error -> 0 with distance.
    dirs = np.random.default_rng(3).normal(size=(2000, 3))
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    rel = []
    for far in (0.1, 0.3, 1.0, 3.0):
        e = exact(far * dirs)
        d = np.asarray(query(grid, jnp.asarray(far * dirs, jnp.float32))[0])
        rel.append(np.max(np.abs(d - e) / e))
    assert np.all(np.diff(rel) < 0) and rel[-1] < 1e-3, rel


def smooth_points(name, grid, h, exclude_cells):
    """Points in the box away from the medial axis, `exclude_cells` of margin."""
    p = in_box(grid, 40000, seed=4)
    if name == "sphere":
        return p[np.linalg.norm(p, axis=-1) > exclude_cells * h]
    return p[box_medial_margin(p) > exclude_cells * h]


def finite_difference(grid, p, step):
    """Central differences of query's distance along x, y, z: (N, 3)."""
    cols = []
    for axis in range(3):
        dp = jnp.asarray(step * np.eye(3)[axis], jnp.float32)
        hi, lo = query(grid, p + dp)[0], query(grid, p - dp)[0]
        cols.append((np.asarray(hi) - np.asarray(lo)) / (2 * step))
    return np.stack(cols, axis=-1)


def test_gradient_is_unit_and_points_along_the_exact_gradient(case):
    name, _, grid, _, h = case
    p = smooth_points(name, grid, h, exclude_cells=2)
    far = p * (0.2 / np.linalg.norm(p, axis=-1, keepdims=True))  # outside the box too
    _, g = query(grid, jnp.asarray(np.concatenate([p, far]), jnp.float32))
    g = np.asarray(g)
    np.testing.assert_allclose(np.linalg.norm(g, axis=-1), 1.0, atol=1e-5)
    exact_grad = p / np.linalg.norm(p, axis=-1, keepdims=True) if name == "sphere" else box_exact_grad(p)
    assert np.min(np.sum(g[: len(p)] * exact_grad, axis=-1)) > 0.97  # measured >= 0.985


def test_gradient_matches_finite_differences(case):
    """Within a cell the interpolant is linear along each axis, so central differences that stay
    inside the cell are exact up to float32 rounding (~1e-4 here); the returned gradient is their
    direction. Their norm, the interpolant's true gradient norm, is within 5% of 1 where the
    field is smooth on the scale of a cell: away from the box's medial planes, and for the
    sphere beyond 8 cells from the centre (the gradient error there is ~ cell / (2 |p|))."""
    name, _, grid, _, h = case
    p = smooth_points(name, grid, h, exclude_cells=8 if name == "sphere" else 2)
    frac = (p - np.asarray(grid.origin)) / h % 1.0
    p = p[np.all((frac > 0.1) & (frac < 0.9), axis=-1)][:3000]
    fd = finite_difference(grid, jnp.asarray(p, jnp.float32), 0.05 * h)
    norm = np.linalg.norm(fd, axis=-1)
    _, g = query(grid, jnp.asarray(p, jnp.float32))
    np.testing.assert_allclose(fd / norm[:, None], g, atol=1e-3)
    assert np.max(np.abs(norm - 1.0)) < 0.05


def test_far_gradient_is_close_to_the_finite_difference(case):
    """Outside the box the direction is the one to the estimated nearest point, not the
    derivative of dist; the two agree to O(offset / distance): cos >= 0.98 measured at 30 cm."""
    grid = case[2]
    dirs = np.random.default_rng(5).normal(size=(1000, 3))
    p = jnp.asarray(0.3 * dirs / np.linalg.norm(dirs, axis=-1, keepdims=True), jnp.float32)
    fd = finite_difference(grid, p, 1e-4)
    _, g = query(grid, p)
    assert np.min(np.sum(fd / np.linalg.norm(fd, axis=-1, keepdims=True) * g, axis=-1)) > 0.97


def test_stacked_grids_vmap_like_each_grid_alone(sphere, box):
    grids = [sphere[1], box[1]]
    assert grids[0].values.shape != grids[1].values.shape
    stacked = sdf.stack_grids(grids)
    assert stacked.values.shape == (2, RES, RES, RES) and stacked.spacing.shape == (2,)
    rng = np.random.default_rng(6)
    p = rng.uniform(-0.12, 0.12, size=(2, 2000, 3))
    for i, g in enumerate(grids):  # corners and high faces of each own box: the edge cases
        p[i, :2] = [g.origin, g.extent_max]
        rows, axis = np.arange(2, 50), rng.integers(3, size=48)
        p[i, rows] = rng.uniform(g.origin, g.extent_max, size=(48, 3))
        p[i, rows, axis] = np.asarray(g.extent_max)[axis]
    p = jnp.asarray(p, jnp.float32)
    batched_query = jax.jit(jax.vmap(sdf.query))
    d, g = batched_query(stacked, p)
    for i, grid in enumerate(grids):
        d_i, g_i = query(grid, p[i])
        np.testing.assert_allclose(d[i], d_i, atol=1e-6)
        np.testing.assert_allclose(g[i], g_i, atol=1e-4)  # float32 order of operations
    # The padding is never read: garbage there changes nothing.
    nx, ny, nz = grids[1].values.shape
    garbage = stacked.values.at[1, nx:].set(1.0).at[1, :, ny:].set(1.0).at[1, :, :, nz:].set(1.0)
    d2, _ = batched_query(stacked.replace(values=garbage), p)
    np.testing.assert_array_equal(d2, d)


def test_library_grid_is_each_grid_alone(sphere, box):
    """A library keeps the grids end to end in one array; under vmap with a per-env object
    index each env reads its own object only (the big arrays are not copied per env)."""
    grids = [sphere[1], box[1], sphere[1]]
    lib = sdf.grid_library(grids)
    assert lib.values.ndim == 3 and lib.values.shape[0] == 3 * max(g.values.shape[0] for g in grids)
    index = jnp.array([1, 0, 2, 1, 0])
    p = jnp.asarray(np.random.default_rng(7).uniform(-0.15, 0.15, size=(5, 500, 3)), jnp.float32)
    d, g = jax.jit(jax.vmap(lambda i, x: sdf.query(sdf.library_grid(lib, i), x)))(index, p)
    for e, i in enumerate(np.asarray(index)):
        d_i, g_i = query(grids[i], p[e])
        np.testing.assert_allclose(d[e], d_i, atol=1e-6)
        np.testing.assert_allclose(g[e], g_i, atol=1e-4)


def test_query_distance_is_query_without_the_gradient(box):
    _mesh, grid = box
    p = jnp.asarray(np.random.default_rng(9).uniform(-0.2, 0.2, size=(3000, 3)), jnp.float32)
    np.testing.assert_allclose(np.asarray(sdf.query_distance(grid, p)), np.asarray(query(grid, p)[0]), atol=1e-6)
