"""The batched grasping environment: reset, observe, act (docs/method.md §4, §5, §8).

Everything that runs per step is a pure jitted function of arrays; `GraspEnv` holds only the
static side (the scene, index tables, configs) and the device arrays of the object library.

Frames: world z is up, the floor is z = 0, the object rests near the origin. The policy acts
and observes in the hand's canonical palm frame (mapping.py: x = palm normal, y = toward the
thumb), so one action means the same motion for every hand.

One decision step (docs/method.md §8.2) is 5/120 s of simulated time:
  1. the action (all entries in [-1, 1]) is scaled by `ActionConfig`: wrist translation and
     rotation deltas (palm frame), per finger a middle-phalanx and a fingertip keypoint
     displacement (palm frame; the middle one moves the tip too) and the stop value a_s;
  2. the adapter turns keypoint displacements into joint-target changes (`ik_adapter`: damped
     least squares on MJX Jacobians), clipped to +-joint_step and to the joint ranges;
  3. the wrist target (the mocap body the hand is welded to) moves there in equal parts over
     the physics substeps while the finger position actuators track their new targets. The
     target starts no farther than `max_lead` from the palm and stays above the floor, so a
     palm blocked by the floor or the object is not pressed ever harder (`bounded_target`).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import trimesh

from xhand_mjx.env import poses
from xhand_mjx.env.lift import (
    CLOSE,
    DONE,
    HOLD,
    LIFT,
    REACH,
    SQUEEZE,
    WAIT_Q1,
    LiftConfig,
    closing_table,
    lift_rise,
    touching_bodies,
)
from xhand_mjx.env.rewards import (
    RewardConfig,
    reaching_reward,
    step_grasp_reward,
    terminal_grasp_reward,
    termination,
    time_limit,
)
from xhand_mjx.env.scene import (
    LIFT_PHYSICS,
    ObjectBody,
    PhysicsConfig,
    Scene,
    build_scene,
    compile_scene,
    env_model,
    object_bodies,
)
from xhand_mjx.geometry.hand_distance import (
    BOX,
    SLOTS,
    hand_sdf,
    make_hand_primitives,
    pose_primitives,
)
from xhand_mjx.geometry.ibs import HandPose, IbsConfig, sample_ibs
from xhand_mjx.geometry.q1 import q1
from xhand_mjx.geometry.scene_distance import ScenePose, scene_sdf
from xhand_mjx.hands.hand import Hand
from xhand_mjx.mjx_import import mjx
from xhand_mjx.objects.prepare import PreparedObject
from xhand_mjx.objects.sdf import grid_library, library_grid
from xhand_mjx.objects.sdf import query as sdf_query

FINGER_SLOTS = SLOTS[1:]  # pinky .. thumb: the action's finger order
RESET_CHUNK = 256  # envs reset at once (a batch that is a multiple of it is reset in chunks)
ACTION_DIM = 3 + 3 + 6 * len(FINGER_SLOTS) + 1  # wrist translation, rotation, keypoints, a_s


@dataclasses.dataclass(frozen=True)
class ActionConfig:
    """Per-step action ranges (docs/method.md §8.1: the supplement's values as written)."""

    translation: float = 0.025  # m, wrist translation per step (the predecessor's: 0.0025)
    rotation: float = 0.025  # rad, wrist rotation per step
    keypoint: float = 0.004  # m, keypoint displacement per step
    joint_step: float = 0.025  # rad, joint-target change per step (after the adapter)
    ik_damping: float = 0.01  # m, damped-least-squares lambda of the IK adapter
    # The wrist target leads the palm by at most this at the start of a step (m, rad). Free motion
    # leads by less (about 21 mm at the full 2.5 cm on all three axes, the weld's lag) and is
    # unchanged; a blocked palm no longer winds its target up step after step (the weld would
    # press with the whole wound-up distance: random wrist actions drove the palm 5-7 cm under
    # the floor and the hand or object past max_speed).
    max_lead: float = 0.03
    max_lead_rotation: float = 0.05
    min_palm_z: float = 0.0  # m, the wrist target's palm centre stays at or above the floor


PREDECESSOR_ACTIONS = ActionConfig(translation=0.0025)  # the predecessor's +-2.5 mm preset


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    physics: PhysicsConfig = PhysicsConfig()
    # N = 1024 points by default (the paper used 4096): the policy's point encoders cost
    # scales with N; the counts the rewards read come from all cells whatever N is.
    ibs: IbsConfig = IbsConfig(n_points=1024, max_cells=2048)
    actions: ActionConfig = ActionConfig()
    rewards: RewardConfig = RewardConfig()
    lift: LiftConfig = LiftConfig()
    raise_step: float = 0.005  # m, start poses in penetration rise in steps of this ...
    raise_max: float = 0.30  # ... up to this
    clearance: float = 0.002  # m, wanted gap between the start pose and the scene
    surface_samples: int = 512  # object surface points for the start-pose clearance test
    settle_seconds: float = 0.6  # the object drops onto the floor before any episode
    max_speed: float = 50.0  # m/s or rad/s: a joint or body faster than this has exploded
    max_drift: float = 1.5  # m: an object this far from its start has left the scene


def train_env_config(points: int = 1024, physics: PhysicsConfig | None = None) -> EnvConfig:
    """The env config of `xhand train` and `xhand evaluate`: the defaults with N = `points` IBS
    points (the cell capacity at least N), under the lift physics the scripted experts were
    measured with (env.scene.LIFT_PHYSICS: impratio 10) or the given `physics`."""
    cfg = EnvConfig(physics=LIFT_PHYSICS if physics is None else physics)
    return dataclasses.replace(
        cfg, ibs=dataclasses.replace(cfg.ibs, n_points=points, max_cells=max(points, cfg.ibs.max_cells))
    )


@flax.struct.dataclass
class Library:
    """Device arrays of the object library (leading axis B = objects)."""

    model: mjx.Model  # scene model with per-object leaves (env.scene)
    sdf: object  # SdfGrid library (objects.sdf.grid_library)
    settled_qpos: jax.Array  # (B, 7) object free-joint pose after settling, re-centred at x = y = 0
    surface: jax.Array  # (B, S, 3) object-frame surface samples (start-pose clearance)


@flax.struct.dataclass
class EnvState:
    """Per-env state between decision steps (leading axis = envs)."""

    data: object  # mjx.Data
    obj: jax.Array  # (E,) object index into the library
    steps: jax.Array  # (E,) decision steps taken this episode
    key: jax.Array  # (E, 2) per-env PRNG keys
    obj_start: jax.Array  # (E, 3) the object's position at the episode start
    raised: jax.Array  # (E,) the start pose was raised clear of the scene
    # the lift test (env.lift)
    phase: jax.Array  # (E,) int: lift.REACH .. lift.DONE
    phase_steps: jax.Array  # (E,) decision steps spent in the current phase
    stopped: jax.Array  # (E, nu) bool: flexion joints stopped by a contact while closing
    contact_joint: jax.Array  # (E, nu) bool: joints of links that touched the object
    q1: jax.Array  # (E,) Q1 of the hand pose at the stop (0 until computed)
    lift_z0: jax.Array  # (E,) the object's height when the lift began
    length: jax.Array  # (E,) decision steps of the policy's episode (set at the stop)
    success: jax.Array  # (E,) bool: the lift test succeeded (set when it ends)


@flax.struct.dataclass
class Obs:
    """What the policy sees (per env; palm frame, metres)."""

    ibs: object  # geometry.ibs.Ibs
    keypoints: jax.Array  # (2 + 2 * 5, 3) palm root, palm centre, (middle, tip) per finger slot
    keypoint_mask: jax.Array  # (12,) False for absent fingers
    joints: jax.Array  # (nu,) actuated joint angles, rad
    up: jax.Array  # (3,) world up in the palm frame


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


def coupling_maps(m: mujoco.MjModel, couplings: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """(nv, nu) joint velocities per unit actuator change, and (nq, nu) the same for qpos
    (couplings, the sidecar's: a follower joint moves `ratio` times its leader)."""
    to_dof = np.zeros((m.nv, m.nu), np.float32)
    to_qpos = np.zeros((m.nq, m.nu), np.float32)
    act_of_joint = {int(j): a for a, j in enumerate(m.actuator_trnid[:, 0])}
    for a, j in enumerate(m.actuator_trnid[:, 0]):
        to_dof[m.jnt_dofadr[j], a] = 1.0
        to_qpos[m.jnt_qposadr[j], a] = 1.0
    for c in couplings:
        follower, leader = m.joint(c["joint"]).id, m.joint(c["leader"]).id
        a = act_of_joint[leader]
        to_dof[m.jnt_dofadr[follower], a] = c["ratio"]
        to_qpos[m.jnt_qposadr[follower], a] = c["ratio"]
    return to_dof, to_qpos


def keypoint_sites(m: mujoco.MjModel, hand: Hand) -> tuple[np.ndarray, np.ndarray]:
    """Site ids (12,) of the keypoints by slot: palm root, palm centre, then (middle, tip) for
    each finger slot pinky .. thumb (an absent finger's rows point at the palm centre), and
    the mask (12,) of the present ones."""
    fingers = {f["type"]: f for f in hand.fingers}
    sites, mask = ["kp_palm_root", "kp_palm_centre"], [True, True]
    for slot in FINGER_SLOTS:
        f = fingers.get(slot)
        sites += [f["middle_site"], f["tip_site"]] if f else ["kp_palm_centre"] * 2
        mask += [f is not None] * 2
    return np.array([m.site(s).id for s in sites], np.int32), np.array(mask)


class GraspEnv:
    """The grasping environment of one hand over an object set.

    Build once (compiles MuJoCo models, settles every object with C MuJoCo, puts the library
    on the device); then `reset`, `observe` and `step` are pure functions to jit and vmap-free:
    each takes and returns batched pytrees (leading axis = envs).
    """

    def __init__(self, hand: Hand, objects: list[PreparedObject], config: EnvConfig = EnvConfig()):
        self.hand, self.config = hand, config
        if not objects or not all(isinstance(o, PreparedObject) for o in objects):
            raise TypeError("GraspEnv needs a non-empty list of PreparedObject (objects.prepare)")
        self.names = tuple(o.name for o in objects)
        meshes = [(o.vertices, o.faces) for o in objects]
        grids = [o.sdf for o in objects]
        self.bodies = bodies = object_bodies(objects, config.physics.hull_budget)
        self.scene: Scene = build_scene(hand, bodies, config.physics)
        m = self.scene.mj_model
        self.prims = make_hand_primitives(_SceneHand(hand, m))
        side = hand.sidecar
        self.hand_qadr = int(m.joint("hand_free").qposadr[0])
        self.obj_qadr = int(m.joint("object_free").qposadr[0])
        self.obj_body = m.body("object").id
        self.palm_body = m.body(side["palm_frame_body"]).id
        self.palm_site = m.site("kp_palm_centre").id
        self.root_rest = np.array(m.qpos0[self.hand_qadr : self.hand_qadr + 7])  # root pose in the palm frame
        # the joint range (the policy's targets); the actuators take `target_margin` more
        margin = config.physics.target_margin
        self.act_lo, self.act_hi = (np.asarray(x, np.float32) for x in (m.actuator_ctrlrange.T + [[margin], [-margin]]))
        self.act_qadr = np.asarray(m.jnt_qposadr[m.actuator_trnid[:, 0]], np.int32)
        self.rest_ctrl = np.asarray(self._rest_ctrl(m), np.float32)
        self.act_to_dof, self.act_to_qpos = coupling_maps(m, hand.sidecar["couplings"])
        self.closing = closing_table(m, side, config.lift)
        self.kp_sites, self.kp_mask = keypoint_sites(m, hand)
        self.kp_bodies = np.asarray(m.site_bodyid[self.kp_sites], np.int32)
        points = side["contact_points"]  # virtual contact points (GraspIt-style), body frames
        self.cp_body = np.array([m.body(c["body"]).id for c in points], np.int32)
        self.cp_pos = np.array([c["pos"] for c in points], np.float32)
        surface = np.stack(
            [
                trimesh.sample.sample_surface(trimesh.Trimesh(v, f, process=False), config.surface_samples, seed=k)[0]
                for k, (v, f) in enumerate(meshes)
            ]
        )
        # the compiled init and step every caller shares (evaluation, training, tests): one
        # compile per batch size
        self.jit_init = jax.jit(self.init, static_argnames=("joint_noise",))
        self.jit_step = jax.jit(self.step)
        self.library = Library(
            model=self.scene.model,
            sdf=grid_library(grids),
            settled_qpos=jnp.asarray(self._settle(bodies), jnp.float32),
            surface=jnp.asarray(surface, jnp.float32),
        )

    # --- static set-up ---------------------------------------------------------------------

    def _rest_ctrl(self, m: mujoco.MjModel) -> np.ndarray:
        key = m.key("rest").id
        qpos = m.key_qpos[key]
        margin = self.config.physics.target_margin
        lo, hi = m.actuator_ctrlrange.T + [[margin], [-margin]]
        return np.clip([qpos[m.jnt_qposadr[j]] for j in m.actuator_trnid[:, 0]], lo, hi)

    def _settle(self, bodies: list[ObjectBody]) -> np.ndarray:
        """Each object dropped onto the floor in C MuJoCo with the hand parked 1 m up, then
        re-centred at x = y = 0 (docs/method.md §5.1): (B, 7) free-joint poses."""
        out = []
        for body in bodies:
            m = compile_scene(self.hand, body, self.config.physics)
            d = mujoco.MjData(m)
            d.qpos[self.hand_qadr + 2] += 1.0
            d.mocap_pos[0, 2] += 1.0
            d.qpos[self.obj_qadr + 2] += 0.005
            for _ in range(round(self.config.settle_seconds / m.opt.timestep)):
                mujoco.mj_step(m, d)
            q = d.qpos[self.obj_qadr : self.obj_qadr + 7].copy()
            q[:2] = 0.0
            out.append(q)
        return np.array(out)

    # --- reset ---------------------------------------------------------------------------

    def place_hand(self, qpos, palm, rot):
        """qpos with the hand's root at the pose that puts the palm frame at (palm (3,), rot (3, 3)),
        and the matching mocap (pos (1, 3), quat (1, 4))."""
        root_pos = palm + rot @ jnp.asarray(self.root_rest[:3])
        quat = mat_to_quat(rot)
        root_quat = quat_mul(quat, jnp.asarray(self.root_rest[3:]))
        a = self.hand_qadr
        qpos = qpos.at[a : a + 3].set(root_pos).at[a + 3 : a + 7].set(root_quat)
        return qpos, palm[None], quat[None]

    def clearance(self, library: Library, obj: jax.Array, prim_pos, prim_rot, lift: jax.Array) -> jax.Array:
        """The smallest gap (m, negative = penetration) between the hand, raised by `lift` (...),
        and the scene (object at its settled pose, floor): object surface samples against the
        hand's primitives, hand primitive samples against the object SDF, and the lowest hand
        point against the floor."""
        q = library.settled_qpos[obj]
        obj_pos, obj_rot = q[:3], quat_to_mat(q[3:])
        surface = library.surface[obj] @ obj_rot.T + obj_pos  # world (S, 3)
        shift = jnp.stack([jnp.zeros_like(lift), jnp.zeros_like(lift), lift], axis=-1)  # (..., 3)
        d_hand = hand_sdf(self.prims, prim_pos, prim_rot, surface[None] - shift[..., None, :])[0]
        samples, radius = _primitive_samples(self.prims, prim_pos, prim_rot)  # (P, 3), (P,)
        scene = ScenePose(
            sdf=library_grid(library.sdf, obj), obj_pos=obj_pos, obj_rot=obj_rot, floor_z=jnp.float32(0.0)
        )
        d_obj = scene_sdf(scene, samples[None] + shift[..., None, :]) - radius
        return jnp.minimum(jnp.min(d_hand, axis=-1), jnp.min(d_obj, axis=-1))

    def reset(
        self,
        library: Library,
        key: jax.Array,
        obj: jax.Array,
        latitude,
        longitude,
        radius=poses.RADIUS,
        roll=0.0,
        joint_noise: bool = True,
    ):
        """Start states of a batch of envs (E,): object `obj` settled, the palm on the sphere of
        `radius` about the object's centre at (latitude, longitude), facing it, thumb up, turned
        by `roll` about the palm normal; finger targets at rest (+ the predecessor's noise).
        A pose whose hand would touch the scene is raised along +z until clear (`raised`).
        Returns (mjx.Data batched, info dict)."""
        n = obj.shape[0]
        keys = jax.random.split(key, n)
        bcast = lambda x: jnp.broadcast_to(jnp.asarray(x, jnp.float32), (n,))
        # in chunks of 256 envs: the clearance test of 61 heights x 512 object points x the
        # hand's primitives asked for 103 GiB at 4096 envs at once
        args = (keys, obj, bcast(latitude), bcast(longitude), bcast(radius), bcast(roll))
        batched = jax.vmap(lambda *a: self._reset_one(library, *a, joint_noise))
        chunk = RESET_CHUNK
        if n <= chunk or n % chunk:
            return batched(*args)
        split = lambda x: x.reshape((n // chunk, chunk) + x.shape[1:])
        out = jax.lax.map(lambda a: batched(*a), jax.tree.map(split, args))
        return jax.tree.map(lambda x: x.reshape((n,) + x.shape[2:]), out)

    def _reset_one(self, library, key, obj, latitude, longitude, radius, roll, joint_noise):
        model = env_model(library.model, self.scene.per_object, obj)
        settled = library.settled_qpos[obj]
        qpos = model.qpos0.at[self.obj_qadr : self.obj_qadr + 7].set(settled)
        # the object's centre: its centre of mass (the object frame's origin), settled
        palm, rot = poses.palm_pose(settled[:3], latitude, longitude, radius, roll)
        ctrl = jnp.asarray(self.rest_ctrl)
        if joint_noise:
            ctrl = poses.joint_noise(key, ctrl, jnp.asarray(self.act_lo), jnp.asarray(self.act_hi))
        qpos = self._set_fingers(qpos, ctrl)
        qpos, mocap_pos, mocap_quat = self.place_hand(qpos, palm, rot)
        data = mjx.make_data(model, impl="jax").replace(
            qpos=qpos, ctrl=ctrl, mocap_pos=mocap_pos, mocap_quat=mocap_quat
        )
        data = mjx.kinematics(model, data)
        prim_pos, prim_rot = pose_primitives(self.prims, data.geom_xpos, data.geom_xmat)
        cfg = self.config
        lifts = jnp.arange(0.0, cfg.raise_max + 1e-9, cfg.raise_step)
        gaps = self.clearance(library, obj, prim_pos, prim_rot, lifts)
        clear = gaps >= cfg.clearance
        lift = jnp.where(jnp.any(clear), lifts[jnp.argmax(clear)], lifts[-1])
        up = jnp.array([0.0, 0.0, 1.0]) * lift
        qpos, mocap_pos, mocap_quat = self.place_hand(qpos, palm + up, rot)
        # positions and the frames the IK Jacobians read (cdof, subtree_com); the first
        # physics step computes the rest (a full forward here would compile the contact
        # solver a second time for nothing)
        data = mjx.com_pos(
            model, mjx.kinematics(model, data.replace(qpos=qpos, mocap_pos=mocap_pos, mocap_quat=mocap_quat))
        )
        return data, {"lift": lift, "raised": lift > 0, "clear": jnp.any(clear), "palm_target": palm}

    def _set_fingers(self, qpos, ctrl):
        """Finger joints (leaders and followers) at the given actuator targets."""
        act = jnp.asarray(self.act_to_qpos)
        touched = jnp.asarray(np.any(self.act_to_qpos != 0, axis=1))
        return jnp.where(touched, act @ ctrl, qpos)

    # --- observation ---------------------------------------------------------------------

    def hand_pose(self, data) -> HandPose:
        prim_pos, prim_rot = pose_primitives(self.prims, data.geom_xpos, data.geom_xmat)
        return HandPose(
            prim_pos=prim_pos,
            prim_rot=prim_rot,
            palm_centre=data.site_xpos[self.palm_site],
            palm_rot=data.xmat[self.palm_body].reshape(3, 3),
        )

    def object_pose(self, library: Library, obj, data) -> ScenePose:
        return ScenePose(
            sdf=library_grid(library.sdf, obj),
            obj_pos=data.xpos[self.obj_body],
            obj_rot=data.xmat[self.obj_body].reshape(3, 3),
            floor_z=jnp.float32(0.0),
        )

    # --- acting ---------------------------------------------------------------------------

    def split_action(self, action: jax.Array) -> dict:
        """An action (ACTION_DIM,) in [-1, 1] as scaled parts, palm frame: wrist translation
        (3,) m, wrist rotation vector (3,) rad, keypoint displacements (5, 2, 3) m (pinky ..
        thumb; middle, tip) and the stop value a_s."""
        a = jnp.clip(action, -1.0, 1.0)
        c = self.config.actions
        return {
            "translation": a[0:3] * c.translation,
            "rotation": a[3:6] * c.rotation,
            "keypoints": a[6:36].reshape(len(FINGER_SLOTS), 2, 3) * c.keypoint,
            "stop": a[36],
        }

    def ik_adapter(self, model, data, keypoints_palm: jax.Array) -> jax.Array:
        """Joint-target changes (nu,) that move the finger keypoints by the given palm-frame
        displacements (5, 2, 3) (the middle one moves the tip too): damped least squares on
        the MJX Jacobians of the keypoint sites w.r.t. the actuated joints (couplings
        included), clipped to +-joint_step. Absent fingers ask for nothing."""
        rot = data.xmat[self.palm_body].reshape(3, 3)
        mid, tip = keypoints_palm[:, 0], keypoints_palm[:, 0] + keypoints_palm[:, 1]
        want = jnp.stack([mid, tip], axis=1).reshape(-1, 3) @ rot.T  # world, (10, 3)
        sites, bodies = self.kp_sites[2:], self.kp_bodies[2:]
        mask = jnp.asarray(self.kp_mask[2:], jnp.float32)[:, None]
        jacp = jax.vmap(lambda pt, b: mjx.jac(model, data, pt, b)[0])(data.site_xpos[sites], jnp.asarray(bodies))
        a = jnp.einsum("knd,na->kda", jacp, jnp.asarray(self.act_to_dof)) * mask[:, :, None]  # (10, 3, nu)
        a = a.reshape(-1, a.shape[-1])
        lam = self.config.actions.ik_damping
        dq = jnp.linalg.solve(a.T @ a + lam**2 * jnp.eye(a.shape[1]), a.T @ (want * mask).reshape(-1))
        return jnp.clip(dq, -self.config.actions.joint_step, self.config.actions.joint_step)

    def bounded_target(self, data, target_pos: jax.Array, target_rot: jax.Array):
        """The wrist target (pos (3,), rot (3, 3), world) moved back toward the palm's actual
        pose until it leads by at most `max_lead` m and `max_lead_rotation` rad (ActionConfig:
        no wind-up against a blocked palm; free motion leads by less and keeps its target)."""
        c = self.config.actions
        palm_pos, palm_rot = data.xpos[self.palm_body], data.xmat[self.palm_body].reshape(3, 3)
        lead = target_pos - palm_pos
        dist = jnp.linalg.norm(lead)
        pos = jnp.where(dist > c.max_lead, palm_pos + lead * (c.max_lead / jnp.maximum(dist, 1e-9)), target_pos)
        q = mat_to_quat(palm_rot.T @ target_rot)  # the lead rotation, palm frame, w >= 0
        sin_half = jnp.linalg.norm(q[1:])
        angle = 2.0 * jnp.arctan2(sin_half, q[0])
        axis = q[1:] / jnp.maximum(sin_half, 1e-12)
        rot = palm_rot @ rotvec_to_mat(axis * jnp.minimum(angle, c.max_lead_rotation))
        return pos, jnp.where(angle > c.max_lead_rotation, rot, target_rot)  # exact when within

    def act(self, library: Library, obj: jax.Array, data, action: jax.Array):
        """One decision step of one env under the policy (module docstring). Returns the new
        mjx.Data and the action's parts."""
        no = jnp.zeros(self.act_lo.shape, bool)
        data, parts, _, _ = self.advance(library, obj, data, action, jnp.int32(REACH), no, no)
        return data, parts

    def advance(
        self,
        library: Library,
        obj: jax.Array,
        data,
        action: jax.Array,
        phase,
        stopped,
        contact_joint,
        phase_steps=0,
        joint_change=None,
    ):
        """One decision step of one env in any phase (env.lift): the physics substeps under the
        phase's control law. REACH: the policy's action (wrist target interpolated, finger
        targets from the adapter: `joint_change` (nu,) where a learned adapter gave one, else
        the IK adapter of the action's keypoint displacements). CLOSE: unstopped flexion targets move at their closing
        velocity; a link touching the object stops its own and its ancestors' joints, held
        where they are. SQUEEZE: the contact joints move on at squeeze_factor x, their targets
        up to `target_margin` past the joint range (kept there through LIFT and HOLD). LIFT:
        the wrist target rises on a smooth profile (`lift.lift_rise`; `phase_steps` is the step
        within the phase). Other phases hold still. Returns (data, action parts, stopped,
        contact_joint)."""
        model = env_model(library.model, self.scene.per_object, obj)
        parts = self.split_action(action)
        cfg, table = self.config.lift, self.closing
        reach, closing, squeezing = phase == REACH, phase == CLOSE, phase == SQUEEZE
        if joint_change is None:
            joint_change = self.ik_adapter(model, data, parts["keypoints"])
        target = jnp.clip(data.ctrl + joint_change, self.act_lo, self.act_hi)
        ctrl0 = jnp.where(reach, target, data.ctrl)
        p0, r0 = data.mocap_pos[0], quat_to_mat(data.mocap_quat[0])
        p_lead, r_lead = self.bounded_target(data, p0, r0)
        p0, r0 = jnp.where(reach, p_lead, p0), jnp.where(reach, r_lead, r0)
        rise = jnp.array([0.0, 0.0, 1.0]) * lift_rise(cfg, phase_steps)
        p_reach = p0 + r0 @ parts["translation"]
        p_reach = p_reach.at[2].set(jnp.maximum(p_reach[2], self.config.actions.min_palm_z))
        p1 = jnp.where(reach, p_reach, jnp.where(phase == LIFT, p0 + rise, p0))
        rotation = jnp.where(reach, parts["rotation"], 0.0)
        n, dt = self.config.physics.substeps, self.config.physics.timestep
        velocity = jnp.asarray(table.velocity()) * dt  # target change per substep
        flex = jnp.asarray(table.flex)
        joints = jnp.asarray(self.act_qadr)
        # squeezing targets may pass the joint range, and keep pressing through the lift and the
        # hold: clipped back to the range, a squeezed joint near its limit would let go
        margin = self.config.physics.target_margin
        pressing = phase >= SQUEEZE
        lo = jnp.where(pressing, self.act_lo - margin, self.act_lo)
        hi = jnp.where(pressing, self.act_hi + margin, self.act_hi)

        squeezed = {"contact": contact_joint, "stopped": flex & stopped, "flexion": flex}[cfg.squeeze_joints]
        tightening = squeezing | (cfg.keep_squeezing & ((phase == LIFT) | (phase == HOLD)))

        def substep(k, carry):
            d, stopped, contact_joint = carry
            frac = (k + 1.0) / n
            quat = mat_to_quat(r0 @ rotvec_to_mat(frac * rotation))
            moving = (closing & flex & ~stopped) | (tightening & squeezed)
            rate = jnp.where(tightening, cfg.squeeze_factor, 1.0) * velocity
            ctrl = jnp.clip(jnp.where(moving, d.ctrl + rate, d.ctrl), lo, hi)
            d = mjx.step(model, d.replace(ctrl=ctrl, mocap_pos=(p0 + frac * (p1 - p0))[None], mocap_quat=quat[None]))
            touch = touching_bodies(table, d, cfg.contact_distance).astype(jnp.float32)
            newly = closing & flex & ~stopped & ((touch @ jnp.asarray(table.stops, jnp.float32)) > 0)
            d = d.replace(ctrl=jnp.where(newly, d.qpos[joints], d.ctrl))  # held where it stopped
            contact_joint = contact_joint | (closing & flex & ((touch @ jnp.asarray(table.own, jnp.float32)) > 0))
            return d, stopped | newly, contact_joint

        data, stopped, contact_joint = jax.lax.fori_loop(
            0, n, substep, (data.replace(ctrl=ctrl0), stopped, contact_joint)
        )
        return data, parts, stopped, contact_joint

    # --- observing and stepping ---------------------------------------------------------

    def observe(self, library: Library, obj: jax.Array, data, key: jax.Array) -> Obs:
        """The observation of one env (palm frame): its IBS, keypoints, joints, world up."""
        hand = self.hand_pose(data)
        ibs = sample_ibs(self.config.ibs, self.prims, hand, self.object_pose(library, obj, data), key)
        kp = (data.site_xpos[self.kp_sites] - hand.palm_centre) @ hand.palm_rot
        return Obs(
            ibs=ibs,
            keypoints=jnp.where(jnp.asarray(self.kp_mask)[:, None], kp, 0.0),
            keypoint_mask=jnp.asarray(self.kp_mask),
            joints=data.qpos[jnp.asarray(self.act_qadr)],
            up=hand.palm_rot[2],
        )

    def grasp_quality(self, library: Library, obj: jax.Array, data, mode: str = "fast") -> jax.Array:
        """Q1 of one env's hand pose (docs/method.md §6): the hand's virtual contact points (sidecar,
        posed by the bodies' frames) in the object frame, their signed distances and the
        object's outward normals from its SDF, through `geometry.q1` (dm-based metric; "fast" is
        what the paper's reward weight 1200 was tuned on)."""
        scene = self.object_pose(library, obj, data)
        world = data.xpos[self.cp_body] + jnp.einsum(
            "kij,kj->ki", data.xmat[self.cp_body].reshape(-1, 3, 3), jnp.asarray(self.cp_pos)
        )
        local = (world - scene.obj_pos) @ scene.obj_rot  # object frame
        dist, normal = sdf_query(scene.sdf, local)
        return q1(local, dist, normal, jnp.ones(local.shape[0], bool), mode=mode)

    def unstable(self, data, obj_start: jax.Array) -> jax.Array:
        """True when an env's state is not finite or has exploded: a speed over `max_speed` or
        the object farther than `max_drift` from where it started."""
        finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
        fast = jnp.max(jnp.abs(data.qvel)) > self.config.max_speed
        drift = jnp.linalg.norm(data.qpos[self.obj_qadr : self.obj_qadr + 3] - obj_start) > self.config.max_drift
        return ~finite | fast | drift

    def init(
        self,
        library: Library,
        key: jax.Array,
        obj: jax.Array,
        latitude,
        longitude,
        radius=poses.RADIUS,
        roll=0.0,
        joint_noise: bool = True,
    ) -> tuple[EnvState, Obs]:
        """Envs at the given start poses (see `reset`) and their first observation."""
        k_reset, k_obs, k_state = jax.random.split(key, 3)
        data, info = self.reset(library, k_reset, obj, latitude, longitude, radius, roll, joint_noise)
        n, nu = obj.shape[0], self.act_lo.shape[0]
        zeros = jnp.zeros(n, jnp.int32)
        state = EnvState(
            data=data,
            obj=obj,
            steps=zeros,
            key=jax.random.split(k_state, n),
            obj_start=data.qpos[:, self.obj_qadr : self.obj_qadr + 3],
            raised=info["raised"],
            phase=zeros + REACH,
            phase_steps=zeros,
            stopped=jnp.zeros((n, nu), bool),
            contact_joint=jnp.zeros((n, nu), bool),
            q1=jnp.zeros(n),
            lift_z0=jnp.zeros(n),
            length=zeros,
            success=jnp.zeros(n, bool),
        )
        obs = jax.vmap(self.observe, in_axes=(None, 0, 0, 0))(library, obj, data, jax.random.split(k_obs, n))
        return state, obs

    def step(self, library: Library, state: EnvState, action: jax.Array, joint_change=None):
        """One decision step of every env, whatever its phase (env.lift): act or run the lift
        test, observe, reward, decide. `joint_change` (E, nu): the finger joint-target changes
        of a learned adapter (learn.adapter) for the reaching envs; None: the IK adapter.

        Returns (state, obs, rewards, flags), all (E, ...). Flags:
          "reaching": the env was in its policy phase; this step's action was the policy's and
            its transition is a learning transition (delayed when "terminate").
          "terminate": the stop decision of docs/method.md §5.2; the lift test follows, and the
            transition's reward comes with "lift_done".
          "truncated": the step limit ended the episode without a stop (the last state's value
            is still bootstrapped).
          "lift_done": this env's lift test ended; `state.success` and `state.q1` hold S and Q1.
          "unstable": the state went non-finite or exploded; the env must be reset
            (`reset_where`), its episode counts as a failure.
          "close_enough": at least two components are close (the first half of termination).
        Rewards: "reach" (E, 6) and "collision" the reaching terms, "grasp_step" the
        non-terminal R_g (on reaching steps that did not stop), "grasp_terminal" the terminal R_g
        (180 S + 1200 Q1, on "lift_done"); all zero where they do not apply."""
        cfg = self.config
        start = state.phase
        reaching = start == REACH

        def advance(obj, data, phase, since, stopped, contact_joint, action, dj):
            data, parts, stopped, contact_joint = self.advance(
                library, obj, data, action, phase, stopped, contact_joint, since, dj
            )
            return data, parts["stop"], stopped, contact_joint

        data, stop, stopped, contact_joint = jax.vmap(advance)(
            state.obj, state.data, start, state.phase_steps, state.stopped, state.contact_joint, action, joint_change
        )
        keys = jax.vmap(lambda k: jax.random.split(k, 3))(state.key)
        observe = jax.vmap(self.observe, in_axes=(None, 0, 0, 0))
        # envs all in their lift tests (the tail of an evaluation) skip the IBS
        obs = jax.lax.cond(
            jnp.any(reaching),
            lambda: observe(library, state.obj, data, keys[:, 0]),
            lambda: jax.tree.map(
                lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(observe, library, state.obj, data, keys[:, 0])
            ),
        )
        r = cfg.rewards
        term = termination(obs.ibs.near_object, stop, jax.vmap(jax.random.uniform)(keys[:, 1]), r)
        terminate = reaching & term["terminate"]
        truncated = reaching & ~terminate & time_limit(state.steps + 1, r)
        unstable = jax.vmap(self.unstable)(data, state.obj_start)
        reach = reaching_reward(obs.ibs.near_object, obs.ibs.penetrating, r)

        # the lift test's phases advance at the end of the decision step
        lc = cfg.lift
        since = state.phase_steps + 1
        obj_z = data.qpos[:, self.obj_qadr + 2]
        close_over = (since >= lc.steps(lc.close_seconds)) | jnp.all(stopped | ~jnp.asarray(self.closing.flex), axis=1)
        squeeze_over = since >= lc.steps(lc.squeeze_seconds)
        hold_over = (start == HOLD) & (since >= lc.steps(lc.hold_seconds))
        phase = jnp.select(
            [
                terminate,
                truncated,
                (start == CLOSE) & close_over,
                (start == SQUEEZE) & squeeze_over,
                (start == LIFT) & (since >= lc.steps(lc.lift_seconds)),
                hold_over,
            ],
            [WAIT_Q1, DONE, SQUEEZE, LIFT, HOLD, DONE],
            start,
        )
        q1_value, measured = self.q1_batch(library, state.obj, data, phase == WAIT_Q1)
        phase = jnp.where(measured, CLOSE, phase)
        lift_done = hold_over & ~unstable
        success = lift_done & (obj_z - state.lift_z0 > lc.success_rise)
        phase = jnp.where(unstable, DONE, phase)
        q1 = jnp.where(measured, q1_value, state.q1)
        state = state.replace(
            data=data,
            key=keys[:, 2],
            steps=state.steps + reaching,
            phase=phase,
            phase_steps=jnp.where(phase == start, since, 0),
            stopped=stopped,
            contact_joint=contact_joint,
            q1=q1,
            lift_z0=jnp.where((start == SQUEEZE) & (phase == LIFT), obj_z, state.lift_z0),
            length=jnp.where(terminate | truncated, state.steps + 1, state.length),
            success=jnp.where(hold_over, success, state.success),
        )
        rewards = {
            "reach": jnp.where(reaching[:, None], reach["reach"], 0.0),
            "collision": reaching[:, None] & reach["collision"],
            "grasp_step": jnp.where(reaching & ~terminate, step_grasp_reward(stop, r), 0.0),
            "grasp_terminal": jnp.where(lift_done, terminal_grasp_reward(success, q1, r)["grasp"], 0.0),
        }
        flags = {
            "reaching": reaching,
            "terminate": terminate,
            "close_enough": term["close_enough"],
            "truncated": truncated,
            "lift_done": lift_done,
            "unstable": unstable,
        }
        return state, obs, rewards, flags

    def q1_batch(self, library: Library, obj: jax.Array, data, waiting: jax.Array):
        """Q1 of up to `lift.q1_capacity` of the `waiting` envs (E,), the lowest indices first,
        on a gathered batch of that fixed size: returns (q1 (E,), measured (E,) bool); the
        others wait for a later step."""
        n = waiting.shape[0]
        cap = min(self.config.lift.q1_capacity, n)
        measured = waiting & (jnp.cumsum(waiting) <= cap)
        index = jnp.nonzero(measured, size=cap, fill_value=n)[0]  # n: an empty slot
        safe = jnp.minimum(index, n - 1)
        frames = _Frames(xpos=data.xpos[safe], xmat=data.xmat[safe])
        q = jax.vmap(lambda o, f: self.grasp_quality(library, o, f, self.config.lift.q1_mode))(obj[safe], frames)
        return jnp.zeros(n).at[index].set(q, mode="drop"), measured

    def reset_where(
        self, library: Library, state: EnvState, obs: Obs, mask: jax.Array, key: jax.Array, capacity: int | None = None
    ):
        """Envs where `mask` (E,) is True start a new training episode (same object, a random
        start pose, `poses.random_angles`); the others are left bit-identical. With `capacity`
        (static), at most that many of them (the lowest indices) are reset, on a gathered batch
        of that fixed size, so a step where a few episodes end does not pay for resetting (and
        observing) all E envs; the others stay as they are for a later call (as `q1_batch`)."""
        n = mask.shape[0]
        if capacity is None or capacity >= n:
            lat, lon, radius, roll = poses.random_angles(key, mask.shape)
            fresh, fresh_obs = self.init(library, jax.random.fold_in(key, 1), state.obj, lat, lon, radius, roll)

            def pick(new, old):
                m = mask.reshape(mask.shape + (1,) * (new.ndim - 1))
                return jnp.where(m, new, old)

            return jax.tree.map(pick, fresh, state), jax.tree.map(pick, fresh_obs, obs)
        chosen = mask & (jnp.cumsum(mask) <= capacity)
        index = jnp.nonzero(chosen, size=capacity, fill_value=n)[0]  # n: an empty slot
        lat, lon, radius, roll = poses.random_angles(key, (capacity,))
        fresh, fresh_obs = self.init(
            library, jax.random.fold_in(key, 1), state.obj[jnp.minimum(index, n - 1)], lat, lon, radius, roll
        )

        def put(new, old):
            return old.at[index].set(new.astype(old.dtype), mode="drop")

        return jax.tree.map(put, fresh, state), jax.tree.map(put, fresh_obs, obs)


class _Frames(NamedTuple):
    """The body frames Q1 reads (a gathered slice of mjx.Data: xpos (nbody, 3), xmat (nbody, 9))."""

    xpos: jax.Array
    xmat: jax.Array


class _SceneHand:
    """A Hand whose `model` is the scene's (geom ids of the scene), for make_hand_primitives."""

    def __init__(self, hand: Hand, model: mujoco.MjModel):
        self.name, self.sidecar, self.model = hand.name, hand.sidecar, model


def _primitive_samples(prims, prim_pos, prim_rot, per_axis: int = 5):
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
