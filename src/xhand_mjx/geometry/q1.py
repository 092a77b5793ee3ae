"""The generalized Q1 grasp metric (after Liu et al. 2020), pure JAX: jittable and vmappable.

A grasp is K contact points p_i on (or near) the object, each with its signed distance d_i to the
object surface and the unit outward surface normal n_i at the closest object point, all in the
object frame, plus a validity mask for padded contacts. Contact i can push with any force f in
the friction cone truncated at unit normal force,

    C_i = {f : f.n_i <= 1, |f - (f.n_i) n_i| <= mu (f.n_i)}        (apex 0 included),

which gives the wrench G_i f = (f, p_i x f). Wrenches are measured in the metric
M = diag(1, 1, 1, 1e-3, 1e-3, 1e-3) and contact i is discounted by its distance to the surface,
exp(-alpha |d_i|). The wrench set is

    W = conv( U_i  exp(-alpha |d_i|) M G_i C_i )      (i over valid contacts)

and Q1 is the radius of the largest ball about the origin inside W (0 when the origin is not
inside W). With H(s) = max_i h_i(s) the support function of W,

    Q1 = min over unit s in R^6 of H(s).

Units. Lengths are in DECIMETRES inside this module, as in the predecessor code, so that the
metric's 1e-3 torque weight, alpha = 6 per dm and the reward weight built on Q1 keep their
meaning. The public `q1` takes metres and multiplies points and distances by 10. Points are
centred on the mean of the valid contacts before the wrenches are built.

Support of one contact. For a 6-D direction s let u = G_i^T M s (a 3-vector: sᵀ M G_i f = u.f),
w_perp = u.n_i and w_par = |u - (u.n_i) n_i|. The extreme points of C_i are the apex 0 and the
rim f = n_i + mu t (t a unit tangent), so the support is exactly

    h_i(s) = exp(-alpha |d_i|) * max(0, w_perp + mu * w_par).

The project spec also writes a branch "w_perp + w_par^2 / w_perp when mu w_perp > w_par". That is
not the support of this truncated cone (the rim always gives w_perp + mu w_par), so both modes
use max(0, w_perp + mu w_par).

Modes.
  fast:  the predecessor's coarse direction set (`fast_directions`, 4032 unit directions: the
         grid points of the surface of the cube [-1, 1]^6 with coordinates in {-1, -1/3, 1/3, 1}),
         Q1_fast = min over the set of H. It is a min over a subset of the sphere, so it is an
         upper bound of Q1. Beware its scale: no coordinate of the set is 0, so every direction
         has a force part of at least 1/3 of its largest coordinate, while the minimiser of H is
         almost a pure torque (M weights torques 1e-3). Q1_fast is then set by the force extent
         of W: on random enclosing grasps it measured ~1.4e3 to 2e4 times Q1_exact.
  exact: a global search on the sphere (`exact_search`), all of whose candidates are values of
         H at unit directions; the result is the smallest, and never above Q1_fast. So
         Q1 <= exact <= fast always.

Why the exact search looks as it does. Write sigma = M s (normalised). Then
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

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

MU = 0.7  # friction coefficient
ALPHA_PER_DM = 6.0  # distance decay: contact weight exp(-alpha |d|), d in dm
TORQUE_WEIGHT = 1e-3  # the metric M = diag(1, 1, 1, w, w, w)
METRES_TO_DM = 10.0
FAST_RES = 4  # grid points per cube edge of the fast direction set

# Knobs of the exact search, chosen by measurement (module docstring). Cost per grasp:
# 56 x TORQUE_GRID_ITERS + EXACT_SEEDS x EXACT_ITERS Newton steps on 6x6 systems.
EXACT_SEEDS = 56  # phase-2 seeds, at most 56 (all torque-grid directions); 16 missed ~1%
EXACT_ITERS = 60  # phase-2 steps (the continuation's length; 50 and 80 both did worse)
TORQUE_GRID_ITERS = 10  # phase-1 steps (force part only) per torque-grid direction
_TEMPERATURES_GRID = (1.0, 1e-2)  # phase 1: first and last smoothing temperature ...
_TEMPERATURES_REFINE = (1.0, 1e-5)  # ... phase 2; relative to the current max piece
_MAX_STEP = 0.5  # radians per Newton step
_DAMPING_FIRST = 1e-2  # Levenberg-Marquardt damping added to |eigenvalues| of the Hessian

# Metric M and its inverse, as 6-vectors (both are diagonal).
_METRIC = np.array([1.0, 1.0, 1.0] + [TORQUE_WEIGHT] * 3)
_METRIC_INV = 1.0 / _METRIC


def fast_directions(res: int = FAST_RES) -> np.ndarray:
    """The fast mode's direction set: (D, 6) float64 unit vectors in wrench space.

    The grid points of the surface of the cube [-1, 1]^6 with `res` values per coordinate
    (linspace(-1, 1, res)) and at least one coordinate equal to +-1, normalised to unit length.
    Each ray from the origin meets the cube surface once, so the points are distinct directions:
    D = res^6 - (res - 2)^6, 4096 - 64 = 4032 for res = 4.
    """
    axis = np.linspace(-1.0, 1.0, res)
    grid = np.stack(np.meshgrid(*[axis] * 6, indexing="ij"), axis=-1).reshape(-1, 6)
    on_surface = np.isclose(np.max(np.abs(grid), axis=-1), 1.0)
    dirs = grid[on_surface]
    dirs = np.unique(np.round(dirs / np.linalg.norm(dirs, axis=-1, keepdims=True), 12), axis=0)
    return dirs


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


_FAST_DIRECTIONS = fast_directions()  # (4032, 6), built once at import
# The exact search's grid lives in sigma = M s: the same cube grid, read as sigma directions
# (as s directions, s = M^-1 sigma normalised, they are nearly pure torques).
_SIGMA_GRID = _FAST_DIRECTIONS
_SIGMA_GRID_GROUPS = _torque_groups(_SIGMA_GRID)  # (56, 120)


class Contacts(NamedTuple):
    """A grasp's contacts prepared for the wrench computations, object frame, decimetres.

    Fields (K contacts, leading batch axes allowed under vmap):
      points: (K, 3) contact points in dm, centred on the mean of the valid contacts.
      normals: (K, 3) unit outward object normals.
      weights: (K,) exp(-alpha |d_i|) with d in dm; 0 for invalid contacts.
      valid: (K,) bool.
      mu: () friction coefficient of every contact (0: frictionless, a force along the normal).
    Invalid contacts carry benign values (point 0, normal +z, weight 0), so garbage in padded
    slots cannot reach the result, not even as inf * 0.
    """

    points: jax.Array
    normals: jax.Array
    weights: jax.Array
    valid: jax.Array
    mu: jax.Array


def prepare_contacts(points, dist, normals, valid) -> Contacts:
    """Convert one grasp's contacts from metres to the module's internal form.

    Args:
      points: (K, 3) contact points, metres, object frame.
      dist: (K,) signed distance of each point to the object surface, metres.
      normals: (K, 3) outward object surface normals at the closest surface points, object frame
        (normalised here; they should already be unit).
      valid: (K,) bool, False for padding.
    Returns:
      `Contacts` in dm, centred on the valid contacts' mean.
    """
    valid = jnp.asarray(valid, bool)
    dtype = jnp.result_type(float)
    points = jnp.where(valid[:, None], jnp.asarray(points, dtype) * METRES_TO_DM, 0.0)
    dist = jnp.where(valid, jnp.asarray(dist, dtype) * METRES_TO_DM, 0.0)
    normals = jnp.where(valid[:, None], jnp.asarray(normals, dtype), jnp.array([0.0, 0.0, 1.0]))
    normals = normals / jnp.maximum(jnp.linalg.norm(normals, axis=-1, keepdims=True), 1e-12)
    count = jnp.maximum(jnp.sum(valid), 1)
    centre = jnp.sum(points, axis=0) / count  # invalid points are 0 here
    points = jnp.where(valid[:, None], points - centre, 0.0)
    weights = jnp.where(valid, jnp.exp(-ALPHA_PER_DM * jnp.abs(dist)), 0.0)
    return Contacts(points, normals, weights, valid, jnp.asarray(MU, dtype))


def tangent_frames(normals: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Two unit tangents (K, 3) each at unit normals (K, 3): t1 = n x a / |n x a| with a = x
    unless |n_x| >= 0.9 (then y), t2 = n x t1. The convention fixes how a polyhedral cone's
    edges sit about each normal (`polyhedral_contacts`)."""
    helper = jnp.where(jnp.abs(normals[:, :1]) < 0.9, jnp.array([[1.0, 0.0, 0.0]]), jnp.array([[0.0, 1.0, 0.0]]))
    t1 = jnp.cross(normals, helper)
    t1 = t1 / jnp.linalg.norm(t1, axis=-1, keepdims=True)
    return t1, jnp.cross(normals, t1)


