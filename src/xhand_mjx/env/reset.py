"""Start states (docs/method.md §5.1): the objects settled once on the floor, then per episode
the hand placed on its start pose and raised along +z until it clears the scene.

The clearance search asks, for every height in `raise_step` steps up to `raise_max`, the
smallest gap between the hand and the scene (object at its settled pose, floor), and takes
the lowest height with a gap of at least `clearance` (EnvConfig). `reset_where` starts new
training episodes in the envs whose episode ended."""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from xhand_mjx.env import physics_data, poses
from xhand_mjx.env.rotations import mat_to_quat, quat_mul, quat_to_mat
from xhand_mjx.env.scene import ObjectBody, PhysicsConfig, compile_scene, env_model
from xhand_mjx.env.state import EnvConfig, EnvState, Library, Obs
from xhand_mjx.geometry.hand_distance import BOX, hand_sdf, pose_primitives
from xhand_mjx.geometry.scene_distance import ScenePose, scene_sdf
from xhand_mjx.hands.hand import Hand
from xhand_mjx.mjx_import import mjx
from xhand_mjx.objects.sdf import library_grid

if TYPE_CHECKING:
    from xhand_mjx.env.core import GraspEnv

RESET_CHUNK = 256  # envs reset at once (a batch that is a multiple of it is reset in chunks)


def settle_objects(
    hand: Hand, bodies: list[ObjectBody], physics: PhysicsConfig, seconds: float, hand_qadr: int, obj_qadr: int
) -> np.ndarray:
    """Each object dropped onto the floor for `seconds` in C MuJoCo with the hand parked 1 m up,
    then re-centred at x = y = 0 (docs/method.md §5.1): (B, 7) free-joint poses, world frame."""
    out = []
    for body in bodies:
        m = compile_scene(hand, body, physics)
        d = mujoco.MjData(m)
        d.qpos[hand_qadr + 2] += 1.0
        d.mocap_pos[0, 2] += 1.0
        d.qpos[obj_qadr + 2] += 0.005
        for _ in range(round(seconds / m.opt.timestep)):
            mujoco.mj_step(m, d)
        q = d.qpos[obj_qadr : obj_qadr + 7].copy()
        q[:2] = 0.0
        out.append(q)
    return np.array(out)


def place_hand(qpos, palm, rot, root_rest: np.ndarray, hand_qadr: int):
    """qpos with the hand's root at the pose that puts the palm frame at (palm (3,), rot (3, 3),
    world), and the matching mocap (pos (1, 3), quat (1, 4)); `root_rest` (7,) is the root pose
    in the palm frame."""
    root_pos = palm + rot @ jnp.asarray(root_rest[:3])
    quat = mat_to_quat(rot)
    root_quat = quat_mul(quat, jnp.asarray(root_rest[3:]))
    a = hand_qadr
    qpos = qpos.at[a : a + 3].set(root_pos).at[a + 3 : a + 7].set(root_quat)
    return qpos, palm[None], quat[None]


def set_fingers(qpos, ctrl, act_to_qpos: np.ndarray):
    """Finger joints (leaders and followers) at the given actuator targets (`act_to_qpos`
    (nq, nu): actions.coupling_maps)."""
    act = jnp.asarray(act_to_qpos)
    touched = jnp.asarray(np.any(act_to_qpos != 0, axis=1))
    return jnp.where(touched, act @ ctrl, qpos)


def primitive_samples(prims, prim_pos, prim_rot, per_axis: int = 5):
    """Sample points of each hand primitive with the radius of a ball about them inside it:
    sphere centres (r), capsule axis points (r), a grid of box points through the box (radius
    0; a face can dip between its grid points, which the object-side samples of `clearance`
    catch where the object has a corner). Returns world points (P, 3) and radii (P,)."""
    t = jnp.linspace(-1.0, 1.0, per_axis)
    grid = jnp.stack(jnp.meshgrid(t, t, t, indexing="ij"), axis=-1).reshape(-1, 3)  # (per_axis^3, 3)
    kind, size = prims.kind, prims.size  # (G,), (G, 3)

    axis_pts = jnp.stack([jnp.zeros_like(t), jnp.zeros_like(t), t], axis=-1)  # along local z
    local_cap = axis_pts[None] * size[:, None, 1:2]  # (G, per_axis, 3), capsule half length
    local_box = grid[None] * size[:, None, :]  # (G, per_axis^3, 3)
    local = jnp.where(
        (kind == BOX)[:, None, None],
        local_box,
        jnp.pad(local_cap, ((0, 0), (0, grid.shape[0] - per_axis), (0, 0)), mode="edge"),
    )
    radius = jnp.where(kind == BOX, 0.0, size[:, 0])  # spheres and capsules: r
    world = prim_pos[:, None] + jnp.einsum("gij,gpj->gpi", prim_rot, local)
    return world.reshape(-1, 3), jnp.repeat(radius, grid.shape[0])


