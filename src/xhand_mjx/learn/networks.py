"""The hand-agnostic policy and the multi-head critic (docs/method.md §9, §10.1; issue 6).

Both read an observation (env.state.Obs) as one token per component slot: the palm and the five
finger slots pinky .. thumb (geometry.hand_distance.SLOTS). A token is built from

- a PointNet over that component's IBS points (the valid points whose nearest hand point is on
  it): a per-point MLP over the 13 geometric feature channels (0-12; the one-hot 13-17 only says
  which token a point belongs to, which the grouping already did), max-pooled over the points;
  a component that sees no point gets zeros;
- an MLP over its two keypoints (the palm: root and centre; a finger: middle and tip) and the
  world up-vector, all in the palm frame;
- a learned embedding of the slot (palm, pinky, ..., thumb), so that one set of weights knows
  which finger it looks at, and a hand without a pinky only drops a token.

A transformer encoder mixes the tokens; absent fingers are masked out of the attention, so
their inputs (padding) cannot change any output. Decoders:

- policy: a per-finger decoder (shared weights, applied to each finger token) gives that
  finger's middle and tip keypoint displacements; a global decoder on the palm token gives the
  wrist translation and rotation and the stop value. Outputs are the mean and log-std of a
  tanh-Gaussian over the env's 37 action entries in [-1, 1] (env.actions.ACTION_DIM; the env
  scales them by its ranges); an absent finger's entries are 0 and leave the log-probability;
- critic: the action of each component joins its token (palm: wrist and stop; finger: its six
  keypoint entries); heads Q_g on the palm token and Q_c^i on token i (docs/method.md §9.3). An
  ensemble axis (twin critics by default) comes from nn.vmap.

Sizes are config knobs (NetConfig); the default is the issue's: PointNet 64-128-256, tokens of
128, 2 layers of 4 heads.

Signal scales (NetConfig knobs, off by default):

- `length_scale`: the inputs that are lengths (IBS channels 0-2 position and 9-10 signed
  distances, and the keypoints, all in metres) are divided by this length before the first
  layers. In metres they are 0.001-0.2, and the 1-5 mm where contact matters are 1e-3 of an
  input unit, beside unit vectors and 0/1 flags on the same first layer. A fixed physical scale
  rather than running statistics: the channels have known units and ranges, the same for every
  hand and object; a fixed scale has no state to keep in the train state, checkpoint or export
  with the policy (it travels in the NetConfig of policy.json), and the critic's inputs do not
  drift as statistics of a growing replay move under it.
- `critic_layer_norm`: LayerNorm after each hidden layer of the critic's decoders (before the
  ReLU), as in LayerNorm critics of fast off-policy learners; it bounds the features that the
  Q heads read whatever the scale of the returns. The policy's decoders are unchanged.

Point encoder sharing (`point_sharing`, a speed knob; "own" by default). The per-point MLP runs
over every IBS point of the batch, (B, N, P) activations, and dominates an update's cost; it
reads only the observation (the critic's action joins the keypoint MLP), so its pooled output
can be computed once per observation batch and read by several networks:

- "own": the policy and each critic of the ensemble run their own PointNet (the original
  layout; every checkpoint of it loads as before).
- "critic": the ensemble has one PointNet (`PointEncoder`, parameters under "points" beside
  the vmapped critics) whose pooled features every critic member reads; the critic loss of all
  heads trains it. The policy keeps its own.
- "all": as "critic", and the policy reads the critic's pooled features too, through a
  stop-gradient in the update (learn.sac): the critic's loss trains the encoder, the actor's
  loss only the policy's own layers. The policy's parameter tree keeps its own copy of the
  PointNet (the "own" layout), overwritten by the critic's after every update (`sac_networks`'
  tie), so that acting, checkpoints and exports read the policy's tree alone as before.

The target critics' encoder is the target parameters' own (Polyak-averaged with the rest).
"""

from __future__ import annotations

import dataclasses
import functools

import flax.linen as nn
import jax
import jax.numpy as jnp

from xhand_mjx.env import actions
from xhand_mjx.env.actions import FINGER_SLOTS

N_COMPONENTS = 1 + len(FINGER_SLOTS)  # palm + finger slots
POINT_CHANNELS = 13  # IBS feature channels 0-12 (13-17 are the slot one-hot)
LENGTH_CHANNELS = (0, 1, 2, 9, 10)  # of those, the lengths (m): position, signed hand and scene distances
WRIST = actions.WRIST.stop  # action entries before it: wrist translation (3) and rotation (3)
KEYPOINT_ACTIONS = actions.KEYPOINTS_PER_FINGER  # per finger: middle (3) and tip (3) displacement
STOP = actions.STOP  # the last entry: a_s
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0  # the predecessor's clamp (docs/method.md §9.2)


