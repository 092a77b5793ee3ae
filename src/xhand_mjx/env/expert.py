"""The scripted expert: the warm-up data and the baseline of learning (issue 6).

A fixed definition, the same for every hand because it acts in the hand-agnostic action space
and reads only its observation:

1. approach: move the wrist along the palm normal (palm frame +x) by `approach` of the
   translation range per step while the palm is more than `standoff` from the object (twice
   the least hand distance of the IBS points between palm and object: the IBS lies halfway)
   and fewer than two components are close to it (m_i >= 3, docs/method.md §5.2). The stand-off
   leaves the fingers room to close around the object rather than beside it;
2. close: stand still; every finger's middle keypoint moves along the palm normal and its tip
   toward a grasp centre, at the full keypoint range per step. The grasp centre is the mean of
   the object points the IBS sees (each IBS point plus its distance along its direction to the
   scene, where the nearest scene point is on the object), or `grasp_depth` in front of the
   palm centre when it sees none;
3. stop (a_s = +1) once `stop_fingers` fingers (the thumb counts; the palm does not) are
   close (m_i >= 3), or, with `stop_gap` > 0, once that many fingers are nearer than
   `stop_gap` to the object (twice the least hand distance of their IBS points on the
   object), so that the fingers close on the object before the lift test. A hand that closes
   on nothing
   keeps closing until the step limit.
   With two components close the stop always terminates (u < 1); the lift test (env.lift)
   then closes the fingers the last bit, squeezes and lifts.
The expert is memoryless: each step's action follows from that step's observation.
ExpertConfig() is this plain definition; its other knobs (off by default) add a claw pre-shape,
centring, a wrist roll and an overhead approach, and CLAW_EXPERT combines them (the variant
measured in experiments/results/expert_overhead_cpu.md); ALLEGRO_EXPERT is Allegro's setting
of the same knobs, and `expert_for(hand)` picks the one measured for a hand.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp

from xhand_mjx.env.actions import FINGER_SLOTS, ActionConfig, join_action
from xhand_mjx.env.rewards import RewardConfig, close_components
from xhand_mjx.env.state import Obs

OVERHEAD_TILT = 0.26  # rad (15 degrees): the overhead approach descends once the palm faces this near down ...
OVERHEAD_NEAR = 0.02  # m: ... and is this near over the object's centre
THUMB_REACHED = 0.015  # m: the claw's thumb tip is shaped this near its target across the palm (y, z)


@dataclasses.dataclass(frozen=True)
class ExpertConfig:
    approach: float = 0.2  # of the translation range per step (0.2 x 2.5 cm = 5 mm a step)
    standoff: float = 0.025  # m between palm and object where the approach ends
    grasp_depth: float = 0.04  # m in front of the palm centre, where the fingers close to
    stop_fingers: int = 3  # close fingers that end the closing
    stop_gap: float = 0.0  # m; > 0: a finger counts for the stop when nearer than this (0: m_i >= 3)
    # Pre-shaping options, all off by default (results: experiments/results/expert_*_cpu.md).
    # centre_fraction > 0: while approaching, the wrist also moves across the palm so that the
    # grasp centre comes to lie this fraction of the way from the palm centre to the fingers'
    # middle keypoints (palm frame z), for the fingers to curl around the object's far side;
    # 0: the approach goes straight along the palm normal.
    centre_fraction: float = 0.0
    centre_gain: float = 0.5  # of the lateral error corrected per step (within the range)
    # oppose_thumb: while approaching, the thumb's keypoints move as when closing until its tip
    # is `thumb_depth` in front of the palm (palm frame x); Shadow's thumb rests in the palm plane.
    oppose_thumb: bool = False
    thumb_depth: float = 0.03
    # tip_depth > 0: the finger tips close toward a point this far beyond the grasp centre along
    # the palm normal, inside the object rather than on the surface the IBS sees (from above,
    # the top face), so that they wrap its sides; 0: toward the grasp centre itself.
    tip_depth: float = 0.0
    # thumb_to_fingers: the thumb tip closes toward the mean tip of the other present fingers
    # (opposition across the object) instead of toward the grasp centre.
    thumb_to_fingers: bool = False
    # preshape_depth > 0: a claw pre-shape while approaching: the fingers hook (tip keypoints
    # along the palm normal) until each tip is this far in front of the palm, and the thumb tip
    # moves toward the point this far in front of the palm where centre_fraction puts the
    # object (palm y = 0) until it is that deep and within THUMB_REACHED of it across the palm,
    # to oppose the fingers; so the hand comes down with its tips beside the object rather than
    # its flat fingers on top of it.
    preshape_depth: float = 0.0
    # align_gain > 0: while approaching, the wrist rolls about the palm normal to lay the long
    # axis of the object points the IBS sees (in the palm plane) along palm y, the row of the
    # fingers, so that fingers and thumb close across the object's thin side; this fraction of
    # the angle per step (within the rotation range), and only where the seen points are
    # elongated: (l1 - l2) / (l1 + l2) of their covariance in the palm plane above align_min
    # (a cylinder seen from above is not, and is left alone), and at least 8 are seen.
    align_gain: float = 0.0
    align_min: float = 0.3
    # thumb_gap > 0 (with the claw): the thumb's pre-shape target moves from where centring puts
    # the object's centre to this far (palm -z) short of the seen object point of least palm z,
    # the object's face nearest the wrist, so that the thumb comes down beside that face,
    # opposite the hooked fingers, instead of onto the object's top.
    thumb_gap: float = 0.0
    # shape_wait < 1 (with the claw): while the pre-shape is unfinished (a present finger's tip
    # more than 5 mm short of preshape_depth, or the thumb tip more than THUMB_REACHED from its
    # target across the palm), the approach runs at this fraction of its speed (with overhead,
    # the descent waits: see wait_thumb), so that the fingers, the thumb above all
    # (its opposition joint turns 1.2 rad at 0.025 rad a step: 50 steps), are shaped before the
    # hand arrives; 1: the approach does not wait.
    shape_wait: float = 1.0
    # near_to_thumb > 0 (with centre_fraction): the centring brings the object's near face (the
    # least palm z of the seen object points) this far beyond the thumb tip along the fingers
    # (palm z), where the thumb can oppose it, instead of the grasp centre to centre_fraction x
    # the fingers' reach; across the palm (palm y) it still centres the object.
    near_to_thumb: float = 0.0
    # overhead > 0: from any start, the wrist first turns the palm to face world down and moves
    # the hand over the seen object's centre, its lowest finger tip this far above the object's
    # top (`overhead`: hover), and only then approaches along the palm normal as above; so a
    # start from the side (latitude 0, raised clear of the floor) grasps from above; with the
    # claw, the descent also waits until the claw is shaped. overhead_gain: of the angle and of
    # the offset per step (within the ranges).
    overhead: float = 0.0
    overhead_gain: float = 0.5
    wait_thumb: bool = True  # with overhead and the claw: the descent waits for the thumb's place


# The variant that lifted box_7x7x3 and cylinder_r2.5_h6 from all 24 grid poses with Shadow (CPU,
# N = 128, PhysicsConfig(impratio=10); experiments/results/expert_overhead_cpu.md): the claw with
# the object's near face at the thumb, the wrist roll and the overhead approach. Allegro never
# ends its approach with it (same file). ExpertConfig() stays the plain definition above.
CLAW_EXPERT = ExpertConfig(
    preshape_depth=0.035,
    standoff=0.015,
    tip_depth=0.02,
    centre_fraction=0.3,
    align_gain=0.5,
    near_to_thumb=0.01,
    shape_wait=0.25,
    overhead=0.015,
)

# Allegro's long, thick fingers: the claw whose descent waits only for the tips, hooked deeper
# (5 cm), stopping 3 cm off the object, fingers counted for the stop only within 8 mm of it.
# It lifted box_7x7x3 from 19 and cylinder_r2.5_h6 from 15 of the 24 grid poses (CPU, N = 128,
# experiments/results/expert_allegro_preshape_cpu.md). An earlier Allegro variant (the first
# three of these knobs) cost Shadow 4 of 16 box poses (its descent came before the thumb
# opposed); this one is not measured on Shadow. So each hand keeps its own: `expert_for`.
ALLEGRO_EXPERT = dataclasses.replace(CLAW_EXPERT, wait_thumb=False, stop_gap=0.008, standoff=0.03, preshape_depth=0.05)
EXPERTS = {"allegro": ALLEGRO_EXPERT}


def expert_for(hand_name: str) -> ExpertConfig:
    """The scripted expert measured for this hand (EXPERTS), else CLAW_EXPERT."""
    return EXPERTS.get(hand_name, CLAW_EXPERT)


def scripted_expert(obs: Obs, config: ExpertConfig = ExpertConfig(), rewards: RewardConfig = RewardConfig()):
    """Actions (E, ACTION_DIM) in [-1, 1] of the scripted expert for a batch of observations."""
    close = close_components(obs.ibs.near_object, rewards)  # (E, 6)
    n_close = jnp.sum(close, axis=-1)
    approaching = (n_close < rewards.min_close_components) & (palm_gap(obs) > config.standoff)
    n = n_close.shape[0]
    # keypoints (E, 12, 3), palm frame relative to the palm centre: rows 2.. are (middle, tip)
    fingers = obs.keypoints[:, 2:].reshape(n, len(FINGER_SLOTS), 2, 3)
    present = obs.keypoint_mask[:, 2::2]  # (E, 5)
    centre = grasp_centre(obs, config.grasp_depth)[:, None]  # (E, 1, 3)
    target = jnp.broadcast_to(centre + jnp.array([config.tip_depth, 0.0, 0.0]), fingers[:, :, 1].shape)
    if config.thumb_to_fingers:  # the thumb (last slot) aims at the other fingers' mean tip
        target = target.at[:, -1].set(non_thumb_mean(obs, fingers[:, :-1, 1]))
    is_thumb = jnp.arange(len(FINGER_SLOTS)) == len(FINGER_SLOTS) - 1
    if config.preshape_depth > 0:  # while approaching, the thumb aims where the object will be
        beside = config.centre_fraction * finger_reach(obs)
        if config.thumb_gap > 0:  # short of the object's near face, where one is seen
            near_z = near_face(obs)
            beside = jnp.where(jnp.isfinite(near_z), near_z - config.thumb_gap, beside)
        across = jnp.stack([jnp.full(n, config.preshape_depth), jnp.zeros(n), beside], axis=-1)
        target = jnp.where((approaching[:, None] & is_thumb[None])[..., None], across[:, None], target)
        tips = fingers[:, :, 1]
        # a tip is deep enough within 5 mm of preshape_depth; deeper is fine (a long thumb,
        # Allegro's, swings out past it). The thumb is shaped when deep enough and across the
        # palm within THUMB_REACHED of its target.
        deep = tips[..., 0] >= config.preshape_depth - 0.005
        shallow = jnp.any(present & ~deep, axis=-1)
        thumb_off = present[:, -1] & (
            ~deep[:, -1] | (jnp.linalg.norm(tips[:, -1, 1:] - across[:, 1:], axis=-1) > THUMB_REACHED)
        )
        unshaped = shallow | thumb_off
    else:
        shallow = unshaped = jnp.zeros(n, bool)
    toward = target - fingers[:, :, 1]
    toward = toward / jnp.maximum(jnp.linalg.norm(toward, axis=-1, keepdims=True), 1e-6)
    # the middle keypoint curls the finger in; the action moves the tip with the middle one,
    # so the tip's own part is the difference
    middle = jnp.broadcast_to(jnp.array([1.0, 0.0, 0.0]), toward.shape)
    keypoints = jnp.stack([middle, toward - middle], axis=2)
    keypoints = jnp.clip(keypoints, -1.0, 1.0) * present[:, :, None, None]
    # which fingers move: all once the approach is over; while approaching, only an unopposed
    # thumb, or with the pre-shape every finger whose tip is not yet deep enough
    opposing = approaching & config.oppose_thumb & (fingers[:, -1, 1, 0] < config.thumb_depth)
    moving = ~approaching[:, None] | (is_thumb[None] & opposing[:, None])
    if config.preshape_depth > 0:
        # a finger shapes until its tip is deep enough, the thumb until its tip is at its target
        shaping = approaching[:, None] & jnp.where(
            is_thumb[None], thumb_off[:, None], fingers[:, :, 1, 0] < config.preshape_depth
        )
        # the other fingers hook: the tip moves along the palm normal, the middle keypoint stays
        # (the distal joints bend, the finger's base stays in the palm plane)
        hook = jnp.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]) * present[:, :, None, None]
        keypoints = jnp.where((approaching[:, None] & ~is_thumb[None])[..., None, None], hook, keypoints)
        moving = moving | shaping
    keypoints = keypoints * moving[:, :, None, None]
    holding = close[:, 1:] if config.stop_gap <= 0 else finger_gaps(obs) < config.stop_gap
    stop = ~approaching & (jnp.sum(holding, axis=-1) >= config.stop_fingers)
    # the wrist's translation and rotation vector (E, 3) each, palm frame, in action units
    translation, rotation = jnp.zeros((n, 3)), jnp.zeros((n, 3))
    speed = jnp.where(unshaped, config.shape_wait * config.approach, config.approach)
    translation = translation.at[:, 0].set(jnp.where(approaching, speed, 0.0))  # along the palm normal
    if config.centre_fraction > 0:  # 0: the approach goes straight along the palm normal
        translation = translation.at[:, 1:3].set(
            jnp.where(approaching[:, None], centring(obs, centre[:, 0], config), 0.0)
        )
    if config.align_gain > 0:  # a roll about the palm normal
        rotation = rotation.at[:, 0].set(jnp.where(approaching, alignment(obs, centre[:, 0], config), 0.0))
    if config.overhead > 0:  # first over the object, palm down; then the descent above
        hover, move, tilt = overhead(obs, centre[:, 0], config)
        # the descent waits for the claw's shape too (with wait_thumb=False only for the tips'
        # depth, not for the thumb's place across the palm, which Allegro's never reaches)
        hovering = approaching & (hover | (unshaped if config.wait_thumb else shallow))
        translation = jnp.where(hovering[:, None], move, translation)
        rotation = rotation.at[:, 1:3].set(jnp.where(approaching[:, None], tilt, 0.0))
    return join_action(translation, rotation, keypoints, jnp.where(stop, 1.0, -1.0))


def centring(
    obs: Obs, centre: jax.Array, config: ExpertConfig, translation_range: float = ActionConfig.translation
) -> jax.Array:
    """(E, 2) wrist translation actions along palm y, z (fractions of the range) that move the
    grasp centre `centre` (E, 3, palm frame) toward its target across the palm: y = 0 and z =
    `centre_fraction` x the mean z of the present non-thumb fingers' middle keypoints (with
    `near_to_thumb`, z: the near face to that far beyond the thumb tip)."""
    # the object appears where it is; the wrist moves the other way to bring it to the target
    move = config.centre_gain * centring_error(obs, centre, config) / translation_range
    seen = jnp.any(on_object(obs), axis=-1)  # else `centre` is grasp_centre's fallback guess
    return jnp.where(seen[:, None], jnp.clip(move, -1.0, 1.0), 0.0)


def centring_error(obs: Obs, centre: jax.Array, config: ExpertConfig) -> jax.Array:
    """(E, 2) m: how far (palm y, z) the object lies from where `centring` brings it."""
    reach = finger_reach(obs)
    target = jnp.stack([jnp.zeros_like(reach), config.centre_fraction * reach], axis=-1)
    error = centre[:, 1:3] - target
    if config.near_to_thumb > 0:  # z: the near face to near_to_thumb beyond the thumb tip
        near_z, thumb_z = near_face(obs), obs.keypoints[:, -1, 2]
        usable = jnp.isfinite(near_z) & obs.keypoint_mask[:, -1]
        error = error.at[:, 1].set(jnp.where(usable, near_z - (thumb_z + config.near_to_thumb), error[:, 1]))
    return error


def alignment(
    obs: Obs, centre: jax.Array, config: ExpertConfig, rotation_range: float = ActionConfig.rotation
) -> jax.Array:
    """(E,) wrist roll actions about the palm normal (palm x, fractions of the range) that turn
    the long axis of the seen object points (their covariance in the palm y-z plane about their
    mean `centre` (E, 3), `grasp_centre`) onto palm y: `align_gain` x its angle from y, the
    smaller of the two turns (the axis has no sign). Zero where fewer than 8 points are seen or
    their spread is rounder than `align_min`."""
    seen = on_object(obs)
    count = jnp.sum(seen, axis=-1)
    d = jnp.where(seen[..., None], witness_points(obs)[..., 1:3] - centre[:, None, 1:3], 0.0)  # (E, N, 2)
    c_yy, c_zz, c_yz = (jnp.sum(d[..., 0] ** 2, -1), jnp.sum(d[..., 1] ** 2, -1), jnp.sum(d[..., 0] * d[..., 1], -1))
    angle = 0.5 * jnp.arctan2(2.0 * c_yz, c_yy - c_zz)  # of the major axis from palm y, in (-pi/2, pi/2]
    elongation = jnp.sqrt((c_yy - c_zz) ** 2 + 4.0 * c_yz**2) / jnp.maximum(c_yy + c_zz, 1e-12)
    # a hand rolled by phi about x sees a fixed axis at angle - phi: roll by the angle itself
    move = jnp.clip(config.align_gain * angle / rotation_range, -1.0, 1.0)
    return jnp.where((count >= 8) & (elongation > config.align_min), move, 0.0)


def overhead(
    obs: Obs,
    centre: jax.Array,
    config: ExpertConfig,
    translation_range: float = ActionConfig.translation,
    rotation_range: float = ActionConfig.rotation,
):
    """The overhead approach: (hover (E,) bool, translation (E, 3), tilt (E, 2): rotation about
    palm y, z), actions as fractions of their ranges.

    The tilt turns the palm normal toward world down (obs.up is world up in the palm frame), by
    `overhead_gain` x the angle between them about their common normal. Hover is true while
    that angle exceeds OVERHEAD_TILT or the object lies more than OVERHEAD_NEAR (horizontally)
    from where `centring` wants it; while hovering the wrist moves (`overhead_gain` x the offset)
    to where it would be then, with the lowest present finger tip (or the palm centre, if none is
    lower) `overhead` above the seen object's top, instead of descending."""
    up = obs.up
    down = -up
    angle = jnp.arccos(jnp.clip(down[:, 0], -1.0, 1.0))
    axis = jnp.stack([-down[:, 2], down[:, 1]], axis=-1)  # e_x cross down: (0, -down_z, down_y)
    norm = jnp.linalg.norm(axis, axis=-1, keepdims=True)
    # a palm facing straight up has no common normal with down: turn about palm y
    axis = jnp.where(norm > 1e-6, axis / jnp.maximum(norm, 1e-9), jnp.array([1.0, 0.0]))
    tilt = jnp.clip(config.overhead_gain * angle[:, None] * axis / rotation_range, -1.0, 1.0)
    seen = on_object(obs)
    any_seen = jnp.any(seen, axis=-1)
    top = jnp.max(jnp.where(seen, jnp.einsum("end,ed->en", witness_points(obs), up), -jnp.inf), axis=-1)
    top = jnp.where(any_seen, top, 0.0)  # no -inf into the arithmetic below (the result is masked)
    # where centring wants the object (and the approach, along the palm normal, the object
    # itself), seen from the palm centre, horizontally
    error = jnp.concatenate([centre[:, :1], centring_error(obs, centre, config)], axis=-1)
    across = error - jnp.einsum("ed,ed->e", error, up)[:, None] * up
    # the lowest present finger tip (or the palm centre) `overhead` above the object's top
    tips = jnp.einsum("ekd,ed->ek", obs.keypoints[:, 3::2], up)
    lowest = jnp.min(jnp.where(obs.keypoint_mask[:, 3::2], tips, 0.0), axis=-1, initial=0.0)
    target = across + (top - lowest + config.overhead)[:, None] * up
    move = jnp.clip(config.overhead_gain * target / translation_range, -1.0, 1.0)
    far = jnp.linalg.norm(across, axis=-1) > OVERHEAD_NEAR
    hover = any_seen & ((angle > OVERHEAD_TILT) | far)
    return hover, jnp.where(any_seen[:, None], move, 0.0), jnp.where(any_seen[:, None], tilt, 0.0)