def clearance(prims, library: Library, obj: jax.Array, prim_pos, prim_rot, lift: jax.Array) -> jax.Array:
    """The smallest gap (m, negative = penetration) between the hand (primitives `prims` at
    prim_pos, prim_rot, world), raised by `lift` (...), and the scene (object at its settled
    pose, floor): object surface samples against the hand's primitives, hand primitive samples
    against the object SDF, and the lowest hand point against the floor."""
    q = library.settled_qpos[obj]
    obj_pos, obj_rot = q[:3], quat_to_mat(q[3:])
    surface = library.surface[obj] @ obj_rot.T + obj_pos  # world (S, 3)
    shift = jnp.stack([jnp.zeros_like(lift), jnp.zeros_like(lift), lift], axis=-1)  # (..., 3)
    d_hand = hand_sdf(prims, prim_pos, prim_rot, surface[None] - shift[..., None, :])[0]
    samples, radius = primitive_samples(prims, prim_pos, prim_rot)  # (P, 3), (P,)
    scene = ScenePose(sdf=library_grid(library.sdf, obj), obj_pos=obj_pos, obj_rot=obj_rot, floor_z=jnp.float32(0.0))
    d_obj = scene_sdf(scene, samples[None] + shift[..., None, :]) - radius
    return jnp.minimum(jnp.min(d_hand, axis=-1), jnp.min(d_obj, axis=-1))


def clear_lift(prims, library: Library, obj: jax.Array, prim_pos, prim_rot, config: EnvConfig):
    """The clearance search: the lowest of the heights 0, raise_step, .. raise_max (m, along
    +z) that clears the scene by `config.clearance`, else raise_max; and whether one did."""
    lifts = jnp.arange(0.0, config.raise_max + 1e-9, config.raise_step)
    gaps = clearance(prims, library, obj, prim_pos, prim_rot, lifts)
    clear = gaps >= config.clearance
    return jnp.where(jnp.any(clear), lifts[jnp.argmax(clear)], lifts[-1]), jnp.any(clear)