@dataclasses.dataclass(frozen=True)
class NetConfig:
    point_mlp: tuple[int, ...] = (64, 128, 256)  # PointNet per-point layers (max-pooled after the last)
    keypoint_mlp: tuple[int, ...] = (128,)  # keypoint MLP hidden layers
    width: int = 128  # token width
    layers: int = 2  # transformer encoder layers
    heads: int = 4
    ffn: int = 256  # transformer feed-forward width
    decoder: tuple[int, ...] = (256, 256)  # decoder hidden layers (policy and critic heads)
    ensemble: int = 2  # critics (twin)
    # speed knobs (outputs unchanged up to rounding; experiments/bench/bench_learning.py --variants):
    point_dtype: str = "float32"  # the per-point MLP's compute dtype ("bfloat16": half its memory traffic)
    pool_grad: str = (
        "one_pass"  # the pooling's gradient: "one_pass" (slot_max) or jnp.max's ("autodiff", a pass per slot)
    )
    pool_fwd: str = "masked"  # the pooling itself: "masked" (a masked max per slot) or "segment" (one scatter-max pass)
    # signal scales (module docstring):
    length_scale: float = 1.0  # m: the length inputs are divided by it (1: metres, as the env gives them)
    critic_layer_norm: bool = False  # LayerNorm in the critic's decoders
    # which networks share one point encoder (module docstring): "own", "critic" or "all"
    point_sharing: str = "own"

    def __post_init__(self):
        if self.point_sharing not in POINT_SHARING:
            raise ValueError(f"point_sharing {self.point_sharing!r} is none of {POINT_SHARING}")


POINT_SHARING = ("own", "critic", "all")


@jax.tree_util.register_dataclass
@dataclasses.dataclass
class Tokens:
    """Network input, batch-first: what `tokens_from_obs` extracts from an env.state.Obs."""

    points: jax.Array  # (B, N, 13) IBS feature channels 0-12
    point_slot: jax.Array  # (B, N) int32 component slot of each point, -1 where not valid
    keypoints: jax.Array  # (B, 6, 2, 3) per component: (root, centre) or (middle, tip), palm frame
    present: jax.Array  # (B, 6) bool: the component exists (the palm always does)
    up: jax.Array  # (B, 3) world up in the palm frame


def tokens_from_obs(obs) -> Tokens:
    """The network input of a batch of observations (env.state.Obs with a leading env axis)."""
    ibs = obs.ibs
    b = obs.keypoints.shape[0]
    return Tokens(
        points=ibs.features[..., :POINT_CHANNELS],
        point_slot=jnp.where(ibs.valid, ibs.slot, -1).astype(jnp.int32),
        keypoints=obs.keypoints.reshape(b, N_COMPONENTS, 2, 3),
        present=obs.keypoint_mask[:, ::2],
        up=obs.up,
    )


def action_mask(present: jax.Array) -> jax.Array:
    """(B, ACTION_DIM) bool: the action entries that exist for these components (wrist, stop and
    the present fingers' keypoints)."""
    fingers = jnp.repeat(present[:, 1:], KEYPOINT_ACTIONS, axis=-1)
    always = jnp.ones(present.shape[:1] + (WRIST,), bool)
    return jnp.concatenate([always, fingers, jnp.ones_like(always[:, :1])], axis=-1)


def actor_head(policy: Policy):
    """The policy as learn.sac reads an actor: (params, tokens, features=None) -> (mean,
    log_std, mask). `features`, the critic's pooled point features of these tokens, replace the
    policy's own PointNet where the policy shares the critic's (point_sharing "all"); otherwise
    they are ignored."""
    reads_features = policy.config.point_sharing == "all"

    def actor(params, tokens: Tokens, features: jax.Array | None = None):
        mean, log_std = policy.apply(params, tokens, features if reads_features else None)
        return mean, log_std, action_mask(tokens.present)

    return actor


