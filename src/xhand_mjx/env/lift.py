"""The physical success test inside the batch: close -> squeeze -> lift -> hold (docs/method.md §7).

After an env stops (the policy's termination), it leaves the policy's control. Every env still
advances the same physics substeps per decision step (docs/method.md §7.1), so an env in its lift
test costs the batch nothing extra and stalls no one. Its phases, one per decision step:

  REACH    the policy acts (env.actions, env.control).
  WAIT_Q1  stopped; the hand holds still until its Q1 is computed. Q1 runs on a fixed-capacity
           batch each step; envs over capacity wait here a step (deferred, never dropped).
  CLOSE    every flexion joint's target moves toward the palm at its speed (0.8, 0.8, 0.6 rad/s
           for the proximal, middle and distal flexion joints of a finger, 1.2 for the thumb's);
           a link touching the object stops its own joints and their ancestors, which are then
           held where they are; the touching link's own flexion joints are "contact joints".
           Ends after `close_seconds` (0.5 s) or when every flexion joint has stopped.
  SQUEEZE  only the contact joints move on, at `squeeze_factor` (2) x their speed, for 0.5 s:
           position targets past the blocked joint make the squeezing force
           (`squeeze_joints` may widen this to every stopped or every flexion joint). The
           targets stay past the range through LIFT and HOLD (`keep_squeezing`: still moving).
  LIFT     the wrist target rises `lift_height` (0.6 m) over `lift_seconds` (1 s) on a smoothstep
           profile (3u^2 - 2u^3: peak 0.9 m/s, at most 3.6 m/s^2). A constant 0.6 m/s that
           stops dead at the top threw a held cylinder out of a Shadow grasp in a C MuJoCo
           trial; the smooth stop did not.
  HOLD     the hand holds `hold_seconds`; then S = 1 when the object's centre rose more than
           `success_rise` (0.2 m) since the lift began (the original waits for the object to
           come to rest, up to 2 s; a fixed hold keeps every env's test the same length).
  DONE     the test is over; the env holds still until it is reset.
Each phase's control law over the physics substeps is in env.control; `next_phase` moves the
phases on at the end of a decision step and `q1_batch` computes the waiting envs' Q1.

Which joints flex, and which way, is read off each hand's model at its rest pose: a joint flexes
when turning it moves the finger tip along the link's palmar axis (the sidecar's `palmar_axis`),
|(axis x tip direction) . palmar| > 0.9, and its positive direction closes when that product is
positive. On the five built-in hands the product is +-1.00 for flexion joints and at most 0.71
for the others (abduction, opposition, the Shadow pinky's metacarpal cup).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from xhand_mjx.env.physics_data import contact_rows
from xhand_mjx.env.scene import DECISION_DT, OBJECT_BODY

REACH, WAIT_Q1, CLOSE, SQUEEZE, LIFT, HOLD, DONE = range(7)
PHASES = ("reach", "wait_q1", "close", "squeeze", "lift", "hold", "done")
FLEXION_MIN = 0.9  # |(axis x tip) . palmar| above this: a flexion joint


@dataclasses.dataclass(frozen=True)
class LiftConfig:
    """The post-process and the success test (docs/method.md §7; the predecessor's `Gripper.close`)."""

    close_seconds: float = 0.5
    squeeze_seconds: float = 0.5
    lift_height: float = 0.6  # m, the wrist rises this much ...
    lift_seconds: float = 1.0  # ... over this long (0.6 m/s)
    hold_seconds: float = 0.5
    success_rise: float = 0.2  # m, S = 1 when the object rose more than this
    finger_speed: tuple = (0.8, 0.8, 0.6)  # rad/s, proximal, middle, distal (and beyond) flexion
    thumb_speed: float = 1.2  # rad/s, every thumb flexion joint
    squeeze_factor: float = 2.0
    # which joints the squeeze moves: "contact" (docs/method.md §7.2: the touching links' own flexion
    # joints), "stopped" (every flexion joint a contact stopped, ancestors too) or "flexion"
    # (every flexion joint)
    squeeze_joints: str = "contact"
    # True: the squeezed joints keep moving through LIFT and HOLD (up to target_margin past their
    # range), as velocity-controlled joints whose command is never changed would; False: their
    # targets stay where the squeeze left them
    keep_squeezing: bool = False
    contact_distance: float = 0.0  # m, a hand link this near the object touches it (0: in contact;
    # a positive value stops fingers short of the surface, where they press on nothing)
    q1_capacity: int = 256  # envs whose Q1 is computed per step (the rest wait a step)
    q1_mode: str = "fast"  # geometry.q1 mode; "fast" is what the reward weight was set for

    def __post_init__(self):
        if self.squeeze_joints not in ("contact", "stopped", "flexion"):
            raise ValueError(f"squeeze_joints {self.squeeze_joints!r}: want 'contact', 'stopped' or 'flexion'")

    @staticmethod
    def steps(seconds: float) -> int:
        """Decision steps (5/120 s each) of a phase, at least one."""
        return max(1, round(seconds / DECISION_DT))

    @property
    def post_steps(self) -> int:
        """Decision steps of close + squeeze + lift + hold at most (Q1 waits not counted)."""
        return sum(
            self.steps(s) for s in (self.close_seconds, self.squeeze_seconds, self.lift_seconds, self.hold_seconds)
        )


@dataclasses.dataclass(frozen=True)
class ClosingTable:
    """Static per-hand tables of the close and squeeze phases (numpy; built once per scene).

    flex (nu,) bool: the actuator drives a flexion joint. sign (nu,): +1 when a larger target
    closes. speed (nu,) rad/s. stops (nbody, nu): a contact on body b stops actuator a (a joint
    of b or of an ancestor of b). own (nbody, nu): actuator a drives a joint of body b.
    geom_body (ngeom,) int and object_geom (ngeom,) bool: to read contacts.
    """

    flex: np.ndarray
    sign: np.ndarray
    speed: np.ndarray
    stops: np.ndarray
    own: np.ndarray
    geom_body: np.ndarray
    object_geom: np.ndarray

    def velocity(self) -> np.ndarray:
        """(nu,) signed closing velocity of each actuator's target, rad/s (0: not closed)."""
        return np.where(self.flex, self.sign * self.speed, 0.0).astype(np.float32)


def closing_table(m: mujoco.MjModel, sidecar: dict, config: LiftConfig = LiftConfig()) -> ClosingTable:
    """Read the flexion joints, their closing direction and speed, and the contact-stop maps off
    a scene model `m` (the hand's rest keyframe) and the hand's sidecar."""
    d = mujoco.MjData(m)
    qpos = m.qpos0.copy()
    rest = m.key("rest").qpos
    hand_joints = {m.joint(j).id for f in sidecar["fingers"] for j in f["joints"]}
    for j in hand_joints:  # the rest keyframe is the hand's own; the scene adds an object
        qpos[m.jnt_qposadr[j]] = rest[m.jnt_qposadr[j]]
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    leader_of = {m.joint(c["joint"]).id: m.joint(c["leader"]).id for c in sidecar.get("couplings", [])}
    act_of_joint = {int(j): a for a, j in enumerate(m.actuator_trnid[:, 0])}
    nu = m.nu
    flex, sign, speed = np.zeros(nu, bool), np.ones(nu, np.float32), np.zeros(nu, np.float32)
    for f in sidecar["fingers"]:
        tip = d.site_xpos[m.site(f["tip_site"]).id]
        rank = 0
        for name in f["actuated_joints"]:
            j = m.joint(name).id
            a = act_of_joint.get(j)
            if a is None:
                continue
            body = m.jnt_bodyid[j]
            palmar = d.xmat[body].reshape(3, 3) @ np.asarray(sidecar["palmar_axis"][m.body(body).name], float)
            reach = tip - d.xanchor[j]
            score = np.cross(d.xaxis[j], reach / max(np.linalg.norm(reach), 1e-9)) @ palmar
            if abs(score) > FLEXION_MIN:
                flex[a], sign[a] = True, np.sign(score)
                speeds = config.finger_speed
                speed[a] = config.thumb_speed if f["type"] == "thumb" else speeds[min(rank, len(speeds) - 1)]
                rank += 1
    # contact maps: a joint (leader or follower) of actuator a sits on body jb; a contact on b
    # stops a when jb is b or an ancestor of b
    stops, own = np.zeros((m.nbody, nu), bool), np.zeros((m.nbody, nu), bool)
    for j in range(m.njnt):
        a = act_of_joint.get(leader_of.get(j, j))
        if a is None:
            continue
        jb = m.jnt_bodyid[j]
        own[jb, a] = True
        for b in range(m.nbody):
            k = b
            while k > 0 and k != jb:
                k = m.body_parentid[k]
            stops[b, a] |= k == jb
    obj = m.body(OBJECT_BODY).id
    return ClosingTable(
        flex=flex,
        sign=sign,
        speed=speed,
        stops=stops,
        own=own,
        geom_body=np.asarray(m.geom_bodyid, np.int32),
        object_geom=np.asarray(m.geom_bodyid == obj),
    )


def lift_rise(config: LiftConfig, step) -> jax.Array:
    """Height (m) the wrist target gains during decision step `step` of the LIFT phase: the
    smoothstep profile h (3u^2 - 2u^3) at u = (step + 1) / n minus its value at step / n."""
    n = config.steps(config.lift_seconds)
    smooth = lambda u: 3.0 * u * u - 2.0 * u * u * u
    u0 = jnp.clip(jnp.asarray(step, jnp.float32) / n, 0.0, 1.0)
    u1 = jnp.clip((jnp.asarray(step, jnp.float32) + 1.0) / n, 0.0, 1.0)
    return config.lift_height * (smooth(u1) - smooth(u0))


def touching_bodies(
    table: ClosingTable, data, distance: float, world=0, contacts_per_env: int | None = None
) -> jax.Array:
    """(nbody,) bool: bodies of the hand with a contact nearer than `distance` to the object, in
    one env under a vmap over the envs of a physics call, `world` its index there (Warp's
    contacts come in one buffer for all envs, `contacts_per_env` rows each (PhysicsConfig's): the
    bodies of every env are found at once, from arrays without the env axis, and this env's row is
    read; the JAX backend's contacts are the env's own, and it needs neither argument)."""
    g1, g2, dist, row_world, worlds = contact_rows(data, contacts_per_env)
    obj = jnp.asarray(table.object_geom)
    with_object = obj[g1] ^ obj[g2]
    other = jnp.where(obj[g1], g2, g1)
    hit = with_object & (dist < distance)
    body = jnp.asarray(table.geom_body)[other]
    nbody = table.stops.shape[0]
    if row_world is None:
        return jnp.zeros(nbody, bool).at[body].max(hit)
    every = jnp.zeros((worlds, nbody), bool).at[row_world, body].max(hit, mode="drop")
    return every[world]


def next_phase(config: LiftConfig, table: ClosingTable, phase, since, stopped, terminate, truncated):
    """The phases (E,) at the end of a decision step, before Q1 and the instability check:
    the policy's stop (`terminate`) waits for Q1, its step limit (`truncated`) ends the
    episode, and each lift-test phase moves on after its `since` (E,) decision steps (CLOSE
    also once every flexion joint is `stopped` (E, nu)). Returns (phase, hold_over): the
    latter (E,) True where HOLD ended this step."""
    close_over = (since >= config.steps(config.close_seconds)) | jnp.all(stopped | ~jnp.asarray(table.flex), axis=1)
    squeeze_over = since >= config.steps(config.squeeze_seconds)
    hold_over = (phase == HOLD) & (since >= config.steps(config.hold_seconds))
    phase = jnp.select(
        [
            terminate,
            truncated,
            (phase == CLOSE) & close_over,
            (phase == SQUEEZE) & squeeze_over,
            (phase == LIFT) & (since >= config.steps(config.lift_seconds)),
            hold_over,
        ],
        [WAIT_Q1, DONE, SQUEEZE, LIFT, HOLD, DONE],
        phase,
    )
    return phase, hold_over


class BodyFrames(NamedTuple):
    """The body frames Q1 reads (a gathered slice of mjx.Data: xpos (nbody, 3), xmat (nbody, 9))."""

    xpos: jax.Array
    xmat: jax.Array


def q1_batch(quality, obj: jax.Array, data, waiting: jax.Array, capacity: int):
    """Q1 of up to `capacity` of the `waiting` envs (E,), the lowest indices first, on a gathered
    batch of that fixed size (`quality(obj, frames)`: Q1 of one env from its BodyFrames):
    returns (q1 (E,), measured (E,) bool); the others wait in WAIT_Q1 for a later step."""
    n = waiting.shape[0]
    cap = min(capacity, n)
    measured = waiting & (jnp.cumsum(waiting) <= cap)
    index = jnp.nonzero(measured, size=cap, fill_value=n)[0]  # n: an empty slot
    safe = jnp.minimum(index, n - 1)
    frames = BodyFrames(xpos=data.xpos[safe], xmat=data.xmat[safe])
    q = jax.vmap(quality)(obj[safe], frames)
    return jnp.zeros(n).at[index].set(q, mode="drop"), measured
