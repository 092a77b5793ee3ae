"""The exact mode of the Q1 metric (`q1.py`): a global search for the min of H on the sphere.

Why the search looks as it does. Write sigma = M s (normalised). Then
H(s) = Hraw(sigma) / |M^-1 sigma|, Hraw being the support of the unscaled wrench set, which uses
u_i = sigma_f + sigma_t x p_i: forces and torques on one scale. Because of the 1e-3, at the
minimum |M^-1 sigma| ~ 1e3 |sigma_t|, so Q1 ~ 1e-3 min over torque directions tau of
g(tau) = min over sigma_f of Hraw(sigma_f, tau). The inner problem is convex (a support function
is convex); the outer one is 2-D but has many local minima (g is the support function of the
3-D set of pure torques the contacts can apply with zero net force: about one local minimum per
facet of that set), often within 1-10% of each other. So:
  1. torque grid: each of the 56 torque directions of the fast grid (read in sigma), with the
     best of its grid force parts, seeds a descent over sigma_f only (tau fixed, convex);
  2. the best `num_seeds` of those (all 56 by default) seed a descent over the whole sphere
     (`refine`).
Both descents are damped Newton on a smoothed H with continuation (see `refine`). At the
minimum ~4-6 contacts' supports tie and one contact's piece sits on its own kink, u_t = 0 (a
whole rim disk of that contact lies on the nearest facet of W), hence the smoothing of both.

Measured (float32, CPU) on 600 problems: 250 random grasps of 6-12 contacts on spheres and boxes
(2-5 cm), each also under one or two random rotations; 586 enclose the origin (Q1 7e-6 to 3e-4).
The default search came within 5.5e-5 relative of the best value any search found (up to 256
seeds x 300 steps). Cheaper knobs miss the global minimum now and then: 16 seeds on 5 problems
(by up to 1.3%), 8 seeds by up to 3%; 50 phase-2 steps on 5 problems (up to 25%, on nearly
non-enclosing grasps, Q1 ~ 1e-5, whose minimum lies far from every grid direction), 80 steps on
1 (0.4%); without phase 1, 56 seeds x 60 steps missed 1 problem in 300 by 0.7%. Against a scipy
convex hull of inscribed 32-edge cones (a lower bound of the round-cone Q1) exact is +0.02% to
+2.4%; that gap is the hull's (the worst grasp: +0.1% against 64 edges, +0.04% against 128).
Over the same 32-edge cones (`cone_edges=32`) exact matches that hull within 0.003%.
Cost: 56 x (10 + 60) Newton steps on 6x6 systems per grasp, ~35 ms per grasp on a (busy) 2-core CPU.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from xhand_mjx.geometry.q1_wrench import _FAST_DIRECTIONS, _METRIC, _METRIC_INV, Contacts, _rim_support, wrench_support

# Knobs of the exact search, chosen by measurement (module docstring). Cost per grasp:
# 56 x TORQUE_GRID_ITERS + EXACT_SEEDS x EXACT_ITERS Newton steps on 6x6 systems.
EXACT_SEEDS = 56  # phase-2 seeds, at most 56 (all torque-grid directions); 16 missed ~1%
EXACT_ITERS = 60  # phase-2 steps (the continuation's length; 50 and 80 both did worse)
TORQUE_GRID_ITERS = 10  # phase-1 steps (force part only) per torque-grid direction
_TEMPERATURES_GRID = (1.0, 1e-2)  # phase 1: first and last smoothing temperature ...
_TEMPERATURES_REFINE = (1.0, 1e-5)  # ... phase 2; relative to the current max piece
_MAX_STEP = 0.5  # radians per Newton step
_DAMPING_FIRST = 1e-2  # Levenberg-Marquardt damping added to |eigenvalues| of the Hessian


def _torque_groups(grid: np.ndarray) -> np.ndarray:
    """(G, n) indices into `grid` (D, 6) grouped by the direction of their torque part.

    For the res-4 grid G = 56 (4^3 - 2^3 torque directions). Groups differ in size; shorter rows
    are padded by repeating their own members, so a row's min is its group's min.
    """
    torque_dir = grid[:, 3:] / np.linalg.norm(grid[:, 3:], axis=-1, keepdims=True)
    _, group = np.unique(np.round(torque_dir, 9), axis=0, return_inverse=True)
    group = group.ravel()
    members = [np.flatnonzero(group == g) for g in range(group.max() + 1)]
    width = max(len(m) for m in members)
    return np.stack([np.resize(m, width) for m in members])


# The exact search's grid lives in sigma = M s: the same cube grid, read as sigma directions
# (as s directions, s = M^-1 sigma normalised, they are nearly pure torques).
_SIGMA_GRID = _FAST_DIRECTIONS
_SIGMA_GRID_GROUPS = _torque_groups(_SIGMA_GRID)  # (56, 120)


def _tangent_basis(sigma):
    """(6, 5) orthonormal basis of the tangent space of the unit sphere at unit sigma (6,).

    Columns 1..5 of the Householder reflection that maps e_0 to -sign(sigma_0) sigma: no QR, no
    branch, and well conditioned for every sigma (|sigma_0 + sign| >= 1).
    """
    sign = jnp.where(sigma[0] >= 0, 1.0, -1.0).astype(sigma.dtype)
    v = sigma.at[0].add(sign)
    reflection = jnp.eye(6, dtype=sigma.dtype) - 2.0 * jnp.outer(v, v) / jnp.dot(v, v)
    return reflection[:, 1:]


def _descent_matrices(contacts: Contacts):
    """Per-contact linear maps of sigma for the descent: (normal row (K, 6), tangent map (K, 3, 6)).

    u_i = sigma_f + sigma_t x p_i = [I, -[p_i]x] sigma, so the normal part u_i.n_i is
    (n_i, p_i x n_i) . sigma and the tangential part is (I - n_i n_iᵀ) [I, -[p_i]x] sigma. The
    tangential part is kept as a 3-vector (not a 6x6 quadratic form) so that |u_t| stays accurate
    in float32 near u_t = 0, where the minimum usually lies.
    """
    p, n = contacts.points, contacts.normals
    normal_row = jnp.concatenate([n, jnp.cross(p, n)], axis=-1)
    projector = jnp.eye(3, dtype=p.dtype) - n[:, :, None] * n[:, None, :]  # (K, 3, 3)
    zero = jnp.zeros_like(p[:, 0])
    skew = jnp.stack(
        [
            jnp.stack([zero, -p[:, 2], p[:, 1]], -1),
            jnp.stack([p[:, 2], zero, -p[:, 0]], -1),
            jnp.stack([-p[:, 1], p[:, 0], zero], -1),
        ],
        axis=-2,
    )  # [p]x, (K, 3, 3)
    tangent_map = jnp.concatenate([projector, -projector @ skew], axis=-1)
    return normal_row, tangent_map


def _smoothed_log_h(sigma, temperature, normal_row, tangent_map, contacts: Contacts):
    """The descent's objective, with its gradient (6,) and Hessian (6, 6) in ambient sigma.

    phi(sigma) = log(T logsumexp_i(r_i / T)) - log|M^-1 sigma| with the smoothed pieces
    r_i = weight_i (normal_row_i . sigma + mu sqrt(|tangent_map_i sigma|^2 + T^2)); T the
    temperature. Homogeneous of degree 0 (up to the T terms), so only its tangent part steers.
    Derivatives are written out (checked against jax.hessian in float64): cheaper to run and to
    compile than nested autodiff. Where the soft max is <= 0 (H ~ 0 there: the origin is not
    inside W) the log is undefined; there phi is a very low finite value with zero gradient and
    an identity Hessian, so the descent accepts steps into that region and stops there.
    """
    u_t = tangent_map @ sigma  # (K, 3)
    root = jnp.sqrt(jnp.sum(u_t * u_t, axis=-1) + temperature**2)  # (K,) smoothed |u_t|
    pull = jnp.einsum("kij,ki->kj", tangent_map, u_t)  # (K, 6) d|u_t|^2 / 2 d sigma
    w = contacts.weights
    mu = contacts.mu
    pieces = w * (normal_row @ sigma + mu * root)
    grad_pieces = w[:, None] * (normal_row + mu * pull / root[:, None])
    gram = jnp.einsum("kij,kil->kjl", tangent_map, tangent_map)
    hess_pieces = (w * mu)[:, None, None] * (
        gram / root[:, None, None] - pull[:, :, None] * pull[:, None, :] / root[:, None, None] ** 3
    )

    scaled = jnp.where(contacts.valid, pieces / temperature, -jnp.inf)
    prob = jax.nn.softmax(scaled)  # padding gets 0
    soft_max = temperature * jax.nn.logsumexp(scaled)
    grad_soft = prob @ grad_pieces
    hess_soft = (
        jnp.einsum("k,kij->ij", prob, hess_pieces)
        + (jnp.einsum("k,ki,kj->ij", prob, grad_pieces, grad_pieces) - jnp.outer(grad_soft, grad_soft)) / temperature
    )

    metric_inv_sq = jnp.asarray(_METRIC_INV**2, sigma.dtype)
    quad = jnp.dot(sigma, metric_inv_sq * sigma)  # |M^-1 sigma|^2
    d_quad = metric_inv_sq * sigma  # half its gradient
    positive = soft_max > 0
    safe_soft = jnp.where(positive, soft_max, 1.0)
    value = jnp.log(safe_soft) - 0.5 * jnp.log(quad)
    grad = grad_soft / safe_soft - d_quad / quad
    hess = (
        hess_soft / safe_soft
        - jnp.outer(grad_soft, grad_soft) / safe_soft**2
        - jnp.diag(metric_inv_sq) / quad
        + 2.0 * jnp.outer(d_quad, d_quad) / quad**2
    )
    value = jnp.where(positive, value, jnp.log(1e-30))
    grad = jnp.where(positive, grad, 0.0)
    hess = jnp.where(positive, hess, jnp.eye(6, dtype=sigma.dtype))
    return value, grad, hess


def _descend(sigma0, contacts: Contacts, temperatures, force_only: bool):
    """Damped Newton from one unit sigma0 (6,): (best true H, its unit sigma (6,)).

    temperatures: (N,) smoothing schedule, relative to the current max piece; N steps.
    force_only: move sigma_f only (sigma_t fixed up to the normalisation; the convex inner
      problem), else move on the whole unit sphere in sigma.
    """
    dtype = contacts.points.dtype
    metric_inv = jnp.asarray(_METRIC_INV, dtype)
    normal_row, tangent_map = _descent_matrices(contacts)

    def true_h(sigma):  # H at s = M^-1 sigma / |M^-1 sigma|, exact pieces
        pieces = _rim_support(sigma[:3], sigma[3:], contacts)
        return jnp.maximum(jnp.max(pieces), 0.0) / jnp.linalg.norm(sigma * metric_inv)

    def step(k, carry):
        sigma, damping, best_h, best_sigma = carry
        max_piece = jnp.max(jnp.where(contacts.valid, _rim_support(sigma[:3], sigma[3:], contacts), -jnp.inf))
        temperature = temperatures[k] * jnp.maximum(jnp.abs(max_piece), 1e-30)
        value, grad, hess = _smoothed_log_h(sigma, temperature, normal_row, tangent_map, contacts)
        basis = jnp.eye(6, 3, dtype=dtype) if force_only else _tangent_basis(sigma)
        grad_b = basis.T @ grad
        eigval, eigvec = jnp.linalg.eigh(basis.T @ hess @ basis)
        delta = -eigvec @ ((eigvec.T @ grad_b) / (jnp.abs(eigval) + damping))
        delta = delta * jnp.minimum(1.0, _MAX_STEP / jnp.maximum(jnp.linalg.norm(delta), 1e-30))
        trial = sigma + basis @ delta
        trial = trial / jnp.linalg.norm(trial)
        trial_value = _smoothed_log_h(trial, temperature, normal_row, tangent_map, contacts)[0]
        accept = jnp.isfinite(trial_value) & jnp.all(jnp.isfinite(trial)) & (trial_value < value)
        sigma = jnp.where(accept, trial, sigma)
        damping = jnp.clip(jnp.where(accept, damping * 0.3, damping * 10.0), 1e-8, 1e8)
        h = true_h(sigma)
        better = h < best_h
        return sigma, damping, jnp.where(better, h, best_h), jnp.where(better, sigma, best_sigma)

    init = (sigma0, jnp.asarray(_DAMPING_FIRST, dtype), true_h(sigma0), sigma0)
    _, _, best_h, best_sigma = jax.lax.fori_loop(0, temperatures.shape[0], step, init)
    return best_h, best_sigma


def _schedule(first_last, num_iters: int, dtype):
    first, last = first_last
    frac = jnp.arange(num_iters, dtype=dtype) / max(num_iters - 1, 1)
    return first * (last / first) ** frac


def _sigma_to_s(sigma):
    s = sigma * jnp.asarray(_METRIC_INV, sigma.dtype)
    return s / jnp.linalg.norm(s, axis=-1, keepdims=True)


def refine(seeds, contacts: Contacts, num_iters: int = EXACT_ITERS):
    """Local minimisation of H on the unit sphere from each seed: (best H (S,), best s (S, 6)).

    Args:
      seeds: (S, 6) unit directions s in wrench space (object frame).
      contacts: from `prepare_contacts`.
      num_iters: Newton steps per seed (static).
    Returns:
      For each seed the smallest true H met among its iterates (the seed included) and the unit
      direction s that gave it.

    Method (chosen by measurement; see the module docstring for the numbers).
    1. Preconditioning. Near the minimum H is ~1e3 times steeper along the force axes of s than
       along the torque axes, so the descent runs in sigma = M s (normalised).
    2. Smoothing with continuation: the max over contacts by T logsumexp(./T), each contact's
       tangential norm by sqrt(|u_t|^2 + T^2); the step minimises the log of the smoothed H
       (`_smoothed_log_h`). The temperature T is a fraction of the current max piece, annealed
       geometrically (1 -> 1e-5 here).
    3. Damped Newton on the sphere, in a tangent basis: the Hessian's eigenvalues are replaced
       by their absolute values plus a Levenberg-Marquardt damping (saddles repel instead of
       attract), the step is capped at _MAX_STEP rad and accepted only if the smoothed
       objective decreases (damping x0.3, else x10).
    The smoothing only steers: every iterate is scored with the true H.
    """
    sigma = seeds * jnp.asarray(_METRIC, seeds.dtype)
    sigma = sigma / jnp.linalg.norm(sigma, axis=-1, keepdims=True)
    temperatures = _schedule(_TEMPERATURES_REFINE, num_iters, contacts.points.dtype)
    best_h, best_sigma = jax.vmap(lambda s0: _descend(s0, contacts, temperatures, False))(sigma)
    return best_h, _sigma_to_s(best_sigma)


def exact_search(
    contacts: Contacts, num_seeds: int = EXACT_SEEDS, num_iters: int = EXACT_ITERS, grid_iters: int = TORQUE_GRID_ITERS
):
    """The exact mode's search: (min H found (), the unit direction s (6,) that gave it).

    Phase 1: for each of the 56 torque directions of the grid, the grid point (in sigma) with
    the smallest H seeds `grid_iters` Newton steps over the force part only. Phase 2: the
    `num_seeds` best results seed `num_iters` steps over the whole sphere (`refine`). All
    arguments but `contacts` are static; num_seeds is capped at the 56 grid directions.
    """
    dtype = contacts.points.dtype
    grid = jnp.asarray(_SIGMA_GRID, dtype)
    h_grid = wrench_support(_sigma_to_s(grid), contacts)
    groups = jnp.asarray(_SIGMA_GRID_GROUPS)
    per_group = groups[jnp.arange(groups.shape[0]), jnp.argmin(h_grid[groups], axis=1)]
    temperatures = _schedule(_TEMPERATURES_GRID, grid_iters, dtype)
    grid_h, grid_sigma = jax.vmap(lambda s0: _descend(s0, contacts, temperatures, True))(grid[per_group])
    _, best_grid = jax.lax.top_k(-grid_h, min(num_seeds, groups.shape[0]))
    refined_h, refined_s = refine(_sigma_to_s(grid_sigma[best_grid]), contacts, num_iters)
    all_h = jnp.concatenate([grid_h, refined_h])
    all_s = jnp.concatenate([_sigma_to_s(grid_sigma), refined_s])
    best = jnp.argmin(all_h)
    return all_h[best], all_s[best]
