"""Distance from points to the scene: the object (its SDF grid, posed) and the floor plane.

The scene of a grasping env is one object and a horizontal floor. The object's distance comes
from its SDF grid in the object frame (`objects.sdf.query`), so world points are moved into the
object frame by the object's pose and the gradient is rotated back. The floor is the plane
z = floor_z (world), solid below.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

from xhand_mjx.geometry.frames import to_local
from xhand_mjx.objects.sdf import SdfGrid, query, query_distance


@flax.struct.dataclass
class ScenePose:
    """Where the scene is: object SDF grid (object frame), the object's pose in the world
    (`obj_pos` (3,), `obj_rot` (3, 3), columns = object axes in world) and the floor height."""

    sdf: SdfGrid
    obj_pos: jax.Array
    obj_rot: jax.Array
    floor_z: jax.Array


@flax.struct.dataclass
class SceneDistance:
    """Per point: signed distance `dist` (m, negative inside), `toward` (unit, from the point to
    the nearest scene surface point), `normal` (unit outward normal there) and `is_object`
    (True when the object is nearer than the floor)."""

    dist: jax.Array
    toward: jax.Array
    normal: jax.Array
    is_object: jax.Array


def _to_object(scene: ScenePose, points: jax.Array) -> jax.Array:
    """World points (..., 3) in the object frame, R^T (p - x) (elementwise, not a dot)."""
    return to_local(points - scene.obj_pos, scene.obj_rot)


def object_sdf(scene: ScenePose, points: jax.Array):
    """Object signed distance (...) and unit outward gradient (..., 3) at world points (..., 3)."""
    dist, grad_local = query(scene.sdf, _to_object(scene, points))
    return dist, jnp.sum(scene.obj_rot * grad_local[..., None, :], axis=-1)  # R g


def scene_sdf(scene: ScenePose, points: jax.Array) -> jax.Array:
    """min(object, floor) signed distance (...) at world points (..., 3): the same values as
    `scene_distance(...).dist` without the directions (the IBS grid pass needs only these)."""
    return jnp.minimum(query_distance(scene.sdf, _to_object(scene, points)), points[..., 2] - scene.floor_z)


def scene_distance(scene: ScenePose, points: jax.Array) -> SceneDistance:
    """The full SceneDistance at world points (..., 3)."""
    d_obj, n_obj = object_sdf(scene, points)
    d_floor = points[..., 2] - scene.floor_z
    is_object = d_obj <= d_floor
    up = jnp.broadcast_to(jnp.array([0.0, 0.0, 1.0], points.dtype), n_obj.shape)
    dist = jnp.where(is_object, d_obj, d_floor)
    normal = jnp.where(is_object[..., None], n_obj, up)
    toward = jnp.where((dist >= 0)[..., None], -normal, normal)
    return SceneDistance(dist=dist, toward=toward, normal=normal, is_object=is_object)
