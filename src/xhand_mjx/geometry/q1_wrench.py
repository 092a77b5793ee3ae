"""The wrench set of a grasp for the Q1 metric (`q1.py`): contacts, friction cones, support.

A grasp's contacts in the module's internal form (`Contacts`: decimetres, centred, weighted by
exp(-alpha |d_i|)), each round friction cone or its inscribed polyhedral cone
(`polyhedral_contacts`), the support function H(s) of the wrench set W (`wrench_support`) and
the fast mode's direction set with its min of H (`q1_fast_from_contacts`). The definitions and
units are in the docstring of `q1.py`; the exact search over directions is `q1_search.py`.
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


_FAST_DIRECTIONS = fast_directions()  # (4032, 6), built once at import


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
