"""The policy and critic networks: shapes, masking of absent fingers and points, the
tanh-Gaussian log-probability (against a finite-difference change of variables), the one-pass
pooling, the speed knobs and the shared point encoder's equivalence to per-network ones."""

import dataclasses

import flax.traverse_util
import jax
import jax.numpy as jnp
import numpy as np

from xhand_mjx.env.actions import ACTION_DIM
from xhand_mjx.learn.networks import (
    N_COMPONENTS,
    POINT_CHANNELS,
    CriticEnsemble,
    NetConfig,
    PointEncoder,
    Policy,
    Tokens,
    action_mask,
    actor_head,
    sac_networks,
    sample_action,
    slot_max,
    slot_max_reference,
    slot_max_segment,
)

SMALL = NetConfig(point_mlp=(16, 32), keypoint_mlp=(16,), width=32, layers=2, heads=2, ffn=32, decoder=(32,))


def random_tokens(key, b=3, n=64, present=None):
    k1, k2, k3, k4 = jax.random.split(key, 4)
    if present is None:
        present = jnp.ones((b, N_COMPONENTS), bool)
    slot = jax.random.randint(k2, (b, n), -1, N_COMPONENTS)
    # no point belongs to an absent component (the IBS only has points on the hand's own parts)
    slot = jnp.where(jnp.take_along_axis(present, jnp.maximum(slot, 0), axis=1), slot, -1)
    up = jax.random.normal(k4, (b, 3))
    return Tokens(
        points=jax.random.normal(k1, (b, n, POINT_CHANNELS)),
        point_slot=slot.astype(jnp.int32),
        keypoints=jax.random.normal(k3, (b, N_COMPONENTS, 2, 3)) * 0.05,
        present=present,
        up=up / jnp.linalg.norm(up, axis=-1, keepdims=True),
    )


def test_policy_and_critic_shapes_and_the_absent_finger_entries():
    key = jax.random.PRNGKey(0)
    present = jnp.array([[True] * 6, [True, False, True, True, True, True], [True, False, False, True, True, True]])
    inp = random_tokens(key, present=present)
    policy, critic = Policy(SMALL), CriticEnsemble(SMALL)
    p_params = policy.init(key, inp)
    mean, log_std = policy.apply(p_params, inp)
    assert mean.shape == log_std.shape == (3, ACTION_DIM)
    mask = action_mask(present)
    assert int(mask[1].sum()) == ACTION_DIM - 6 and int(mask[2].sum()) == ACTION_DIM - 12
    assert np.all(np.asarray(mean)[~np.asarray(mask)] == 0.0)
    action, logp = sample_action(mean, log_std, mask, key)
    assert action.shape == (3, ACTION_DIM) and logp.shape == (3,)
    assert np.all(np.abs(np.asarray(action)) <= 1.0) and np.all(np.asarray(action)[~np.asarray(mask)] == 0.0)
    c_params = critic.init(key, inp, action)
    q = critic.apply(c_params, inp, action)
    assert q.shape == (SMALL.ensemble, 3, 1 + N_COMPONENTS)
    assert np.all(np.asarray(q)[:, 1, 2] == 0.0) and np.all(np.asarray(q)[:, 2, 2:4] == 0.0)
    # the twin critics have their own weights
    assert not np.allclose(np.asarray(q[0]), np.asarray(q[1]))


