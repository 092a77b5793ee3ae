"""Vectors between a rotated frame and the world, written out elementwise.

For a rotation R (..., 3, 3) whose columns are a frame's axes in the world, `to_local(d, R)` is
R^T d and `to_world(v, R)` is R v, each as three broadcast multiply-adds over R's rows or columns.
The IBS does this for every cell and hand primitive (18 x ~17k per env and step); as a sum over a
size-3 axis (`jnp.sum(d[..., :, None] * R, axis=-2)`) XLA's CPU backend emitted one reduction per
primitive, and as a matmul or einsum a tiny dot per point, where this form stays one elementwise
fusion. R may be one rotation (3, 3) or one per point (..., 3, 3).
"""

from __future__ import annotations

import jax


def to_local(d: jax.Array, rot: jax.Array) -> jax.Array:
    """R^T d: world vectors d (..., 3) in the frame whose axes are the columns of rot."""
    return d[..., 0:1] * rot[..., 0, :] + d[..., 1:2] * rot[..., 1, :] + d[..., 2:3] * rot[..., 2, :]


def to_world(v: jax.Array, rot: jax.Array) -> jax.Array:
    """R v: vectors v (..., 3) of the frame whose axes are the columns of rot, in the world."""
    return v[..., 0:1] * rot[..., :, 0] + v[..., 1:2] * rot[..., :, 1] + v[..., 2:3] * rot[..., :, 2]