def non_thumb_mean(obs: Obs, values: jax.Array) -> jax.Array:
    """The mean of per-slot `values` (E, 4, ...) over the present non-thumb finger slots."""
    present = obs.keypoint_mask[:, 2:-2:2].reshape(values.shape[:2] + (1,) * (values.ndim - 2))
    return jnp.sum(jnp.where(present, values, 0.0), axis=1) / jnp.maximum(jnp.sum(present, axis=1), 1)


def finger_reach(obs: Obs) -> jax.Array:
    """(E,) m: the mean palm-frame z (along the fingers) of the present non-thumb fingers'
    middle keypoints."""
    return non_thumb_mean(obs, obs.keypoints[:, 2:-2:2, 2])


def component_gaps(obs: Obs) -> jax.Array:
    """(E, 6) m: per component slot (palm, pinky .. thumb), twice the least hand distance
    (feature channel 9) of its IBS points on the object (the IBS lies halfway); inf where the
    IBS has none."""
    between = on_object(obs)[..., None] & (obs.ibs.slot[..., None] == jnp.arange(1 + len(FINGER_SLOTS)))
    return 2.0 * jnp.min(jnp.where(between, obs.ibs.features[..., 9:10], jnp.inf), axis=-2)


def palm_gap(obs: Obs) -> jax.Array:
    """(E,) m: the palm's gap to the object (`component_gaps`, slot 0)."""
    return component_gaps(obs)[:, 0]


