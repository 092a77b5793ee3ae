"""Rotations as jnp arrays (world or palm frame alike): quaternions (w, x, y, z), matrices and
rotation vectors, branch-free so that they jit and vmap."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def mat_to_quat(r: jax.Array) -> jax.Array:
    """Unit quaternion (w, x, y, z) of a rotation matrix (3, 3), branch-free (Shepperd)."""
    t = jnp.trace(r)
    cands = jnp.stack(
        [
            jnp.array([1.0 + t, r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]]),
            jnp.array([r[2, 1] - r[1, 2], 1.0 + r[0, 0] - r[1, 1] - r[2, 2], r[0, 1] + r[1, 0], r[0, 2] + r[2, 0]]),
            jnp.array([r[0, 2] - r[2, 0], r[0, 1] + r[1, 0], 1.0 - r[0, 0] + r[1, 1] - r[2, 2], r[1, 2] + r[2, 1]]),
            jnp.array([r[1, 0] - r[0, 1], r[0, 2] + r[2, 0], r[1, 2] + r[2, 1], 1.0 - r[0, 0] - r[1, 1] + r[2, 2]]),
        ]
    )
    best = jnp.argmax(jnp.array([t, r[0, 0], r[1, 1], r[2, 2]]))  # the best-conditioned formula
    q = cands[best]
    return q / jnp.linalg.norm(q) * jnp.where(q[0] < 0, -1.0, 1.0)


def quat_mul(a: jax.Array, b: jax.Array) -> jax.Array:
    """The Hamilton product a b of two quaternions (4,): rotation b, then a."""
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return jnp.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def quat_to_mat(q: jax.Array) -> jax.Array:
    """The rotation matrix (3, 3) of a quaternion (4,), normalised first."""
    w, x, y, z = q / jnp.linalg.norm(q)
    return jnp.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotvec_to_mat(v: jax.Array) -> jax.Array:
    """Rodrigues: the rotation by |v| about v/|v| (3,) -> (3, 3); exact at v = 0."""
    angle2 = jnp.sum(v * v)
    angle = jnp.sqrt(jnp.maximum(angle2, 1e-30))
    k = jnp.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    small = angle2 < 1e-12
    s = jnp.where(small, 1.0 - angle2 / 6.0, jnp.sin(angle) / angle)
    c = jnp.where(small, 0.5 - angle2 / 24.0, (1.0 - jnp.cos(angle)) / jnp.maximum(angle2, 1e-30))
    return jnp.eye(3) + s * k + c * (k @ k)