def test_padding_and_masked_points_leave_every_output_unchanged():
    """A 4-finger hand (no pinky): whatever sits in the pinky's keypoint slot, in the action's
    pinky entries and in points that are not valid must not change any output."""
    key = jax.random.PRNGKey(1)
    present = jnp.tile(jnp.array([[True, False, True, True, True, True]]), (2, 1))
    inp = random_tokens(key, b=2, present=present)
    policy, critic = Policy(SMALL), CriticEnsemble(SMALL)
    p_params = policy.init(key, inp)
    action = jnp.tanh(jax.random.normal(key, (2, ACTION_DIM)))
    c_params = critic.init(key, inp, action)
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(7), 3)
    invalid = inp.point_slot < 0
    assert bool(invalid.any())
    perturbed = Tokens(
        points=jnp.where(invalid[..., None], jax.random.normal(k1, inp.points.shape) * 10.0, inp.points),
        point_slot=inp.point_slot,
        keypoints=inp.keypoints.at[:, 1].set(jax.random.normal(k2, (2, 2, 3))),
        present=present,
        up=inp.up,
    )
    poked = action.at[:, 6:12].set(jax.random.uniform(k3, (2, 6), minval=-1, maxval=1))
    for a, b in zip(policy.apply(p_params, inp), policy.apply(p_params, perturbed), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(
        np.asarray(critic.apply(c_params, inp, action)), np.asarray(critic.apply(c_params, perturbed, poked))
    )
    # and the check can fail: a valid point moved does change the outputs
    moved = Tokens(
        points=inp.points.at[:, :, 0].add(jnp.where(invalid, 0.0, 1.0)),
        point_slot=inp.point_slot,
        keypoints=inp.keypoints,
        present=present,
        up=inp.up,
    )
    assert not np.allclose(np.asarray(policy.apply(p_params, inp)[0]), np.asarray(policy.apply(p_params, moved)[0]))


def test_the_same_parameters_act_on_five_and_four_finger_hands():
    key = jax.random.PRNGKey(2)
    five = random_tokens(key, b=2)
    four = random_tokens(key, b=2, present=jnp.tile(jnp.array([[True, False, True, True, True, True]]), (2, 1)))
    policy = Policy(SMALL)
    params = policy.init(key, five)
    m5, _ = policy.apply(params, five)
    m4, _ = policy.apply(params, four)
    assert np.all(np.isfinite(np.asarray(m5))) and np.all(np.isfinite(np.asarray(m4)))
    assert np.all(np.asarray(m4)[:, 6:12] == 0.0) and not np.all(np.asarray(m5)[:, 6:12] == 0.0)


def test_tanh_gaussian_log_prob_matches_the_change_of_variables():
    """1-D: log p(a) = log N(u) - log |da/du|, with da/du by a central finite difference."""
    mean, log_std = jnp.array([[0.3, -0.2]]), jnp.array([[-0.5, 0.1]])
    mask = jnp.array([[True, False]])
    action, logp = sample_action(mean, log_std, mask, jax.random.PRNGKey(3))
    a = float(action[0, 0])
    u = np.arctanh(a)
    h = 1e-4
    dadu = (np.tanh(u + h) - np.tanh(u - h)) / (2 * h)
    std = np.exp(-0.5)
    expect = -0.5 * ((u - 0.3) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi) - np.log(dadu)
    np.testing.assert_allclose(float(logp[0]), expect, rtol=1e-4, atol=1e-4)
    assert float(action[0, 1]) == 0.0


def test_one_pass_pooling_equals_the_per_slot_maxima_and_their_gradient():
    """slot_max against slot_max_reference (jnp.max per slot and its autodiff gradient), behind a
    ReLU as in the PointNet (ties at 0 get no gradient through it either way); an empty slot
    pools to 0; and one gradient entry against a finite difference."""
    key = jax.random.PRNGKey(3)
    z = jax.random.normal(key, (3, 50, 8))
    slot = jax.random.randint(jax.random.PRNGKey(4), (3, 50), -1, N_COMPONENTS)
    slot = slot.at[0].set(jnp.where(slot[0] == 2, 3, slot[0]))  # row 0: slot 2 empty
    w = jax.random.normal(jax.random.PRNGKey(5), (3, N_COMPONENTS, 8))
    fast = lambda z: jnp.sum(w * slot_max(jax.nn.relu(z), slot, N_COMPONENTS))
    ref = lambda z: jnp.sum(w * slot_max_reference(jax.nn.relu(z), slot, N_COMPONENTS))
    pooled = slot_max(jax.nn.relu(z), slot, N_COMPONENTS)
    np.testing.assert_array_equal(np.asarray(pooled), np.asarray(slot_max_reference(jax.nn.relu(z), slot, 6)))
    assert np.all(np.asarray(pooled[0, 2]) == 0.0)
    grad = np.asarray(jax.grad(fast)(z))
    np.testing.assert_array_equal(grad, np.asarray(jax.grad(ref)(z)))
    b, n, p = np.unravel_index(np.argmax(np.abs(grad)), grad.shape)  # a point that is its slot's max
    h = 1e-3
    dz = jnp.zeros_like(z).at[b, n, p].set(h)
    np.testing.assert_allclose((float(fast(z + dz)) - float(fast(z - dz))) / (2 * h), grad[b, n, p], rtol=1e-2)
    # the one-pass forward (a scatter-max into b * 6 + slot segments): the same maxima, 0 for the
    # empty slot, and the same gradient through slot_max
    np.testing.assert_array_equal(np.asarray(slot_max_segment(jax.nn.relu(z), slot, N_COMPONENTS)), np.asarray(pooled))
    segment = lambda z: jnp.sum(w * slot_max(jax.nn.relu(z), slot, N_COMPONENTS, "segment"))
    np.testing.assert_array_equal(np.asarray(jax.grad(segment)(z)), grad)


def test_the_speed_knobs_keep_the_outputs():
    """pool_grad one_pass (the default) against autodiff: the same outputs and parameter
    gradients; pool_fwd segment: the same outputs; point_dtype bfloat16: the same parameters, outputs within bfloat16's rounding."""
    key = jax.random.PRNGKey(6)
    inp = random_tokens(key)
    params = Policy(SMALL).init(key, inp)
    loss = lambda cfg: lambda p: jnp.sum(Policy(cfg).apply(p, inp)[0] ** 2)
    assert SMALL.pool_grad == "one_pass"  # the default
    autodiff = dataclasses.replace(SMALL, pool_grad="autodiff")
    np.testing.assert_array_equal(
        np.asarray(Policy(autodiff).apply(params, inp)[0]), np.asarray(Policy(SMALL).apply(params, inp)[0])
    )
    for a, b in zip(
        jax.tree.leaves(jax.grad(loss(autodiff))(params)), jax.tree.leaves(jax.grad(loss(SMALL))(params)), strict=True
    ):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-7)
    segment = dataclasses.replace(SMALL, pool_fwd="segment")
    np.testing.assert_array_equal(
        np.asarray(Policy(segment).apply(params, inp)[0]), np.asarray(Policy(SMALL).apply(params, inp)[0])
    )
    half = dataclasses.replace(SMALL, point_dtype="bfloat16")
    assert jax.tree.map(jnp.shape, Policy(half).init(key, inp)) == jax.tree.map(jnp.shape, params)
    mean16, mean32 = Policy(half).apply(params, inp)[0], Policy(SMALL).apply(params, inp)[0]
    assert mean16.dtype == jnp.float32
    np.testing.assert_allclose(np.asarray(mean16), np.asarray(mean32), atol=0.05)


