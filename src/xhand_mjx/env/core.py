"""The batched grasping environment `GraspEnv`: build once, then reset, observe and step
(docs/method.md §4, §5, §8).

Everything that runs per step is a pure jitted function of arrays; `GraspEnv` holds only the
static side (the scene, index tables, configs) and the device arrays of the object library.
Its jobs live beside it: the action layout and adapters in env.actions, start states in
env.reset, each phase's control law over the physics substeps in env.control, the lift test's
phases in env.lift, the config and pytrees in env.state, rotations in env.rotations. This
module re-exports the names other code imports from it.

Frames: world z is up, the floor is z = 0, the object rests near the origin. The policy acts
and observes in the hand's canonical palm frame (mapping.py: x = palm normal, y = toward the
thumb), so one action means the same motion for every hand.

One decision step (docs/method.md §8.2) is 5/120 s of simulated time: the action is scaled
and its keypoint displacements turned into joint-target changes by an adapter (env.actions),
then the physics substeps run under the env's phase's control law (env.control), and the
env's phase moves on (env.lift).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import trimesh

from xhand_mjx.env import control, poses
from xhand_mjx.env import reset as resetting
from xhand_mjx.env.actions import (
    ACTION_DIM,
    FINGER_SLOTS,
    KEYPOINTS,
    PREDECESSOR_ACTIONS,
    ActionConfig,
    bounded_target,
    coupling_maps,
    ik_adapter,
    keypoint_sites,
)
from xhand_mjx.env.lift import CLOSE, DONE, LIFT, REACH, SQUEEZE, WAIT_Q1, closing_table, next_phase, q1_batch
from xhand_mjx.env.parked_scene import build_parked_scene
from xhand_mjx.env.rewards import (
    reaching_reward,
    step_grasp_reward,
    terminal_grasp_reward,
    termination,
    time_limit,
)
from xhand_mjx.env.rotations import mat_to_quat, quat_mul, quat_to_mat, rotvec_to_mat
from xhand_mjx.env.scene import Scene, build_scene, object_bodies
from xhand_mjx.env.state import EnvConfig, EnvState, Library, Obs, train_env_config
from xhand_mjx.geometry.hand_distance import make_hand_primitives, pose_primitives
from xhand_mjx.geometry.ibs import HandPose, sample_ibs
from xhand_mjx.geometry.q1 import q1
from xhand_mjx.geometry.scene_distance import ScenePose
from xhand_mjx.hands.hand import Hand
from xhand_mjx.objects.prepare import PreparedObject
from xhand_mjx.objects.sdf import grid_library, library_grid
from xhand_mjx.objects.sdf import query as sdf_query

# names other code imports from here (their homes: env.actions, env.state, env.rotations)
__all__ = [
    "ACTION_DIM",
    "FINGER_SLOTS",
    "KEYPOINTS",
    "PREDECESSOR_ACTIONS",
    "ActionConfig",
    "EnvConfig",
    "EnvState",
    "GraspEnv",
    "Library",
    "Obs",
    "coupling_maps",
    "keypoint_sites",
    "mat_to_quat",
    "quat_mul",
    "quat_to_mat",
    "rotvec_to_mat",
    "train_env_config",
]


class GraspEnv:
    """The grasping environment of one hand over an object set.

    Build once (compiles MuJoCo models, settles every object with C MuJoCo, puts the library
    on the device); then `reset`, `observe` and `step` are pure functions to jit and vmap-free:
    each takes and returns batched pytrees (leading axis = envs).
    """

    def __init__(self, hand: Hand, objects: list[PreparedObject], config: EnvConfig = EnvConfig()):
        config = dataclasses.replace(config, physics=config.physics.resolved())  # impl "auto": the machine's
        if config.ibs.kernels == "auto":  # the IBS's kernels follow the physics backend
            kernels = "warp" if config.physics.impl == "warp" else "jax"
            config = dataclasses.replace(config, ibs=dataclasses.replace(config.ibs, kernels=kernels))
        self.hand, self.config = hand, config
        if not objects or not all(isinstance(o, PreparedObject) for o in objects):
            raise TypeError("GraspEnv needs a non-empty list of PreparedObject (objects.prepare)")
        self.object_names = tuple(o.name for o in objects)
        meshes = [(o.vertices, o.faces) for o in objects]
        grids = [o.sdf for o in objects]
        self.bodies = bodies = object_bodies(objects, config.physics.hull_budget)
        build = build_parked_scene if config.physics.impl == "warp" else build_scene  # Warp: env.parked_scene
        self.scene: Scene = build(hand, bodies, config.physics)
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
        # one env's observation as one jitted function, vmapped where it is used: init, the step's
        # observation and its shape (eval_shape) then share one trace of the IBS (seconds each)
        self._observe_one = jax.jit(self.observe)
        settled = resetting.settle_objects(
            hand, bodies, config.physics, config.settle_seconds, self.hand_qadr, self.obj_qadr
        )
        self.library = Library(
            model=self.scene.model,
            sdf=grid_library(grids),
            settled_qpos=jnp.asarray(settled, jnp.float32),
            surface=jnp.asarray(surface, jnp.float32),
        )

    # --- static set-up ---------------------------------------------------------------------

    def _rest_ctrl(self, m: mujoco.MjModel) -> np.ndarray:
        """The finger targets (nu,) of the hand's rest keyframe, within the joint range."""
        key = m.key("rest").id
        qpos = m.key_qpos[key]
        margin = self.config.physics.target_margin
        lo, hi = m.actuator_ctrlrange.T + [[margin], [-margin]]
        return np.clip([qpos[m.jnt_qposadr[j]] for j in m.actuator_trnid[:, 0]], lo, hi)

    # --- reset (env.reset) ---------------------------------------------------------------

    def place_hand(self, qpos, palm, rot):
        """qpos with the hand's root at the pose that puts the palm frame at (palm (3,), rot (3, 3)),
        and the matching mocap (pos (1, 3), quat (1, 4))."""
        return resetting.place_hand(qpos, palm, rot, self.root_rest, self.hand_qadr)

    def _set_fingers(self, qpos, ctrl):
        """Finger joints (leaders and followers) at the given actuator targets."""
        return resetting.set_fingers(qpos, ctrl, self.act_to_qpos)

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
        return resetting.reset_batch(self, library, key, obj, latitude, longitude, radius, roll, joint_noise)

    # --- observation ---------------------------------------------------------------------

    def hand_pose(self, data) -> HandPose:
        """One env's hand as the IBS sampler reads it: primitives and palm frame, world."""
        prim_pos, prim_rot = pose_primitives(self.prims, data.geom_xpos, data.geom_xmat)
        return HandPose(
            prim_pos=prim_pos,
            prim_rot=prim_rot,
            palm_centre=data.site_xpos[self.palm_site],
            palm_rot=data.xmat[self.palm_body].reshape(3, 3),
        )

    def object_pose(self, library: Library, obj, data) -> ScenePose:
        """One env's scene as the distance queries read it: object `obj`'s SDF and pose, world,
        and the floor."""
        return ScenePose(
            sdf=library_grid(library.sdf, obj),
            obj_pos=data.xpos[self.obj_body],
            obj_rot=data.xmat[self.obj_body].reshape(3, 3),
            floor_z=jnp.float32(0.0),
        )

    # --- acting (env.actions, env.control) -----------------------------------------------

    def ik_adapter(self, model, data, keypoints_palm: jax.Array) -> jax.Array:
        """Joint-target changes (nu,) that move the finger keypoints by the given palm-frame
        displacements (5, 2, 3) (actions.ik_adapter)."""
        return ik_adapter(
            model,
            data,
            keypoints_palm,
            self.palm_body,
            self.kp_sites[2:],
            self.kp_bodies[2:],
            self.kp_mask[2:],
            self.act_to_dof,
            self.config.actions,
        )

    def bounded_target(self, data, target_pos: jax.Array, target_rot: jax.Array):
        """The wrist target (pos (3,), rot (3, 3), world) brought within the lead limits of the
        palm's actual pose (actions.bounded_target)."""
        palm_pos, palm_rot = data.xpos[self.palm_body], data.xmat[self.palm_body].reshape(3, 3)
        return bounded_target(palm_pos, palm_rot, target_pos, target_rot, self.config.actions)

    def act(self, library: Library, obj: jax.Array, data, action: jax.Array):
        """One decision step of one env under the policy (env.actions, env.control). Returns the
        new mjx.Data and the action's parts."""
        no = jnp.zeros(self.act_lo.shape, bool)
        data, parts, _, _ = self.advance(library, obj, data, action, jnp.int32(REACH), no, no)
        return data, parts

    # one decision step of one env in any phase under that phase's control law: (library, obj,
    # data, action, phase, stopped, contact_joint, phase_steps=0, joint_change=None, world=0) ->
    # (data, action parts, stopped, contact_joint) (env.control.advance)
    advance = control.advance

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
        obs = jax.vmap(self._observe_one, in_axes=(None, 0, 0, 0))(library, obj, data, jax.random.split(k_obs, n))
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
        reaching = state.phase == REACH
        data, stop, stopped, contact_joint = self._advance_batch(library, state, action, joint_change)
        keys = jax.vmap(lambda k: jax.random.split(k, 3))(state.key)
        obs = self._observe_reaching(library, state.obj, data, keys[:, 0], reaching)
        r = self.config.rewards
        term = termination(obs.ibs.near_object, stop, jax.vmap(jax.random.uniform)(keys[:, 1]), r)
        terminate = reaching & term["terminate"]
        truncated = reaching & ~terminate & time_limit(state.steps + 1, r)
        unstable = jax.vmap(self.unstable)(data, state.obj_start)
        reach = reaching_reward(obs.ibs.near_object, obs.ibs.penetrating, r)
        state, lift_done, success = self._end_step(
            library, state, data, keys[:, 2], stopped, contact_joint, terminate, truncated, unstable
        )
        rewards = {
            "reach": jnp.where(reaching[:, None], reach["reach"], 0.0),
            "collision": reaching[:, None] & reach["collision"],
            "grasp_step": jnp.where(reaching & ~terminate, step_grasp_reward(stop, r), 0.0),
            "grasp_terminal": jnp.where(lift_done, terminal_grasp_reward(success, state.q1, r)["grasp"], 0.0),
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

    def _advance_batch(self, library: Library, state: EnvState, action: jax.Array, joint_change):
        """`advance` of every env (E,) in its own phase: (data, stop value a_s (E,), stopped,
        contact_joint)."""

        def advance(world, obj, data, phase, since, stopped, contact_joint, action, dj):
            data, parts, stopped, contact_joint = self.advance(
                library, obj, data, action, phase, stopped, contact_joint, since, dj, world
            )
            return data, parts["stop"], stopped, contact_joint

        return jax.vmap(advance)(
            jnp.arange(state.obj.shape[0]),
            state.obj,
            state.data,
            state.phase,
            state.phase_steps,
            state.stopped,
            state.contact_joint,
            action,
            joint_change,
        )

    def _observe_reaching(self, library: Library, obj: jax.Array, data, keys: jax.Array, reaching: jax.Array) -> Obs:
        """The observations of every env (E,), or zeros when no env is `reaching`: envs all in
        their lift tests (the tail of an evaluation) skip the IBS."""
        observe = jax.vmap(self._observe_one, in_axes=(None, 0, 0, 0))
        return jax.lax.cond(
            jnp.any(reaching),
            lambda: observe(library, obj, data, keys),
            lambda: jax.tree.map(
                lambda s: jnp.zeros(s.shape, s.dtype), jax.eval_shape(observe, library, obj, data, keys)
            ),
        )

    def _end_step(
        self, library: Library, state: EnvState, data, key, stopped, contact_joint, terminate, truncated, unstable
    ):
        """The state after a decision step (all (E, ...)): the phases move on (lift.next_phase),
        waiting envs get their Q1 (lift.q1_batch) and go on to CLOSE, unstable ones are DONE, the
        lift test's outcome is set where HOLD ended. Returns (state, lift_done, success)."""
        lc = self.config.lift
        start = state.phase
        reaching = start == REACH
        since = state.phase_steps + 1
        obj_z = data.qpos[:, self.obj_qadr + 2]
        phase, hold_over = next_phase(lc, self.closing, start, since, stopped, terminate, truncated)
        quality = lambda o, frames: self.grasp_quality(library, o, frames, lc.q1_mode)
        q1_value, measured = q1_batch(quality, state.obj, data, phase == WAIT_Q1, lc.q1_capacity)
        phase = jnp.where(measured, CLOSE, phase)
        lift_done = hold_over & ~unstable
        success = lift_done & (obj_z - state.lift_z0 > lc.success_rise)
        phase = jnp.where(unstable, DONE, phase)
        state = state.replace(
            data=data,
            key=key,
            steps=state.steps + reaching,
            phase=phase,
            phase_steps=jnp.where(phase == start, since, 0),
            stopped=stopped,
            contact_joint=contact_joint,
            q1=jnp.where(measured, q1_value, state.q1),
            lift_z0=jnp.where((start == SQUEEZE) & (phase == LIFT), obj_z, state.lift_z0),
            length=jnp.where(terminate | truncated, state.steps + 1, state.length),
            success=jnp.where(hold_over, success, state.success),
        )
        return state, lift_done, success

    def reset_where(
        self, library: Library, state: EnvState, obs: Obs, mask: jax.Array, key: jax.Array, capacity: int | None = None
    ):
        """Envs where `mask` (E,) is True start a new training episode at a random start pose;
        the others are left bit-identical; with `capacity` (static) at most that many, the
        lowest indices first (reset.reset_where). Returns (state, obs)."""
        return resetting.reset_where(self, library, state, obs, mask, key, capacity)


class _SceneHand:
    """A Hand whose `model` is the scene's (geom ids of the scene), for make_hand_primitives."""

    def __init__(self, hand: Hand, model: mujoco.MjModel):
        self.name, self.sidecar, self.model = hand.name, hand.sidecar, model
