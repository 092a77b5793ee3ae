"""Initial hand poses (docs/method.md §5.1): the palm centre on the upper hemisphere of a 20 cm sphere
about the object's centre, the palm facing the centre, the thumb up.

A pose is given by latitude (0 = level with the object's centre, pi/2 = above it), longitude
and the distance R, in the world frame with z up. The palm frame (mapping.py: x = palm normal,
y = toward the thumb) is then

    x = (centre - palm) / R                     (facing the centre)
    y = world up minus its x component, unit    (thumb up: as high as the facing allows)
    z = x cross y,

optionally turned about x by `roll` (training draws the predecessor's tilt, U[-30, 0] degrees).

The predecessor's grid (`grasping.py::update_env`): roll = -(0.5 + a0/2) pi, pitch = pi (2 a2 - 1),
a0 in {0, 0.5, 0.99}, a2 in {0, 1/8, ..., 7/8}: latitudes 0, 45 and 89.1 degrees and longitudes
-180, -135, ..., 135 degrees, 24 poses. Latitude 89.1 rather than 90 keeps "thumb up" defined.
The predecessor's palm sat 1 cm above the sphere point (its "0.1 -"); here the sphere is exact.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

RADIUS = 0.20  # m, docs/method.md §5.1
GRID_A0 = (0.0, 0.5, 0.99)  # the predecessor's latitude parameters
GRID_A2 = tuple(k / 8 for k in range(8))  # ... and longitude parameters


# the validation grid (learn.train.fit's `validate_every`): 3 of the 24 grid poses, one per
# latitude, their longitudes 135 degrees apart (-180, -45 and 90 degrees), so that the three look
# at the object from the side, from half way up and from above, each from another direction.
# (latitude index into GRID_A0, longitude index into GRID_A2)
VALIDATION_POSES = ((0, 0), (1, 3), (2, 6))


def grid_angles() -> tuple[np.ndarray, np.ndarray]:
    """(latitude (24,), longitude (24,)) radians of the 8 x 3 evaluation grid, latitude-major."""
    a0, a2 = np.meshgrid(np.array(GRID_A0), np.array(GRID_A2), indexing="ij")
    return (a0 * np.pi / 2).ravel(), (np.pi * (2 * a2 - 1)).ravel()


def validation_angles() -> tuple[np.ndarray, np.ndarray]:
    """(latitude (3,), longitude (3,)) radians of the validation poses (`VALIDATION_POSES`):
    entries of `grid_angles`, so that a validation success is the grid's on fewer poses."""
    latitude, longitude = grid_angles()
    index = [i0 * len(GRID_A2) + i2 for i0, i2 in VALIDATION_POSES]  # latitude-major, as the grid
    return latitude[index], longitude[index]


def palm_pose(centre: jax.Array, latitude: jax.Array, longitude: jax.Array, radius=RADIUS, roll=0.0):
    """Palm centre (3,) and palm frame (3, 3) (columns: palm axes x, y, z in world) of a start
    pose about `centre` (3,), world frame. Scalars in, jnp arrays out; vmap for batches."""
    cl, sl = jnp.cos(latitude), jnp.sin(latitude)
    outward = jnp.stack([cl * jnp.cos(longitude), cl * jnp.sin(longitude), sl])
    palm = centre + radius * outward
    x = -outward
    up = jnp.array([0.0, 0.0, 1.0])
    y = up - jnp.dot(up, x) * x
    y = y / jnp.linalg.norm(y)
    z = jnp.cross(x, y)
    # roll about the palm normal x: y' = cos y + sin z, z' = -sin y + cos z
    cr, sr = jnp.cos(roll), jnp.sin(roll)
    y, z = cr * y + sr * z, -sr * y + cr * z
    return palm, jnp.stack([x, y, z], axis=1)


def random_angles(key: jax.Array, shape=()):
    """Training start poses: (latitude, longitude, radius, roll), as the predecessor draws them
    (a ~ U[0, 1]^3, R ~ 20 cm x U[0.95, 1.05]) but read in this module's angles."""
    k0, k1, k2, k3 = jax.random.split(key, 4)
    latitude = jax.random.uniform(k0, shape) * jnp.pi / 2
    longitude = jax.random.uniform(k1, shape, minval=-jnp.pi, maxval=jnp.pi)
    radius = RADIUS * jax.random.uniform(k2, shape, minval=0.95, maxval=1.05)
    roll = -jax.random.uniform(k3, shape) * jnp.pi / 6
    return latitude, longitude, radius, roll


def joint_noise(key: jax.Array, rest: jax.Array, low: jax.Array, high: jax.Array) -> jax.Array:
    """Rest joint targets perturbed as the predecessor's clip(N(0, 1) / 10, -1, 1), read as a
    fraction of each joint's half range, and clipped to the range."""
    noise = jnp.clip(jax.random.normal(key, rest.shape) / 10.0, -1.0, 1.0)
    return jnp.clip(rest + noise * 0.5 * (high - low), low, high)
