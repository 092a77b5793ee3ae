"""The action: its layout as named slices, its scaling, and the adapters that turn it into
finger joint targets and a wrist target (docs/method.md §8).

An action is ACTION_DIM entries in [-1, 1], in the hand's canonical palm frame (mapping.py:
x = palm normal, y = toward the thumb), so one action means the same motion for every hand:
  WRIST_TRANSLATION  wrist translation, scaled by `ActionConfig.translation` (m);
  WRIST_ROTATION     wrist rotation vector, scaled by `ActionConfig.rotation` (rad);
  KEYPOINTS          per finger slot (pinky .. thumb) a middle-phalanx and a fingertip keypoint
                     displacement, scaled by `ActionConfig.keypoint` (m; the middle one moves
                     the tip too);
  STOP               the stop value a_s (docs/method.md §5.2).
The IK adapter (`ik_adapter`: damped least squares on MJX Jacobians) turns the keypoint
displacements into joint-target changes, clipped to +-joint_step; the wrist target starts no
farther than `max_lead` from the palm (`bounded_target`), so a palm blocked by the floor or
the object is not pressed ever harder. The hand's tables both read (actuators to joints,
keypoint sites) are built by `coupling_maps` and `keypoint_sites`.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from xhand_mjx.env.rotations import mat_to_quat, rotvec_to_mat
from xhand_mjx.geometry.hand_distance import SLOTS
from xhand_mjx.hands.hand import Hand
from xhand_mjx.mjx_import import mjx

FINGER_SLOTS = SLOTS[1:]  # pinky .. thumb: the action's finger order
KEYPOINTS_PER_FINGER = 6  # per finger: middle (3) and tip (3) displacement
WRIST_TRANSLATION = slice(0, 3)  # palm frame
WRIST_ROTATION = slice(3, 6)  # rotation vector, palm frame
WRIST = slice(WRIST_TRANSLATION.start, WRIST_ROTATION.stop)
KEYPOINTS = slice(WRIST.stop, WRIST.stop + KEYPOINTS_PER_FINGER * len(FINGER_SLOTS))  # 6:36
STOP = KEYPOINTS.stop  # the last entry: a_s
ACTION_DIM = STOP + 1  # wrist translation, rotation, keypoints, a_s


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


def keypoint_entries(action):
    """The keypoint entries of actions (..., ACTION_DIM) as (..., 5, 2, 3): per finger slot
    (pinky .. thumb) the middle and the tip displacement, unscaled (numpy or jnp)."""
    return action[..., KEYPOINTS].reshape(action.shape[:-1] + (len(FINGER_SLOTS), 2, 3))


def join_action(translation: jax.Array, rotation: jax.Array, keypoints: jax.Array, stop: jax.Array) -> jax.Array:
    """Actions (E, ACTION_DIM) from their unscaled parts: wrist translation (E, 3), wrist
    rotation (E, 3), keypoint displacements (E, 5, 2, 3) and the stop value (E,)."""
    n = translation.shape[0]
    return jnp.concatenate([translation, rotation, keypoints.reshape(n, -1), stop[:, None]], axis=-1)


def split_action(action: jax.Array, config: ActionConfig) -> dict:
    """An action (ACTION_DIM,) in [-1, 1] as scaled parts, palm frame: wrist translation
    (3,) m, wrist rotation vector (3,) rad, keypoint displacements (5, 2, 3) m (pinky ..
    thumb; middle, tip) and the stop value a_s."""
    a = jnp.clip(action, -1.0, 1.0)
    return {
        "translation": a[WRIST_TRANSLATION] * config.translation,
        "rotation": a[WRIST_ROTATION] * config.rotation,
        "keypoints": keypoint_entries(a) * config.keypoint,
        "stop": a[STOP],
    }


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


def ik_adapter(
    model,
    data,
    keypoints_palm: jax.Array,
    palm_body: int,
    sites: np.ndarray,
    bodies: np.ndarray,
    mask: np.ndarray,
    act_to_dof: np.ndarray,
    config: ActionConfig,
) -> jax.Array:
    """Joint-target changes (nu,) that move the finger keypoints by the given palm-frame
    displacements (5, 2, 3) (the middle one moves the tip too): damped least squares on the
    MJX Jacobians of the finger keypoint sites (10,) (on `bodies`, present where `mask`) with
    respect to the actuated joints (`act_to_dof`: couplings included), clipped to
    +-joint_step. Absent fingers ask for nothing."""
    rot = data.xmat[palm_body].reshape(3, 3)
    mid, tip = keypoints_palm[:, 0], keypoints_palm[:, 0] + keypoints_palm[:, 1]
    want = jnp.stack([mid, tip], axis=1).reshape(-1, 3) @ rot.T  # world, (10, 3)
    mask = jnp.asarray(mask, jnp.float32)[:, None]
    jacp = jax.vmap(lambda pt, b: mjx.jac(model, data, pt, b)[0])(data.site_xpos[sites], jnp.asarray(bodies))
    a = jnp.einsum("knd,na->kda", jacp, jnp.asarray(act_to_dof)) * mask[:, :, None]  # (10, 3, nu)
    a = a.reshape(-1, a.shape[-1])
    lam = config.ik_damping
    dq = jnp.linalg.solve(a.T @ a + lam**2 * jnp.eye(a.shape[1]), a.T @ (want * mask).reshape(-1))
    return jnp.clip(dq, -config.joint_step, config.joint_step)


def bounded_target(
    palm_pos: jax.Array, palm_rot: jax.Array, target_pos: jax.Array, target_rot: jax.Array, config: ActionConfig
):
    """The wrist target (pos (3,), rot (3, 3), world) moved back toward the palm's actual pose
    (palm_pos (3,), palm_rot (3, 3), world) until it leads by at most `max_lead` m and
    `max_lead_rotation` rad (ActionConfig: no wind-up against a blocked palm; free motion
    leads by less and keeps its target)."""
    c = config
    lead = target_pos - palm_pos
    dist = jnp.linalg.norm(lead)
    pos = jnp.where(dist > c.max_lead, palm_pos + lead * (c.max_lead / jnp.maximum(dist, 1e-9)), target_pos)
    q = mat_to_quat(palm_rot.T @ target_rot)  # the lead rotation, palm frame, w >= 0
    sin_half = jnp.linalg.norm(q[1:])
    angle = 2.0 * jnp.arctan2(sin_half, q[0])
    axis = q[1:] / jnp.maximum(sin_half, 1e-12)
    rot = palm_rot @ rotvec_to_mat(axis * jnp.minimum(angle, c.max_lead_rotation))
    return pos, jnp.where(angle > c.max_lead_rotation, rot, target_rot)  # exact when within
