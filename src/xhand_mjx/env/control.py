"""One decision step's physics of one env under its phase's control law (env.lift): the
wrist target and the finger position targets over the physics substeps.

REACH: the policy's action (env.actions): the wrist target (the mocap body the hand is welded
to) moves to the action's pose in equal parts over the substeps, starting no farther than
`max_lead` from the palm and staying above the floor; the finger targets change by the
adapter's joint-target changes, within the joint ranges. CLOSE: unstopped flexion targets
move at their closing velocity; a link touching the object stops its own and its ancestors'
joints, held where they are. SQUEEZE: the contact joints move on at squeeze_factor x, their
targets up to `target_margin` past the joint range (kept there through LIFT and HOLD). LIFT:
the wrist target rises on a smooth profile (`lift.lift_rise`). Other phases hold still.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from xhand_mjx.env.actions import split_action
from xhand_mjx.env.lift import CLOSE, HOLD, LIFT, REACH, SQUEEZE, lift_rise, touching_bodies
from xhand_mjx.env.rotations import mat_to_quat, quat_to_mat, rotvec_to_mat
from xhand_mjx.env.scene import env_model
from xhand_mjx.env.state import Library
from xhand_mjx.mjx_import import mjx

if TYPE_CHECKING:
    from xhand_mjx.env.core import GraspEnv


def wrist_path(env: GraspEnv, data, parts: dict, phase, phase_steps):
    """The wrist target's path over one decision step (world): its start (p0 (3,), r0 (3, 3)),
    its end position p1 (3,) and the rotation vector (3,) applied by the end (palm frame)."""
    reach = phase == REACH
    p0, r0 = data.mocap_pos[0], quat_to_mat(data.mocap_quat[0])
    p_lead, r_lead = env.bounded_target(data, p0, r0)
    p0, r0 = jnp.where(reach, p_lead, p0), jnp.where(reach, r_lead, r0)
    rise = jnp.array([0.0, 0.0, 1.0]) * lift_rise(env.config.lift, phase_steps)
    p_reach = p0 + r0 @ parts["translation"]
    p_reach = p_reach.at[2].set(jnp.maximum(p_reach[2], env.config.actions.min_palm_z))
    p1 = jnp.where(reach, p_reach, jnp.where(phase == LIFT, p0 + rise, p0))
    rotation = jnp.where(reach, parts["rotation"], 0.0)
    return p0, r0, p1, rotation


def target_bounds(env: GraspEnv, phase):
    """(lo, hi) (nu,) of the finger targets in this phase: the joint range, widened by
    `target_margin` from SQUEEZE on. Squeezing targets may pass the joint range, and keep
    pressing through the lift and the hold: clipped back to the range, a squeezed joint near
    its limit would let go."""
    margin = env.config.physics.target_margin
    pressing = phase >= SQUEEZE
    lo = jnp.where(pressing, env.act_lo - margin, env.act_lo)
    hi = jnp.where(pressing, env.act_hi + margin, env.act_hi)
    return lo, hi


def advance(
    env: GraspEnv,
    library: Library,
    obj: jax.Array,
    data,
    action: jax.Array,
    phase,
    stopped,
    contact_joint,
    phase_steps=0,
    joint_change=None,
    world=0,
):
    """One decision step of one env in any phase (module docstring; also GraspEnv.advance):
    `phase_steps` is the step within the phase, `joint_change` (nu,) a learned adapter's
    finger joint-target changes, else the IK adapter's of the action's keypoint
    displacements; `world` the env's index in the vmapped batch (Warp's contacts are tagged
    with it). Returns (data, action parts, stopped, contact_joint)."""
    model = env_model(library.model, env.scene.per_object, obj)
    parts = split_action(action, env.config.actions)
    cfg, table = env.config.lift, env.closing
    reach, closing, squeezing = phase == REACH, phase == CLOSE, phase == SQUEEZE
    if joint_change is None:
        joint_change = env.ik_adapter(model, data, parts["keypoints"])
    target = jnp.clip(data.ctrl + joint_change, env.act_lo, env.act_hi)
    ctrl0 = jnp.where(reach, target, data.ctrl)
    p0, r0, p1, rotation = wrist_path(env, data, parts, phase, phase_steps)
    n, dt = env.config.physics.substeps, env.config.physics.timestep
    contacts = env.config.physics.contacts_per_env
    velocity = jnp.asarray(table.velocity()) * dt  # target change per substep
    flex = jnp.asarray(table.flex)
    joints = jnp.asarray(env.act_qadr)
    lo, hi = target_bounds(env, phase)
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
        touch = touching_bodies(table, d, cfg.contact_distance, world, contacts).astype(jnp.float32)
        newly = closing & flex & ~stopped & ((touch @ jnp.asarray(table.stops, jnp.float32)) > 0)
        d = d.replace(ctrl=jnp.where(newly, d.qpos[joints], d.ctrl))  # held where it stopped
        contact_joint = contact_joint | (closing & flex & ((touch @ jnp.asarray(table.own, jnp.float32)) > 0))
        return d, stopped | newly, contact_joint

    data, stopped, contact_joint = jax.lax.fori_loop(0, n, substep, (data.replace(ctrl=ctrl0), stopped, contact_joint))
    return data, parts, stopped, contact_joint
