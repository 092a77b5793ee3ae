"""Vectors into a rotated frame, written out elementwise.

`to_local(d, rot)` is R^T d for vectors d (..., 3) and a rotation R (3, 3) whose columns are the
frame's axes: three broadcast multiply-adds, q = d_x R[0] + d_y R[1] + d_z R[2]. The IBS grid
pass does this once per hand primitive and cell (18 x ~17k per env); as a sum over a size-3 axis
(`jnp.sum(d[..., :, None] * R, axis=-2)`) XLA emits a reduction per primitive where this form
stays one elementwise fusion.
"""

from __future__ import annotations

import jax


def to_local(d: jax.Array, rot: jax.Array) -> jax.Array:
    """R^T d: world vectors d (..., 3) in the frame whose axes are the columns of rot (3, 3)."""
    return d[..., 0:1] * rot[0] + d[..., 1:2] * rot[1] + d[..., 2:3] * rot[2]