def polyhedral_contacts(contacts: Contacts, edges: int) -> Contacts:
    """The grasp with each round friction cone replaced by its inscribed polyhedral cone of
    `edges` rim forces f_k = n + mu (cos a_k t1 + sin a_k t2), a_k = 2 pi k / edges
    (`tangent_frames`): K * edges frictionless contacts along f_k / |f_k| with weights
    w |f_k| (a frictionless contact can push lambda f_k, 0 <= lambda <= 1, whose support is
    |f_k| max(0, u . f_k / |f_k|)). This is the model of a convex-hull Q1 over cone edges."""
    k = contacts.points.shape[0]
    t1, t2 = tangent_frames(contacts.normals)
    angle = 2.0 * jnp.pi * jnp.arange(edges) / edges
    rim = contacts.normals[:, None] + contacts.mu * (
        jnp.cos(angle)[None, :, None] * t1[:, None] + jnp.sin(angle)[None, :, None] * t2[:, None]
    )
    length = jnp.linalg.norm(rim, axis=-1)  # (K, E)
    rep = lambda x: jnp.repeat(x, edges, axis=0)
    return Contacts(
        points=rep(contacts.points),
        normals=(rim / length[..., None]).reshape(k * edges, 3),
        weights=(contacts.weights[:, None] * length).reshape(-1),
        valid=rep(contacts.valid),
        mu=jnp.zeros_like(contacts.mu),
    )