def test_critic_layer_norm_adds_norms_to_the_critic_decoders_only_and_stays_finite():
    key = jax.random.PRNGKey(8)
    inp = random_tokens(key, b=4)
    action = jnp.tanh(jax.random.normal(key, (4, ACTION_DIM)))
    normed = dataclasses.replace(SMALL, critic_layer_norm=True)
    paths = lambda init, *args: {
        jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(jax.eval_shape(init, *args))[0]
    }
    plain_paths, normed_paths = (paths(CriticEnsemble(c).init, key, inp, action) for c in (SMALL, normed))
    added = normed_paths - plain_paths
    # one LayerNorm (scale and bias) per hidden layer of each of the two decoders (Q_g and Q_c)
    assert len(added) == 2 * 2 * len(SMALL.decoder) and all("LayerNorm" in p and "MLP" in p for p in added)
    assert plain_paths <= normed_paths
    # the policy's parameters are the same tree
    assert paths(Policy(normed).init, key, inp) == paths(Policy(SMALL).init, key, inp)
    # finite at any input scale (the norm sees the features, not their size), and not a no-op
    params = jax.jit(CriticEnsemble(normed).init)(key, inp, action)
    apply = jax.jit(
        lambda params, points, cfg: CriticEnsemble(cfg).apply(params, dataclasses.replace(inp, points=points), action),
        static_argnums=2,
    )
    for size in (1.0, 1e3):
        q = apply(params, inp.points * size, normed)
        assert q.shape == (SMALL.ensemble, 4, 1 + N_COMPONENTS) and np.all(np.isfinite(np.asarray(q)))
    # the same weights without the decoders' norms: another function
    flat = flax.traverse_util.flatten_dict(params)
    plain = flax.traverse_util.unflatten_dict(
        {k: v for k, v in flat.items() if not (k[2].startswith("MLP") and "LayerNorm" in k[3])}
    )
    assert not np.allclose(np.asarray(apply(params, inp.points, normed)), np.asarray(apply(plain, inp.points, SMALL)))