def sac_networks(policy: Policy, critic: CriticEnsemble) -> dict:
    """The keyword arguments of learn.sac.Sac for these networks: `actor` and `critic`, and
    where the critic's point encoder is shared (point_sharing "critic" or "all") `encode`
    (critic params, tokens) -> pooled point features and `tie` (actor params, critic params)
    -> actor params whose PointNet copy is the critic's ("all"; the identity for "critic")."""
    c = critic.config
    if policy.config.point_sharing != c.point_sharing:
        raise ValueError(
            f"the policy's point_sharing {policy.config.point_sharing!r} is not the critic's {c.point_sharing!r}"
        )
    heads = {"actor": actor_head(policy), "critic": critic.apply}
    if c.point_sharing == "own":
        return heads
    encoder = PointEncoder(c)

    def encode(critic_params, tokens: Tokens) -> jax.Array:
        return encoder.apply({"params": critic_params["params"][SHARED_POINTS]}, tokens)

    def tie(actor_params, critic_params):
        if c.point_sharing != "all":
            return actor_params
        shared = critic_params["params"][SHARED_POINTS][POINT_MLP]
        own = actor_params["params"][TOKEN_ENCODER]
        return {**actor_params, "params": {**actor_params["params"], TOKEN_ENCODER: {**own, POINT_MLP: shared}}}

    return heads | {"encode": encode, "tie": tie}


class MLP(nn.Module):
    sizes: tuple[int, ...]
    final_activation: bool = True
    dtype: str | None = None  # compute dtype (the parameters stay float32); None: the input's
    layer_norm: bool = False  # LayerNorm before each activation

    @nn.compact
    def __call__(self, x):
        for i, size in enumerate(self.sizes):
            x = nn.Dense(size, kernel_init=nn.initializers.xavier_uniform(), dtype=self.dtype)(x)
            if i < len(self.sizes) - 1 or self.final_activation:
                if self.layer_norm:
                    x = nn.LayerNorm(dtype=self.dtype)(x)
                x = nn.relu(x)
        return x


def scaled_lengths(inp: Tokens, length_scale: float) -> tuple[jax.Array, jax.Array]:
    """(points, keypoints) with their length channels divided by `length_scale` (m); as they
    are at 1."""
    if length_scale == 1.0:
        return inp.points, inp.keypoints
    per_channel = jnp.ones(POINT_CHANNELS).at[jnp.asarray(LENGTH_CHANNELS)].set(1.0 / length_scale)
    return inp.points * per_channel, inp.keypoints / length_scale


def slot_max_reference(x: jax.Array, slot: jax.Array, n_slots: int) -> jax.Array:
    """(B, n_slots, P): the max of x (B, N, P) >= 0 over the points of each slot (slot (B, N),
    -1: no slot), 0 for a slot without points. One slot at a time: the select fuses into the
    reduction, no (B, N, n_slots, P) array; its autodiff gradient is one (B, N, P) pass per slot."""
    return jnp.stack([jnp.max(jnp.where((slot == i)[..., None], x, 0.0), axis=1) for i in range(n_slots)], axis=1)


def slot_max_segment(x: jax.Array, slot: jax.Array, n_slots: int) -> jax.Array:
    """`slot_max_reference` in one pass over the points: a scatter-max of every point into
    segment b * n_slots + slot (points of no slot into one more segment, dropped). An empty
    segment's max is -inf, so the clamp at 0 (exact for x >= 0) gives the reference's 0."""
    b, n, p = x.shape
    ids = jnp.where(slot >= 0, slot + n_slots * jnp.arange(b)[:, None], b * n_slots)
    out = jax.ops.segment_max(x.reshape(b * n, p), ids.reshape(-1), num_segments=b * n_slots + 1)
    return jnp.maximum(out[: b * n_slots].reshape(b, n_slots, p), 0)


_POOL_FORWARD = {"masked": slot_max_reference, "segment": slot_max_segment}


@functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3))
def slot_max(x: jax.Array, slot: jax.Array, n_slots: int, forward: str = "masked") -> jax.Array:
    """`slot_max_reference` (computed by `_POOL_FORWARD[forward]`), whose gradient is one pass
    over the points: each point reads its own slot's max and output gradient, and takes the
    gradient where it is that max. (A tie of points at a positive max gives each the whole
    gradient where jnp.max splits it; ties at 0, a ReLU's zeros, get none through the ReLU
    either way. In float32 positive ties are rare; with point_dtype bfloat16 (8 bits of
    mantissa) they are not, and those gradients count once per tied point.)"""
    return _POOL_FORWARD[forward](x, slot, n_slots)


def _slot_max_fwd(x, slot, n_slots, forward):
    pooled = _POOL_FORWARD[forward](x, slot, n_slots)
    return pooled, (x, slot, pooled)