def _safe_norm(x):
    """Euclidean norm over the last axis with a finite gradient at 0."""
    sq = jnp.sum(x * x, axis=-1)
    positive = sq > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)


def _rim_support(force_part, torque_part, contacts: Contacts, norm_smoothing=None):
    """weights_i * (w_perp + mu w_par) for u_i = force_part + torque_part x p_i: (..., K).

    force_part, torque_part: (..., 3), the two halves of M s. sᵀ M G_i f = (M s)_f . f +
    (M s)_t . (p_i x f) = u_i . f with u_i as above (scalar triple product). Not clamped at 0.
    norm_smoothing: None for the exact value, else eps in w_par = sqrt(|u_t|^2 + eps^2) (the
    descent's smoothing of the kink at u_t = 0, where a whole rim disk supports W).
    """
    u = force_part[..., None, :] + jnp.cross(torque_part[..., None, :], contacts.points)
    w_perp = jnp.sum(u * contacts.normals, axis=-1)
    u_tangent = u - w_perp[..., None] * contacts.normals
    if norm_smoothing is None:
        w_par = _safe_norm(u_tangent)
    else:
        w_par = jnp.sqrt(jnp.sum(u_tangent * u_tangent, axis=-1) + norm_smoothing**2)
    return contacts.weights * (w_perp + contacts.mu * w_par)


def contact_support(s, contacts: Contacts):
    """Support h_i(s) of each contact's wrench set exp(-alpha|d_i|) M G_i C_i: (..., K).

    Args:
      s: (..., 6) directions in wrench space (force, torque), object frame; any length (the
        support is positively homogeneous in s).
      contacts: from `prepare_contacts`.
    Returns:
      (..., K) h_i(s) = weight_i * max(0, w_perp + mu w_par); 0 for invalid contacts.
    """
    ms = s * jnp.asarray(_METRIC, s.dtype)
    return jnp.maximum(_rim_support(ms[..., :3], ms[..., 3:], contacts), 0.0)


def wrench_support(s, contacts: Contacts):
    """Support function H(s) = max_i h_i(s) of the wrench set W: (...,) for s (..., 6).

    H >= 0 because W contains the origin (every cone's apex). Q1 = min of H over unit s.
    """
    return jnp.max(contact_support(s, contacts), axis=-1)


def q1_fast_from_contacts(contacts: Contacts) -> jax.Array:
    """Q1_fast = min of H over `fast_directions()`: a scalar, an upper bound of Q1."""
    return jnp.min(wrench_support(jnp.asarray(_FAST_DIRECTIONS, contacts.points.dtype), contacts))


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


def q1(
    points,
    dist,
    normals,
    valid,
    mode: str = "exact",
    *,
    num_seeds: int = EXACT_SEEDS,
    num_iters: int = EXACT_ITERS,
    cone_edges: int | None = None,
) -> jax.Array:
    """Generalized Q1 of one grasp: a scalar >= 0 (0 when the origin is not inside W).

    Args:
      points: (K, 3) contact points, METRES, object frame (converted to dm inside).
      dist: (K,) signed distance from each contact point to the object surface, METRES.
      normals: (K, 3) unit outward object surface normals at the closest object points, object
        frame.
      valid: (K,) bool; False marks padding, which contributes nothing (its values are ignored).
      mode: "fast" (min of H over `fast_directions()`) or "exact" (`exact_search`); static.
      num_seeds, num_iters: the exact search's phase-2 knobs (static).
      cone_edges: None for round friction cones (the true Q1); else each cone is replaced by
        its inscribed polyhedral cone of this many edges (`polyhedral_contacts`; static), the
        model of a convex-hull computation over cone edges, for comparison with one.
    Returns:
      () float Q1 in the module's units (dm-based wrench metric, as the predecessor code).
      exact <= fast, and both are >= the true Q1 (each is H at some unit direction).

    Batch with `jax.vmap` over a leading axis of all four inputs; jit with
    `static_argnames=("mode", "num_seeds", "num_iters")` or a `functools.partial`.
    Cost: fast is 4032 support evaluations; exact adds 56 x (10 + 60) small Newton steps per
    grasp with the default knobs (~35 ms per grasp on a 2-core CPU), and its value is
    ~1.4e3-2e4 times smaller than fast's (module docstring): the two are not interchangeable
    under one reward weight.
    """
    if mode not in ("fast", "exact"):
        raise ValueError(f"mode must be 'fast' or 'exact', got {mode!r}")
    contacts = prepare_contacts(points, dist, normals, valid)
    if cone_edges is not None:
        contacts = polyhedral_contacts(contacts, cone_edges)
    q_fast = q1_fast_from_contacts(contacts)
    if mode == "fast":
        return q_fast
    _, direction = exact_search(contacts, num_seeds, num_iters)
    # Score the winning direction with the public support function, so the value is literally
    # H at a unit direction; fmin: never above fast, and a NaN from a degenerate search loses.
    return jnp.fmin(wrench_support(direction, contacts), q_fast)