def test_length_scale_divides_the_length_inputs_only():
    """length_scale L on tokens in metres gives the outputs of scale 1 on tokens whose position,
    distance channels and keypoints were divided by L (the other channels as they were)."""
    key = jax.random.PRNGKey(9)
    inp = random_tokens(key, b=3)
    action = jnp.tanh(jax.random.normal(key, (3, ACTION_DIM)))
    scaled = dataclasses.replace(SMALL, length_scale=0.05)
    by_hand = np.asarray(inp.points).copy()
    by_hand[..., [0, 1, 2, 9, 10]] /= 0.05
    divided = dataclasses.replace(inp, points=jnp.asarray(by_hand), keypoints=inp.keypoints / 0.05)
    params = Policy(SMALL).init(key, inp)
    for a, b in zip(Policy(scaled).apply(params, inp), Policy(SMALL).apply(params, divided), strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    c_params = CriticEnsemble(SMALL).init(key, inp, action)
    np.testing.assert_allclose(
        np.asarray(CriticEnsemble(scaled).apply(c_params, inp, action)),
        np.asarray(CriticEnsemble(SMALL).apply(c_params, divided, action)),
        rtol=1e-5,
        atol=1e-5,
    )
    # and it is not a no-op
    assert not np.allclose(
        np.asarray(Policy(scaled).apply(params, inp)[0]), np.asarray(Policy(SMALL).apply(params, inp)[0])
    )


def test_a_shared_point_encoder_gives_the_outputs_of_tied_own_encoders():
    """point_sharing "critic" / "all" against "own" with the encoders tied: critics whose own
    PointNets all hold the shared encoder's weights give the shared ensemble's Q; the policy
    reading the critic's features gives what it gives alone with the critic's PointNet copied
    in (the tie). The layouts: the shared ensemble is the own one with the members' PointNets
    moved to one "points" tree; the policy's tree is the same in every mode."""
    key = jax.random.PRNGKey(9)
    inp = random_tokens(key, b=3)
    action = jnp.tanh(jax.random.normal(key, (3, ACTION_DIM)))
    shared = dataclasses.replace(SMALL, point_sharing="all")
    own_params = CriticEnsemble(SMALL).init(key, inp, action)["params"]
    shared_params = CriticEnsemble(shared).init(jax.random.PRNGKey(10), inp, action)
    members = dict(own_params["VmapCritic_0"])
    own_encoders = members["TokenEncoder_0"].pop("MLP_0")
    assert flax.traverse_util.flatten_dict(
        jax.tree.map(jnp.shape, shared_params["params"])
    ) == flax.traverse_util.flatten_dict(
        jax.tree.map(
            jnp.shape, {"points": {"MLP_0": jax.tree.map(lambda x: x[0], own_encoders)}, "VmapCritic_0": members}
        )
    )
    # the own ensemble with each member's PointNet set to the shared one
    tied = jax.tree.map(
        lambda s, o: jnp.broadcast_to(s, o.shape), shared_params["params"]["points"]["MLP_0"], own_encoders
    )
    own_tied = {
        "params": {
            "VmapCritic_0": {
                **shared_params["params"]["VmapCritic_0"],
                "TokenEncoder_0": {**shared_params["params"]["VmapCritic_0"]["TokenEncoder_0"], "MLP_0": tied},
            }
        }
    }
    q_shared = CriticEnsemble(shared).apply(shared_params, inp, action)
    np.testing.assert_allclose(
        np.asarray(q_shared), np.asarray(CriticEnsemble(SMALL).apply(own_tied, inp, action)), rtol=1e-5, atol=1e-6
    )
    nets = sac_networks(Policy(shared), CriticEnsemble(shared))
    features = nets["encode"](shared_params, inp)
    assert features.shape == (3, N_COMPONENTS, SMALL.point_mlp[-1])
    np.testing.assert_array_equal(
        np.asarray(CriticEnsemble(shared).apply(shared_params, inp, action, features)), np.asarray(q_shared)
    )
    # the policy: its own tree in every mode; with the critic's PointNet tied in, reading the
    # critic's features equals running its own PointNet
    actor_params = Policy(shared).init(key, inp)
    assert jax.tree.map(jnp.shape, actor_params) == jax.tree.map(jnp.shape, Policy(SMALL).init(key, inp))
    actor = nets["actor"]
    alone = actor(actor_params, inp)
    assert not np.allclose(np.asarray(actor(actor_params, inp, features)[0]), np.asarray(alone[0]))  # read
    tied_actor = nets["tie"](actor_params, shared_params)
    with_features, by_itself = actor(tied_actor, inp, features), actor(tied_actor, inp)
    for a, b in zip(with_features, by_itself, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(actor_head(Policy(SMALL))(tied_actor, inp)[0]), np.asarray(by_itself[0]))
    # "critic": the policy keeps its own PointNet and ignores the features
    critic_only = sac_networks(
        Policy(dataclasses.replace(SMALL, point_sharing="critic")),
        CriticEnsemble(dataclasses.replace(SMALL, point_sharing="critic")),
    )
    np.testing.assert_array_equal(
        np.asarray(critic_only["actor"](actor_params, inp, features)[0]), np.asarray(alone[0])
    )
    assert critic_only["tie"](actor_params, shared_params) is actor_params
    assert set(sac_networks(Policy(SMALL), CriticEnsemble(SMALL))) == {"actor", "critic"}  # "own": today's path
    assert jax.tree.map(jnp.shape, PointEncoder(SMALL).init(key, inp)["params"]["MLP_0"]) == jax.tree.map(
        lambda x: x.shape[1:], own_encoders
    )
