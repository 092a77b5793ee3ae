"""The learned per-hand adapter: keypoint displacements -> joint changes (docs/method.md §8.4).

The policy speaks keypoints (per finger a middle and a tip displacement, palm frame); a hand
moves joints. The adapter of a hand is a small MLP

    dj = joint_step x tanh(MLP(joints, keypoints, displacements))      (nu,) rad

trained without ground truth through differentiable forward kinematics (mjx.kinematics of the
hand alone): the keypoints after the change should land where the displacements ask,

    L = 1/2 sum_k |FK_k(j + dj) - (p_k + dp_k)|^2 / scale^2 + w_sc x self-collision(j + dj)

(the middle displacement also moves the tip, as in the env), with j + dj clamped to the joint
range. The self-collision term is the squared overlap that the change adds between finger
capsules of different fingers (pairs already overlapping at the rest pose are left out: they are
built that way).

This is the learned alternative to the env's damped-least-squares IK adapter
(env.actions.ik_adapter), which needs no training.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import optax

from xhand_mjx.env.actions import FINGER_SLOTS, ActionConfig, coupling_maps, keypoint_sites
from xhand_mjx.geometry.hand_distance import CAPSULE, make_hand_primitives
from xhand_mjx.hands.hand import Hand
from xhand_mjx.learn.networks import MLP
from xhand_mjx.mjx_import import mjx

LENGTH = 0.1  # m: keypoint positions enter the MLP in units of this
SCALE = 0.01  # m: keypoint errors in the loss in units of this


@dataclasses.dataclass(frozen=True)
class AdapterConfig:
    hidden: tuple[int, ...] = (256, 256)
    lr: float = 1e-3
    self_collision: float = 1.0  # weight of the self-collision term
    joint_step: float = ActionConfig.joint_step  # rad: |dj| bound (the env's joint_step)
    keypoint: float = ActionConfig.keypoint  # m: displacements enter the MLP in units of this


class HandKinematics:
    """Forward kinematics of one hand alone, as pure functions of its actuated joints (nu,):
    the 12 keypoints (palm root, palm centre, (middle, tip) per finger slot) in the palm frame
    relative to the palm centre, as env.state.Obs has them, and the finger self-overlap."""

    def __init__(self, hand: Hand):
        m = hand.model
        self.hand = hand
        self.model = mjx.put_model(m)
        self.nu = m.nu
        self.qpos0 = jnp.asarray(m.key_qpos[hand.rest_key], jnp.float32)
        _, to_qpos = coupling_maps(m, hand.sidecar["couplings"])
        self.to_qpos = jnp.asarray(to_qpos)
        self.touched = jnp.asarray(np.any(to_qpos != 0, axis=1))
        self.lo, self.hi = (jnp.asarray(x, jnp.float32) for x in m.actuator_ctrlrange.T)
        self.palm_body = m.body(hand.sidecar["palm_frame_body"]).id
        self.sites, mask = keypoint_sites(m, hand)
        self.mask = jnp.asarray(mask)
        prims = make_hand_primitives(hand)
        kind, slot = np.asarray(prims.kind), np.asarray(prims.slot)
        caps = np.flatnonzero((kind == CAPSULE) & (slot > 0))
        self.cap_geom = jnp.asarray(np.asarray(prims.geom_id)[caps])
        self.cap_radius = jnp.asarray(np.asarray(prims.size)[caps, 0])
        self.cap_half = jnp.asarray(np.asarray(prims.size)[caps, 1])
        pairs = np.array(
            [(a, b) for a, b in itertools.combinations(range(len(caps)), 2) if slot[caps[a]] != slot[caps[b]]], np.int32
        ).reshape(-1, 2)
        self.pairs = jnp.asarray(pairs)
        # the kinematics of a qpos as one jitted function: inside a larger trace (the adapter's
        # loss reads it four times, under grad) JAX traces MJX's kinematics once and reuses that
        # trace at every call of the same shapes, instead of tracing it anew each time
        self._kinematics = jax.jit(
            lambda qpos: mjx.kinematics(self.model, mjx.make_data(self.model).replace(qpos=qpos))
        )
        # jitted: op by op, mjx.kinematics dispatches hundreds of small programs (seconds each on a CPU)
        rest = np.asarray(jax.jit(lambda j: self._overlaps(self._data(j)))(jnp.asarray(self.rest_joints())))
        self.pairs = jnp.asarray(pairs[rest <= 0.0])  # built overlapping: not a collision

    def rest_joints(self) -> np.ndarray:
        m = self.hand.model
        q = m.key_qpos[self.hand.rest_key]
        return np.asarray([q[m.jnt_qposadr[j]] for j in m.actuator_trnid[:, 0]], np.float32)

    def clamp(self, joints: jax.Array) -> jax.Array:
        return jnp.clip(joints, self.lo, self.hi)

    def _data(self, joints: jax.Array):
        return self._kinematics(jnp.where(self.touched, self.to_qpos @ joints, self.qpos0))

    def keypoints(self, joints: jax.Array) -> jax.Array:
        """(12, 3) palm frame, relative to the palm centre (absent fingers' rows: the centre)."""
        d = self._data(joints)
        rot = d.xmat[self.palm_body].reshape(3, 3)
        pts = d.site_xpos[self.sites]
        return (pts - pts[1]) @ rot

    def _overlaps(self, d) -> jax.Array:
        """(pairs,) m: how far each pair of finger capsules of different fingers overlaps."""
        pos, axis = d.geom_xpos[self.cap_geom], d.geom_xmat[self.cap_geom].reshape(-1, 3, 3)[:, :, 2]
        a0, a1 = pos - axis * self.cap_half[:, None], pos + axis * self.cap_half[:, None]
        i, j = self.pairs[:, 0], self.pairs[:, 1]
        gap = segment_distance(a0[i], a1[i], a0[j], a1[j]) - self.cap_radius[i] - self.cap_radius[j]
        return -gap

    def self_collision(self, joints: jax.Array, before: jax.Array | None = None) -> jax.Array:
        """() m^2: the summed squared overlap of finger capsules of different fingers; with
        `before` (the joints before a change), only the overlap the change adds (a change
        cannot undo in one step what a pose already has, and should not be pushed to try)."""
        over = self._overlaps(self._data(joints))
        if before is not None:
            over = over - jax.nn.relu(self._overlaps(self._data(before)))
        return jnp.sum(jax.nn.relu(over) ** 2)


def segment_distance(p0, p1, q0, q1, samples: int = 9) -> jax.Array:
    """(...,) distance between segments p0-p1 and q0-q1 (..., 3): the least of point-to-segment
    distances from `samples` points along each to the other (exact at the ends, within a
    sample spacing in between; smooth enough for a penalty)."""
    t = jnp.linspace(0.0, 1.0, samples)[:, None, None]

    def to_segment(x, a, b):
        ab = b - a
        s = jnp.clip(jnp.sum((x - a) * ab, -1) / jnp.maximum(jnp.sum(ab * ab, -1), 1e-12), 0.0, 1.0)
        return jnp.linalg.norm(x - (a + s[..., None] * ab), axis=-1)

    along_p = p0[None] + t * (p1 - p0)[None]
    along_q = q0[None] + t * (q1 - q0)[None]
    return jnp.minimum(
        jnp.min(to_segment(along_p, q0[None], q1[None]), 0), jnp.min(to_segment(along_q, p0[None], p1[None]), 0)
    )


class Adapter(nn.Module):
    """(B, nu) joint changes from joints (B, nu), keypoints (B, 12, 3) and displacements
    (B, 5, 2, 3) (pinky .. thumb; middle, tip), all as the env has them.

    The MLP reads the joints and keypoints and outputs a matrix W (nu, 30) that the
    displacements multiply: dj = joint_step x tanh(W dp). Small changes are linear
    in the displacement, as a Jacobian's inverse is, and no displacement asks no change; the
    MLP only has to learn how that inverse varies with the pose (measured: far fewer updates
    than an MLP that also has to learn the linearity)."""

    nu: int
    lo: tuple
    hi: tuple
    config: AdapterConfig = AdapterConfig()

    @nn.compact
    def __call__(self, joints, keypoints, displacements):
        c = self.config
        lo, hi = jnp.asarray(self.lo), jnp.asarray(self.hi)
        j = 2.0 * (joints - lo) / jnp.maximum(hi - lo, 1e-6) - 1.0
        b = joints.shape[0]
        dp = displacements.reshape(b, -1) / c.keypoint  # (B, 30)
        h = MLP(c.hidden)(jnp.concatenate([j, keypoints.reshape(b, -1) / LENGTH], -1))
        w = nn.Dense(self.nu * dp.shape[-1], kernel_init=nn.initializers.variance_scaling(0.01, "fan_in", "uniform"))(
            h
        ).reshape(b, self.nu, dp.shape[-1])
        return c.joint_step * jnp.tanh(jnp.einsum("bud,bd->bu", w, dp))


def make_adapter(kin: HandKinematics, config: AdapterConfig = AdapterConfig()) -> Adapter:
    return Adapter(
        nu=kin.nu, lo=tuple(np.asarray(kin.lo).tolist()), hi=tuple(np.asarray(kin.hi).tolist()), config=config
    )


def keypoint_targets(keypoints: jax.Array, displacements: jax.Array) -> jax.Array:
    """(B, 10, 3) where the finger keypoints should go: middle + d_mid, tip + d_mid + d_tip."""
    fingers = keypoints[:, 2:].reshape(-1, len(FINGER_SLOTS), 2, 3)
    mid = fingers[:, :, 0] + displacements[:, :, 0]
    tip = fingers[:, :, 1] + displacements[:, :, 0] + displacements[:, :, 1]
    return jnp.stack([mid, tip], axis=2).reshape(-1, 2 * len(FINGER_SLOTS), 3)


def keypoint_error(kin: HandKinematics, joints, keypoints, displacements, dj) -> jax.Array:
    """(B,) m: the RMS distance of the present finger keypoints after j + dj from their targets."""
    after = jax.vmap(kin.keypoints)(kin.clamp(joints + dj))[:, 2:]
    err = jnp.sum((after - keypoint_targets(keypoints, displacements)) ** 2, -1)
    mask = kin.mask[2:]
    return jnp.sqrt(jnp.sum(err * mask, -1) / jnp.sum(mask))


def adapter_loss(params, adapter: Adapter, kin: HandKinematics, joints, keypoints, displacements, weight=None):
    """The adapter's loss (module docstring) on a batch; `weight` (B,) weighs the rows (None:
    all 1). The targets start from FK(joints), the keypoints the same kinematics gives, not the
    observed ones the MLP reads (a coupled follower that lags its leader would otherwise leave an
    offset that no change fits)."""
    dj = adapter.apply(params, joints, keypoints, displacements)
    after = kin.clamp(joints + dj)
    pts = jax.vmap(kin.keypoints)(after)[:, 2:]
    now = jax.vmap(kin.keypoints)(joints)
    err = jnp.sum((pts - keypoint_targets(now, displacements)) ** 2, -1) * kin.mask[2:]
    weight = jnp.ones(joints.shape[0]) if weight is None else weight.astype(jnp.float32)
    total = jnp.maximum(jnp.sum(weight), 1.0)
    point = 0.5 * jnp.sum(weight * jnp.sum(err, -1)) / total / SCALE**2
    collide = jnp.sum(weight * jax.vmap(kin.self_collision)(after, joints)) / total / SCALE**2
    return point + adapter.config.self_collision * collide, {"point": point, "self_collision": collide}


def random_targets(kin: HandKinematics, key: jax.Array, n: int, joint_step: float = ActionConfig.joint_step):
    """Held-out style samples: joints j uniform in the range, dj* uniform within +-joint_step,
    and the displacements that FK(j + dj*) asks of FK(j). Returns (joints, keypoints,
    displacements (n, 5, 2, 3), dj*)."""
    k1, k2 = jax.random.split(key)
    joints = jax.random.uniform(k1, (n, kin.nu), minval=kin.lo, maxval=kin.hi)
    dj = kin.clamp(joints + jax.random.uniform(k2, (n, kin.nu), minval=-joint_step, maxval=joint_step)) - joints
    now = jax.vmap(kin.keypoints)(joints)
    after = jax.vmap(kin.keypoints)(joints + dj)
    move = (after - now)[:, 2:].reshape(n, len(FINGER_SLOTS), 2, 3)
    displacements = jnp.stack([move[:, :, 0], move[:, :, 1] - move[:, :, 0]], axis=2)
    return joints, now, displacements * kin.mask[2::2, None, None], dj


@functools.partial(jax.jit, static_argnames=("adapter", "kin", "steps", "batch"))
def train_adapter(params, adapter: Adapter, kin: HandKinematics, key: jax.Array, steps: int, batch: int):
    """`steps` Adam updates of the adapter on fresh `random_targets` batches; returns the new
    parameters and the loss per step."""
    opt = optax.adam(adapter.config.lr)

    def body(carry, k):
        params, opt_state = carry
        joints, keypoints, displacements, _ = random_targets(kin, k, batch, adapter.config.joint_step)
        (loss, _), grads = jax.value_and_grad(adapter_loss, has_aux=True)(
            params, adapter, kin, joints, keypoints, displacements
        )
        upd, opt_state = opt.update(grads, opt_state, params)
        return (optax.apply_updates(params, upd), opt_state), loss

    (params, _), losses = jax.lax.scan(body, (params, opt.init(params)), jax.random.split(key, steps))
    return params, losses


def init_adapter(adapter: Adapter, key: jax.Array):
    nu = adapter.nu
    return adapter.init(
        key, jnp.zeros((1, nu)), jnp.zeros((1, 2 + 2 * len(FINGER_SLOTS), 3)), jnp.zeros((1, len(FINGER_SLOTS), 2, 3))
    )