def reset_batch(env: GraspEnv, library: Library, key, obj, latitude, longitude, radius, roll, joint_noise: bool):
    """Start states of a batch of envs (E,) (GraspEnv.reset): reset_one's start poses vmapped,
    in chunks of RESET_CHUNK envs when E is a larger multiple of it, then the batch's physics
    data at once (`start_data`). Returns (mjx.Data batched, info)."""
    n = obj.shape[0]
    keys = jax.random.split(key, n)
    bcast = lambda x: jnp.broadcast_to(jnp.asarray(x, jnp.float32), (n,))
    # in chunks of 256 envs: the clearance test of 61 heights x 512 object points x the
    # hand's primitives asked for 103 GiB at 4096 envs at once
    args = (keys, obj, bcast(latitude), bcast(longitude), bcast(radius), bcast(roll))
    chunk = RESET_CHUNK
    if n <= chunk or n % chunk:
        start, info = jax.vmap(lambda *a: reset_one(env, library, *a, joint_noise, n))(*args)
    else:
        batched = jax.vmap(lambda *a: reset_one(env, library, *a, joint_noise, chunk))
        split = lambda x: x.reshape((n // chunk, chunk) + x.shape[1:])
        out = jax.lax.map(lambda a: batched(*a), jax.tree.map(split, args))
        start, info = jax.tree.map(lambda x: x.reshape((n,) + x.shape[2:]), out)
    return start_data(env, library, obj, *start), info


# MJX's kinematics as one jitted function: reset_one and start_data call it on the same shapes,
# and JAX traces it once for both (a trace of MJX's kinematics takes seconds)
_kinematics = jax.jit(mjx.kinematics)


def _template(env: GraspEnv, model, envs: int):
    """One env's empty physics data for a vmap over `envs` envs (env.physics_data.template)."""
    p = env.config.physics
    return physics_data.template(p.impl, env.scene.mj_model, model, envs, p.contacts_per_env, p.constraints_per_env)


def reset_one(env: GraspEnv, library: Library, key, obj, latitude, longitude, radius, roll, joint_noise: bool, envs):
    """The start pose of one env (GraspEnv.reset), in a vmap over `envs` envs: (qpos, ctrl,
    mocap_pos, mocap_quat) and its info dict."""
    model = env_model(library.model, env.scene.per_object, obj)
    settled = library.settled_qpos[obj]
    qpos = model.qpos0.at[env.obj_qadr : env.obj_qadr + 7].set(settled)
    # the object's centre: its centre of mass (the object frame's origin), settled
    palm, rot = poses.palm_pose(settled[:3], latitude, longitude, radius, roll)
    ctrl = jnp.asarray(env.rest_ctrl)
    if joint_noise:
        ctrl = poses.joint_noise(key, ctrl, jnp.asarray(env.act_lo), jnp.asarray(env.act_hi))
    qpos = set_fingers(qpos, ctrl, env.act_to_qpos)
    qpos, mocap_pos, mocap_quat = place_hand(qpos, palm, rot, env.root_rest, env.hand_qadr)
    data = _template(env, model, envs).replace(qpos=qpos, ctrl=ctrl, mocap_pos=mocap_pos, mocap_quat=mocap_quat)
    data = _kinematics(model, data)
    prim_pos, prim_rot = pose_primitives(env.prims, data.geom_xpos, data.geom_xmat)
    lift, clear = clear_lift(env.prims, library, obj, prim_pos, prim_rot, env.config)
    up = jnp.array([0.0, 0.0, 1.0]) * lift
    qpos, mocap_pos, mocap_quat = place_hand(qpos, palm + up, rot, env.root_rest, env.hand_qadr)
    return (qpos, ctrl, mocap_pos, mocap_quat), {"lift": lift, "raised": lift > 0, "clear": clear, "palm_target": palm}


def start_data(env: GraspEnv, library: Library, obj, qpos, ctrl, mocap_pos, mocap_quat):
    """The batch's physics data (E envs) at the given poses: positions and the frames the IK
    Jacobians read (cdof, subtree_com); the first physics step computes the rest (a full
    forward here would compile the contact solver a second time for nothing)."""
    n = obj.shape[0]

    def one(model, qpos, ctrl, mocap_pos, mocap_quat):
        data = _template(env, model, n).replace(qpos=qpos, ctrl=ctrl, mocap_pos=mocap_pos, mocap_quat=mocap_quat)
        return mjx.com_pos(model, _kinematics(model, data))

    models = env_model(library.model, env.scene.per_object, obj)
    return jax.vmap(one, in_axes=(env.scene.model_axes, 0, 0, 0, 0))(models, qpos, ctrl, mocap_pos, mocap_quat)


def reset_where(
    env: GraspEnv,
    library: Library,
    state: EnvState,
    obs: Obs,
    mask: jax.Array,
    key: jax.Array,
    capacity: int | None = None,
):
    """Envs where `mask` (E,) is True start a new training episode (same object, a random
    start pose, `poses.random_angles`); the others are left bit-identical. With `capacity`
    (static), at most that many of them (the lowest indices) are reset, on a gathered batch
    of that fixed size, so a step where a few episodes end does not pay for resetting (and
    observing) all E envs; the others stay as they are for a later call (as lift.q1_batch).
    A call where no env is masked skips the reset (a cond): most steps of a small batch."""
    return jax.lax.cond(
        jnp.any(mask),
        lambda: _reset_masked(env, library, state, obs, mask, key, capacity),
        lambda: (state, obs),
    )


def _reset_masked(env: GraspEnv, library: Library, state: EnvState, obs: Obs, mask, key, capacity: int | None):
    n = mask.shape[0]
    if capacity is None or capacity >= n:
        lat, lon, radius, roll = poses.random_angles(key, mask.shape)
        fresh, fresh_obs = env.init(library, jax.random.fold_in(key, 1), state.obj, lat, lon, radius, roll)

        def pick(new, old):
            m = mask.reshape(mask.shape + (1,) * (new.ndim - 1))
            return jnp.where(m, new, old).astype(old.dtype)  # (the cond's branches agree in type)

        # the physics data through physics_data.where: Warp's shared contact buffer has no env axis
        merged = jax.tree.map(pick, fresh.replace(data=None), state.replace(data=None))
        data = physics_data.where(mask, fresh.data, state.data)
        return merged.replace(data=data), jax.tree.map(pick, fresh_obs, obs)
    chosen = mask & (jnp.cumsum(mask) <= capacity)
    index = jnp.nonzero(chosen, size=capacity, fill_value=n)[0]  # n: an empty slot
    lat, lon, radius, roll = poses.random_angles(key, (capacity,))
    fresh, fresh_obs = env.init(
        library, jax.random.fold_in(key, 1), state.obj[jnp.minimum(index, n - 1)], lat, lon, radius, roll
    )

    def put(new, old):
        return old.at[index].set(new.astype(old.dtype), mode="drop")

    merged = jax.tree.map(put, fresh.replace(data=None), state.replace(data=None))
    slot = jnp.full(n, capacity).at[index].set(jnp.arange(capacity), mode="drop")  # env -> its fresh row
    fresh_data = fresh.data[jnp.minimum(slot, capacity - 1)]  # (a Warp Data keeps its shared contact rows)
    data = physics_data.where(slot < capacity, fresh_data, state.data)
    return merged.replace(data=data), jax.tree.map(put, fresh_obs, obs)