def _slot_max_bwd(n_slots, forward, res, g):
    x, slot, pooled = res
    at_slot = jax.vmap(lambda per_slot, s: per_slot[s])  # (n_slots, P)[(N,)] -> (N, P), per batch row
    index = jnp.clip(slot, 0, n_slots - 1)
    is_max = (slot >= 0)[..., None] & (x == at_slot(pooled, index))
    return jnp.where(is_max, at_slot(g, index), 0.0).astype(x.dtype), None


slot_max.defvjp(_slot_max_fwd, _slot_max_bwd)


def pooled_points(point_mlp: MLP, inp: Tokens, c: NetConfig) -> jax.Array:
    """(B, 6, P) float32: `point_mlp` over every IBS point (the length channels scaled), its
    output max-pooled over each component's points (0 where a component has none)."""
    points, _ = scaled_lengths(inp, c.length_scale)
    per_point = point_mlp(points)  # (B, N, P), ReLU: >= 0
    if c.pool_grad == "autodiff":  # the reference: jnp's own gradient of the forward
        pooled = _POOL_FORWARD[c.pool_fwd](per_point, inp.point_slot, N_COMPONENTS)
    else:
        pooled = slot_max(per_point, inp.point_slot, N_COMPONENTS, c.pool_fwd)
    return pooled.astype(jnp.float32)


# parameter names: the critic's shared encoder, and the PointNet inside it and inside a TokenEncoder
SHARED_POINTS, POINT_MLP, TOKEN_ENCODER = "points", "MLP_0", "TokenEncoder_0"


class PointEncoder(nn.Module):
    """The PointNet of a TokenEncoder on its own: (B, 6, P) pooled point features, its
    parameters laid out as the TokenEncoder's (under POINT_MLP), so that one can be copied into
    the other."""

    config: NetConfig

    @nn.compact
    def __call__(self, inp: Tokens) -> jax.Array:
        return pooled_points(
            MLP(self.config.point_mlp, dtype=self.config.point_dtype, name=POINT_MLP), inp, self.config
        )


class TokenEncoder(nn.Module):
    """Tokens (B, 6, width) from the input, plus per-token extras (B, 6, k) joined to the
    keypoint MLP's input (the critic's per-component action); the transformer over them.
    `pooled` (B, 6, P): point features computed elsewhere (a shared PointEncoder's), in place of
    this encoder's own PointNet, which then neither runs nor has parameters."""

    config: NetConfig

    @nn.compact
    def __call__(self, inp: Tokens, extra: jax.Array | None = None, pooled: jax.Array | None = None) -> jax.Array:
        c = self.config
        _, keypoints = scaled_lengths(inp, c.length_scale)
        point_mlp = MLP(c.point_mlp, dtype=c.point_dtype)  # named POINT_MLP whether it runs or not
        if pooled is None:
            pooled = pooled_points(point_mlp, inp, c)
        b = inp.keypoints.shape[0]
        up = jnp.broadcast_to(inp.up[:, None, :], (b, N_COMPONENTS, 3))
        kp_in = [keypoints.reshape(b, N_COMPONENTS, 6), up]
        if extra is not None:
            kp_in.append(extra)
        kp = MLP(c.keypoint_mlp)(jnp.concatenate(kp_in, axis=-1))
        # padded (absent) slots: their inputs are zeroed so that nothing of them reaches a token
        x = jnp.where(inp.present[..., None], jnp.concatenate([pooled, kp], axis=-1), 0.0)
        x = nn.Dense(c.width)(x)
        x = x + nn.Embed(N_COMPONENTS, c.width)(jnp.arange(N_COMPONENTS))[None]
        attend = inp.present[:, None, None, :] & inp.present[:, None, :, None]  # (B, 1, 6, 6)
        for _ in range(c.layers):
            h = nn.LayerNorm()(x)
            x = x + nn.MultiHeadDotProductAttention(num_heads=c.heads, qkv_features=c.width)(h, h, mask=attend)
            h = nn.LayerNorm()(x)
            x = x + nn.Dense(c.width)(nn.relu(nn.Dense(c.ffn)(h)))
        return nn.LayerNorm()(x)