def finger_gaps(obs: Obs) -> jax.Array:
    """(E, 5) m: the fingers' gaps to the object (`component_gaps`, slots 1-5)."""
    return component_gaps(obs)[:, 1:]


def near_face(obs: Obs) -> jax.Array:
    """(E,) m: the least palm-frame z (toward the wrist) of the object points the IBS sees
    (`witness_points` where `on_object`): the object's face nearest the wrist; inf where none."""
    return jnp.min(jnp.where(on_object(obs), witness_points(obs)[..., 2], jnp.inf), axis=-1)


def on_object(obs: Obs) -> jax.Array:
    """(E, N) bool: valid IBS points whose nearest scene point is on the object (channel 12)."""
    return obs.ibs.valid & (obs.ibs.features[..., 12] > 0.5)


def grasp_centre(obs: Obs, depth: float) -> jax.Array:
    """(E, 3) palm frame: the mean object point seen by the IBS (`witness_points` where
    `on_object`), or (depth, 0, 0) where it sees none."""
    seen = on_object(obs)
    witness = witness_points(obs)
    count = jnp.sum(seen, axis=-1, keepdims=True)
    mean = jnp.sum(jnp.where(seen[..., None], witness, 0.0), axis=-2) / jnp.maximum(count, 1)
    return jnp.where(count > 0, mean, jnp.array([depth, 0.0, 0.0]))


def witness_points(obs: Obs) -> jax.Array:
    """(E, N, 3) palm frame: each IBS point's nearest scene point (feature channels 0-2
    position, 6-8 unit direction toward the nearest surface, 10 signed scene distance); on the
    object where `on_object`. The direction points at the surface from outside and from inside
    alike (geometry.scene_distance), so the step is the distance's magnitude."""
    f = obs.ibs.features
    return f[..., 0:3] + f[..., 6:9] * jnp.abs(f[..., 10:11])


@functools.cache
def expert_policy(config: ExpertConfig = ExpertConfig(), rewards: RewardConfig = RewardConfig()):
    """The expert as a policy `(params, obs, key) -> actions` (env.evaluate's form; params and
    key are unused: it is deterministic). The same configs give the same function, so a
    compiled evaluation is reused."""

    def policy(params, obs: Obs, key: jax.Array) -> jax.Array:
        del params, key
        return scripted_expert(obs, config, rewards)

    return policy