class Policy(nn.Module):
    """(mean, log_std) of the pre-tanh Gaussian over the action, each (B, ACTION_DIM); absent
    fingers' entries are 0 (mean) and LOG_STD_MIN (log-std)."""

    config: NetConfig = NetConfig()

    @nn.compact
    def __call__(self, inp: Tokens, pooled: jax.Array | None = None):
        """`pooled`: the critic's point features of `inp` in place of the own PointNet's
        (point_sharing "all", in the update); None: the own PointNet's (acting, export)."""
        c = self.config
        tokens = TokenEncoder(c)(inp, pooled=pooled)
        fingers = MLP(c.decoder + (2 * KEYPOINT_ACTIONS,), final_activation=False)(tokens[:, 1:])  # (B, 5, 12)
        wrist = MLP(c.decoder + (2 * (WRIST + 1),), final_activation=False)(tokens[:, 0])  # (B, 14)
        b = tokens.shape[0]
        mean = jnp.concatenate(
            [wrist[:, :WRIST], fingers[..., :KEYPOINT_ACTIONS].reshape(b, -1), wrist[:, WRIST : WRIST + 1]], axis=-1
        )
        log_std = jnp.concatenate(
            [
                wrist[:, WRIST + 1 : 2 * WRIST + 1],
                fingers[..., KEYPOINT_ACTIONS:].reshape(b, -1),
                wrist[:, 2 * WRIST + 1 :],
            ],
            axis=-1,
        )
        mask = action_mask(inp.present)
        log_std = jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)
        return jnp.where(mask, mean, 0.0), jnp.where(mask, log_std, LOG_STD_MIN)


def per_component_action(action: jax.Array) -> jax.Array:
    """(B, 6, 7): the palm's wrist and stop entries, each finger's six keypoint entries (+ a 0)."""
    b = action.shape[0]
    palm = jnp.concatenate([action[:, :WRIST], action[:, STOP:]], axis=-1)[:, None]
    fingers = action[:, WRIST:STOP].reshape(b, len(FINGER_SLOTS), KEYPOINT_ACTIONS)
    fingers = jnp.concatenate([fingers, jnp.zeros_like(fingers[..., :1])], axis=-1)
    return jnp.concatenate([palm, fingers], axis=1)


class Critic(nn.Module):
    """One critic: (B, 1 + 6) = (Q_g, Q_c^0 .. Q_c^5); Q_c^i of an absent component is 0.
    `pooled`: the ensemble's shared point features (TokenEncoder)."""

    config: NetConfig = NetConfig()

    @nn.compact
    def __call__(self, inp: Tokens, action: jax.Array, pooled: jax.Array | None = None):
        c = self.config
        tokens = TokenEncoder(c)(inp, per_component_action(action * action_mask(inp.present)), pooled)
        decoder = functools.partial(MLP, c.decoder + (1,), final_activation=False, layer_norm=c.critic_layer_norm)
        q_g = decoder()(tokens[:, 0])
        q_c = decoder()(tokens)[..., 0] * inp.present
        return jnp.concatenate([q_g, q_c], axis=-1)


class CriticEnsemble(nn.Module):
    """`config.ensemble` critics with their own weights: (ensemble, B, 7). With a shared point
    encoder (point_sharing "critic" or "all") one PointEncoder, under SHARED_POINTS, feeds every
    critic; `pooled` given (its output, computed once for several calls: learn.sac) skips it."""

    config: NetConfig = NetConfig()

    @nn.compact
    def __call__(self, inp: Tokens, action: jax.Array, pooled: jax.Array | None = None):
        c = self.config
        if c.point_sharing == "own":
            if pooled is not None:
                raise ValueError("pooled point features given to critics that each have their own PointNet")
        elif pooled is None:
            pooled = PointEncoder(c, name=SHARED_POINTS)(inp)
        ensemble = nn.vmap(
            Critic,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=0,
            axis_size=c.ensemble,
        )
        return ensemble(c)(inp, action, pooled)


def sample_action(mean: jax.Array, log_std: jax.Array, mask: jax.Array, key: jax.Array):
    """A tanh-Gaussian sample (B, D) in [-1, 1] and its log-probability (B,), over the entries
    where `mask` (absent fingers' entries are 0 and add nothing)."""
    std = jnp.exp(log_std)
    u = mean + std * jax.random.normal(key, mean.shape)
    return squashed(u, mean, log_std, mask)


def squashed(u: jax.Array, mean: jax.Array, log_std: jax.Array, mask: jax.Array):
    """tanh(u) and the log-probability of it under the tanh-Gaussian (mean, log_std)."""
    a = jnp.tanh(u)
    z = (u - mean) * jnp.exp(-log_std)
    gauss = -0.5 * z**2 - log_std - 0.5 * jnp.log(2.0 * jnp.pi)
    # log |d tanh / du| = log(1 - tanh^2), in the overflow-free form 2 (log 2 - u - softplus(-2u))
    jacobian = 2.0 * (jnp.log(2.0) - u - jax.nn.softplus(-2.0 * u))
    return jnp.where(mask, a, 0.0), jnp.sum(jnp.where(mask, gauss - jacobian, 0.0), axis=-1)
