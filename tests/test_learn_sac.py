"""SAC with a vector reward: the losses against a hand computation on a fixed batch, the replay
ring, a probe task whose optimal return is known (a 1-D reach), learned for 3 of 3 seeds, and
the shared point encoder's gradients (finite differences) and update."""

import dataclasses
import functools

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from conftest import OPTIMIZED
from test_learn_networks import SMALL, random_tokens

from xhand_mjx.env.actions import ACTION_DIM
from xhand_mjx.learn import replay
from xhand_mjx.learn.networks import (
    MLP,
    N_COMPONENTS,
    CriticEnsemble,
    Policy,
    action_mask,
    sac_networks,
)
from xhand_mjx.learn.sac import Batch, Sac, SacConfig

# --- hand computation of the targets and losses ---------------------------------------------


def linear_actor(params, obs):
    """mean = w * x, log_std = b (one action entry, always present)."""
    return obs * params["w"], jnp.full_like(obs, params["b"]), jnp.ones_like(obs, bool)


def linear_critic(params, obs, action):
    """E = 2 critics, heads (Q_g, Q_c^1, Q_c^2) = k_e * (x + a, x * a, a^2)."""
    feats = jnp.concatenate([obs + action, obs * action, action**2], axis=-1)  # (B, 3)
    return params["k"][:, None, :] * feats[None]


def tanh_gauss(mean, log_std, eps):
    u = mean + np.exp(log_std) * eps
    a = np.tanh(u)
    logp = -0.5 * eps**2 - log_std - 0.5 * np.log(2 * np.pi) - np.log(1 - a**2)
    return a, logp


def test_multi_head_targets_and_actor_loss_equal_a_hand_computation():
    sac = Sac(linear_actor, linear_critic, SacConfig(gamma=0.9, init_alpha=0.5))
    actor = {"w": jnp.array(0.7), "b": jnp.array(-0.3)}
    critic = {"k": jnp.array([[1.0, 0.5, -0.2], [0.8, 0.6, -0.1]])}
    target = {"k": jnp.array([[0.9, 0.4, -0.3], [1.1, 0.2, 0.1]])}
    state = sac.init(actor, critic).replace(target=target)
    obs = jnp.array([[0.2], [-0.5], [0.9]])
    next_obs = jnp.array([[0.1], [0.4], [-0.3]])
    batch = Batch(
        obs=obs,
        action=jnp.array([[0.3], [-0.6], [0.1]]),
        reward_g=jnp.array([1.0, -3.0, 0.5]),
        reward_c=jnp.array([[0.2, -1.0], [0.0, 0.5], [1.0, 1.0]]),
        done=jnp.array([0.0, 0.0, 1.0]),
        next_obs=next_obs,
    )
    key = jax.random.PRNGKey(4)
    eps = np.asarray(jax.random.normal(key, (3, 1)))
    # y_g = R_g + gamma (1 - d) (min_e Q'_g(s', a') - alpha log pi(a'|s'))
    a2, logp2 = tanh_gauss(0.7 * np.asarray(next_obs), -0.3, eps)
    qg_next = np.minimum(*(np.asarray(target["k"])[e, 0] * (np.asarray(next_obs) + a2)[:, 0] for e in range(2)))
    y = np.array([1.0, -3.0, 0.5]) + 0.9 * np.array([1, 1, 0]) * (qg_next - 0.5 * logp2[:, 0])
    np.testing.assert_allclose(np.asarray(sac.critic_targets(state, batch, key)), y, rtol=1e-5)
    # L_Q = sum_e mean_b [(Q_g - y)^2 + sum_i (Q_c^i - R_c^i)^2]
    x, a = np.asarray(obs)[:, 0], np.asarray(batch.action)[:, 0]
    feats = np.stack([x + a, x * a, a**2], axis=-1)
    loss = 0.0
    for e in range(2):
        q = np.asarray(critic["k"])[e] * feats
        loss += np.mean((q[:, 0] - y) ** 2 + np.sum((q[:, 1:] - np.asarray(batch.reward_c)) ** 2, axis=-1))
    got, _ = sac.critic_loss(critic, batch, jnp.asarray(y))
    np.testing.assert_allclose(float(got), loss, rtol=1e-5)
    # L_pi = mean_b [alpha log pi(a|s) - sum_heads min_e Q(s, a)]
    a1, logp1 = tanh_gauss(0.7 * np.asarray(obs), -0.3, eps)
    f1 = np.stack([x + a1[:, 0], x * a1[:, 0], a1[:, 0] ** 2], axis=-1)
    q_min = np.minimum(np.asarray(critic["k"])[0] * f1, np.asarray(critic["k"])[1] * f1)
    expect = np.mean(0.5 * logp1[:, 0] - q_min.sum(-1))
    got, _ = sac.actor_loss(actor, critic, state.log_alpha, obs, key)
    np.testing.assert_allclose(float(got), expect, rtol=1e-5)
    # + bc_weight x mean_b|sum_heads min_e Q| x mean over demo rows of (tanh(mean) - a)^2; here
    # rows 0 and 2 are the expert's (row 1's action does not count)
    bc = Sac(linear_actor, linear_critic, SacConfig(gamma=0.9, init_alpha=0.5, bc_weight=0.3))
    demo = jnp.array([1.0, 0.0, 1.0])
    err = (np.tanh(0.7 * x) - a) ** 2
    imitation = (err[0] + err[2]) / 2
    got, (_, _, got_imitation, _) = bc.actor_loss(actor, critic, state.log_alpha, obs, key, demo, batch.action)
    np.testing.assert_allclose(float(got_imitation), imitation, rtol=1e-5)
    np.testing.assert_allclose(float(got), expect + 0.3 * np.mean(np.abs(q_min.sum(-1))) * imitation, rtol=1e-5)
    # bc_balanced: the rows where the expert's entry is > 0 (rows 0 and 2) weigh as much in all as
    # the others (row 1): each class makes half the term ...
    bal = Sac(linear_actor, linear_critic, SacConfig(gamma=0.9, init_alpha=0.5, bc_weight=0.3, bc_balanced=0))
    _, (_, _, got_bal, _) = bal.actor_loss(actor, critic, state.log_alpha, obs, key, jnp.ones(3), batch.action)
    np.testing.assert_allclose(float(got_bal), 0.5 * (err[0] + err[2]) / 2 + 0.5 * err[1], rtol=1e-5)
    # ... and a class absent from the batch's expert rows leaves the other at half weight
    _, (_, _, got_one, _) = bal.actor_loss(actor, critic, state.log_alpha, obs, key, demo, batch.action)
    np.testing.assert_allclose(float(got_one), 0.5 * imitation, rtol=1e-5)


def test_the_q_filter_imitates_only_the_rows_whose_expert_action_the_critic_rates_higher():
    """With the Q-filter on, the imitation term is the mean error over the demo rows where
    sum_heads min_e Q(s, a_expert) > sum_heads min_e Q(s, ã) times their share (a hand computation
    with the linear networks), and the term's gradient reaches the actor only through those rows;
    off, every demo row."""
    actor = {"w": jnp.array(0.7), "b": jnp.array(-0.3)}
    critic = {"k": jnp.array([[1.0, 0.5, -0.2], [0.8, 0.6, -0.1]])}
    bc = Sac(linear_actor, linear_critic, SacConfig(init_alpha=0.5, bc_weight=0.3))
    log_alpha = jnp.log(0.5)
    obs = jnp.array([[0.2], [-0.5], [0.9], [0.4]])
    expert_a = jnp.array([[0.9], [-0.8], [-0.6], [0.3]])
    demo = jnp.ones(4)
    key = jax.random.PRNGKey(4)
    x = np.asarray(obs)[:, 0]
    a1, _ = tanh_gauss(0.7 * np.asarray(obs), -0.3, np.asarray(jax.random.normal(key, (4, 1))))

    def q_sum(a):  # sum over heads of the min over the two critics, (B,)
        f = np.stack([x + a, x * a, a**2], axis=-1)
        return np.minimum(np.asarray(critic["k"])[0] * f, np.asarray(critic["k"])[1] * f).sum(-1)

    better = q_sum(np.asarray(expert_a)[:, 0]) > q_sum(a1[:, 0])
    assert better.any() and not better.all()  # the case shows both kinds of row
    err = (np.tanh(0.7 * x) - np.asarray(expert_a)[:, 0]) ** 2

    def imitation(q_filter, params=actor):
        _, (_, _, got, kept) = bc.actor_loss(params, critic, log_alpha, obs, key, demo, expert_a, q_filter=q_filter)
        return got, kept

    got, kept = imitation(jnp.asarray(True))
    np.testing.assert_allclose(float(got), err[better].sum() / len(err), rtol=1e-5)  # kept mean x kept share
    np.testing.assert_allclose(float(kept), better.mean(), rtol=1e-6)
    got, kept = imitation(jnp.asarray(False))
    np.testing.assert_allclose(float(got), err.mean(), rtol=1e-5)
    assert float(kept) == 1.0
    # through the kept rows alone: d(term)/dw = sum over kept of 2 (tanh(w x) - a) (1 - tanh^2) x / B
    grad = jax.grad(lambda w: imitation(jnp.asarray(True), {**actor, "w": w})[0])(actor["w"])
    t = np.tanh(0.7 * x)
    np.testing.assert_allclose(
        float(grad), np.sum((2 * (t - np.asarray(expert_a)[:, 0]) * (1 - t**2) * x)[better]) / len(x), rtol=1e-5
    )


def test_n_step_rows_discount_by_their_horizon_and_the_reward_scale_multiplies_every_reward():
    """y_g = k R_g + gamma^m (1 - d) (min_e Q'_g(s', a') - alpha log pi(a'|s')) row by row (m the
    row's horizon, k the reward scale), and the reaching heads' targets are k R_c."""
    actor = {"w": jnp.array(0.7), "b": jnp.array(-0.3)}
    critic = {"k": jnp.array([[1.0, 0.5, -0.2], [0.8, 0.6, -0.1]])}
    target = {"k": jnp.array([[0.9, 0.4, -0.3], [1.1, 0.2, 0.1]])}
    next_obs = jnp.array([[0.1], [0.4], [-0.3]])
    reward_g = np.array([1.0, -3.0, 0.5])
    batch = Batch(
        obs=jnp.array([[0.2], [-0.5], [0.9]]),
        action=jnp.array([[0.3], [-0.6], [0.1]]),
        reward_g=jnp.asarray(reward_g),
        reward_c=jnp.array([[0.2, -1.0], [0.0, 0.5], [1.0, 1.0]]),
        done=jnp.array([0.0, 0.0, 1.0]),
        next_obs=next_obs,
        horizon=jnp.array([1.0, 3.0, 2.0]),
    )
    key = jax.random.PRNGKey(4)
    eps = np.asarray(jax.random.normal(key, (3, 1)))
    a2, logp2 = tanh_gauss(0.7 * np.asarray(next_obs), -0.3, eps)
    qg_next = np.minimum(*(np.asarray(target["k"])[e, 0] * (np.asarray(next_obs) + a2)[:, 0] for e in range(2)))
    soft_value = qg_next - 0.5 * logp2[:, 0]
    targets = {}
    for scale in (1.0, 2.0):
        sac = Sac(linear_actor, linear_critic, SacConfig(gamma=0.9, init_alpha=0.5, reward_scale=scale))
        state = sac.init(actor, critic).replace(target=target)
        targets[scale] = np.asarray(sac.critic_targets(state, batch, key))
        want = scale * reward_g + np.array([0.9, 0.9**3, 0.9**2]) * np.array([1, 1, 0]) * soft_value
        np.testing.assert_allclose(targets[scale], want, rtol=1e-5)
        # the reaching heads' targets are the scaled immediate rewards
        q = np.asarray(linear_critic(critic, batch.obs, batch.action))
        want_loss = sum(
            np.mean((q[e, :, 0] - want) ** 2 + np.sum((q[e, :, 1:] - scale * np.asarray(batch.reward_c)) ** 2, axis=-1))
            for e in range(2)
        )
        got, _ = sac.critic_loss(critic, batch, jnp.asarray(want))
        np.testing.assert_allclose(float(got), want_loss, rtol=1e-5)
    # scale 2 doubles the reward part of the target and leaves the bootstrap as it was
    np.testing.assert_allclose(targets[2.0] - targets[1.0], reward_g, rtol=1e-5)
    # a row of horizon 1 is a one-step row: the same target as a batch without horizons
    plain = Sac(linear_actor, linear_critic, SacConfig(gamma=0.9, init_alpha=0.5))
    state = plain.init(actor, critic).replace(target=target)
    one = np.asarray(plain.critic_targets(state, batch.replace(horizon=jnp.ones(3)), key))
    np.testing.assert_allclose(
        one, np.asarray(plain.critic_targets(state, batch.replace(horizon=None), key)), rtol=1e-6
    )


def test_imitation_skips_absent_entries_and_its_scale_carries_no_gradient():
    """Entry 2 is absent (mask False): what the expert did there cannot count. The |Q| scale is a
    constant to the gradient: d(loss)/dw equals the plain loss's plus bc_weight x scale x the
    imitation error's own gradient (finite differences of each)."""

    def actor(params, obs):  # two entries, the second absent in every row
        mean = jnp.concatenate([obs * params["w"], obs * 0.0 + 5.0], axis=-1)
        return mean, jnp.full_like(mean, -0.3), jnp.array([[True, False]] * obs.shape[0])

    def critic(params, obs, action):
        return params["k"][:, None, :] * jnp.concatenate([obs + action[:, :1], action[:, :1] ** 2], axis=-1)[None]

    cfg = SacConfig(init_alpha=0.5, bc_weight=0.3)
    bc, plain = Sac(actor, critic, cfg), Sac(actor, critic, SacConfig(init_alpha=0.5))
    critic_params = {"k": jnp.array([[1.0, -0.2], [0.8, -0.1]])}
    obs, key = jnp.array([[0.2], [-0.5], [0.9]]), jax.random.PRNGKey(4)
    demo = jnp.array([1.0, 1.0, 0.0])
    expert_a = jnp.array([[0.3, -0.9], [-0.6, 0.9], [0.1, 0.0]])
    log_alpha = jnp.log(0.5)

    def losses(w):
        p = {"w": w}
        total, (_, _, imitation, _) = bc.actor_loss(p, critic_params, log_alpha, obs, key, demo, expert_a)
        base, _ = plain.actor_loss(p, critic_params, log_alpha, obs, key)
        return total, base, imitation

    w = jnp.array(0.7)
    _, _, imitation = losses(w)
    x = np.asarray(obs)[:, 0]
    want = np.mean((np.tanh(0.7 * x[:2]) - np.asarray(expert_a)[:2, 0]) ** 2)  # entry 2 left out
    np.testing.assert_allclose(float(imitation), want, rtol=1e-5)
    # the scale's value at w, held fixed: mean |sum of heads' min Q| of the sampled actions
    eps = np.asarray(jax.random.normal(key, (3, 2)))[:, 0]
    a1 = np.tanh(0.7 * x + np.exp(-0.3) * eps)
    k = np.asarray(critic_params["k"])
    q = np.minimum(k[0, 0] * (x + a1), k[1, 0] * (x + a1)) + np.minimum(k[0, 1] * a1**2, k[1, 1] * a1**2)
    # (the min over the twins per head, then summed over heads)
    scale = np.mean(np.abs(q))
    total, base, _ = losses(w)
    np.testing.assert_allclose(float(total - base), 0.3 * scale * want, rtol=1e-4)  # the scale is |Q|'s
    h = 1e-2  # float32: a larger step keeps round-off below the curvature error
    fd = lambda i: (float(losses(w + h)[i]) - float(losses(w - h)[i])) / (2 * h)
    grad = float(jax.grad(lambda w: losses(w)[0])(w))
    np.testing.assert_allclose(grad, fd(1) + 0.3 * scale * fd(2), rtol=2e-3)


def four_rows() -> Batch:
    """Four one-dimensional rows without labels, for the imitation tests."""
    obs = jnp.array([[0.2], [-0.5], [0.9], [0.3]])
    return Batch(
        obs=obs,
        action=jnp.array([[0.5], [-0.2], [0.1], [0.0]]),
        reward_g=jnp.array([1.0, 0.0, -1.0, 2.0]),
        reward_c=jnp.zeros((4, 2)),
        done=jnp.zeros(4),
        next_obs=obs * 0.5,
    )


def test_labelled_rows_are_all_imitated_toward_their_labels_and_the_critic_ignores_them():
    """Rows with the expert's label (DAgger relabelling): the imitation term is the mean over every
    row of ||tanh(mean) - label||^2, whatever `demo` says; the critic learns from the action taken."""
    sac = Sac(linear_actor, linear_critic, SacConfig(bc_weight=0.5))
    state = sac.init({"w": jnp.array(0.4), "b": jnp.array(-1.0)}, {"k": jnp.ones((2, 3))})
    plain = four_rows()
    obs = plain.obs
    label = jnp.array([[-0.3], [0.8], [0.2], [-0.9]])
    key, demo = jax.random.PRNGKey(3), jnp.array([1.0, 0.0, 0.0, 0.0])  # demo is overruled by the labels
    labelled, info = sac.update(state, plain.replace(label=label), key, demo=demo)
    unlabelled, info_plain = sac.update(state, plain, key, demo=demo)
    want = np.mean((np.tanh(0.4 * np.asarray(obs)) - np.asarray(label)) ** 2)
    np.testing.assert_allclose(float(info["imitation"]), want, rtol=1e-5)
    # without labels: the demo row alone, toward the action it took
    np.testing.assert_allclose(float(info_plain["imitation"]), (np.tanh(0.4 * 0.2) - 0.5) ** 2, rtol=1e-5)
    np.testing.assert_allclose(np.asarray(labelled.critic["k"]), np.asarray(unlabelled.critic["k"]), rtol=1e-6)


def test_traced_recipe_knobs_give_what_the_config_constants_give():
    """bc_weight and label_all as traced arguments (learn.train's Recipe): a traced weight
    updates as the config's weight does, and label_all False makes a labelled batch update as the
    unlabelled one does (the demo rows toward their own actions); all under one jit."""
    plain = four_rows()
    labelled = plain.replace(label=jnp.array([[-0.3], [0.8], [0.2], [-0.9]]))
    params = ({"w": jnp.array(0.4), "b": jnp.array(-1.0)}, {"k": jnp.ones((2, 3))})
    key, demo = jax.random.PRNGKey(3), jnp.array([1.0, 0.0, 1.0, 0.0])
    traced = Sac(linear_actor, linear_critic, SacConfig())  # bc_weight 0 in the config
    update = jax.jit(traced.update)
    state = traced.init(*params)
    for w in (0.0, 0.5, 2.0):
        constant = Sac(linear_actor, linear_critic, SacConfig(bc_weight=w))
        for batch in (plain, labelled):
            want_state, want = constant.update(state, batch, key, demo=demo)
            got_state, got = update(state, batch, key, demo, jnp.float32(w), jnp.bool_(True))
            np.testing.assert_allclose(float(got["actor_loss"]), float(want["actor_loss"]), rtol=1e-5)
            np.testing.assert_allclose(np.asarray(got_state.actor["w"]), np.asarray(want_state.actor["w"]), rtol=1e-5)
        # labels stored but not imitated on every row: the unlabelled batch's update
        want_state, want = constant.update(state, plain, key, demo=demo)
        got_state, got = update(state, labelled, key, demo, jnp.float32(w), jnp.bool_(False))
        if w > 0:  # (a config weight of 0 computes no imitation term to report)
            np.testing.assert_allclose(float(got["imitation"]), float(want["imitation"]), rtol=1e-5)
        np.testing.assert_allclose(np.asarray(got_state.actor["w"]), np.asarray(want_state.actor["w"]), rtol=1e-5)
    assert float(want["imitation"]) > 0  # the demo rows' own error, not nothing
    assert update._cache_size() == 2  # one program per batch layout (labels stored or not), every knob traced


def test_traced_entropy_scale_and_explore_std_give_the_config_and_hand_values():
    """entropy_scale traced (Recipe) moves alpha as the config's constant does; the acting sample
    at explore_std 1 is policy_sample's action for the same key, at 0 tanh of the mean, and in
    between tanh(mean + s std noise) by hand."""
    batch = four_rows()
    params = ({"w": jnp.array(0.4), "b": jnp.array(-1.0)}, {"k": jnp.ones((2, 3))})
    key = jax.random.PRNGKey(5)
    traced = Sac(linear_actor, linear_critic, SacConfig())
    update = jax.jit(traced.update)
    state = traced.init(*params)
    for scale in (0.2, 1.0, 3.0):
        want_state, _ = Sac(linear_actor, linear_critic, SacConfig(entropy_scale=scale)).update(state, batch, key)
        got_state, _ = update(state, batch, key, None, None, None, jnp.float32(scale))
        np.testing.assert_allclose(float(got_state.log_alpha), float(want_state.log_alpha), rtol=1e-6)
        assert float(got_state.log_alpha) != float(state.log_alpha)
    assert update._cache_size() == 1
    obs = jnp.array([[0.5], [-1.0], [2.0]])
    sampled = traced.policy_sample(state.actor, obs, key)[0]
    np.testing.assert_array_equal(np.asarray(traced.policy_explore(state.actor, obs, key, 1.0)), np.asarray(sampled))
    np.testing.assert_allclose(
        np.asarray(traced.policy_explore(state.actor, obs, key, 0.0)), np.tanh(0.4 * obs), rtol=1e-6
    )
    eps = np.asarray(jax.random.normal(key, obs.shape))
    want = np.tanh(0.4 * np.asarray(obs) + 0.3 * np.exp(-1.0) * eps)
    np.testing.assert_allclose(np.asarray(traced.policy_explore(state.actor, obs, key, 0.3)), want, rtol=1e-6)


def test_update_moves_the_targets_by_tau_and_counts():
    sac = Sac(linear_actor, linear_critic, SacConfig(tau=0.1))
    state = sac.init({"w": jnp.array(0.1), "b": jnp.array(-1.0)}, {"k": jnp.ones((2, 3))})
    batch = Batch(
        obs=jnp.ones((4, 1)),
        action=jnp.zeros((4, 1)),
        reward_g=jnp.ones(4),
        reward_c=jnp.zeros((4, 2)),
        done=jnp.zeros(4),
        next_obs=jnp.ones((4, 1)),
    )
    new, info = jax.jit(sac.update)(state, batch, jax.random.PRNGKey(0))
    np.testing.assert_allclose(np.asarray(new.target["k"]), 0.9 * 1.0 + 0.1 * np.asarray(new.critic["k"]), rtol=1e-6)
    assert int(new.updates) == 1 and not np.allclose(np.asarray(new.critic["k"]), 1.0)
    assert all(np.isfinite(float(v)) for v in info.values())


def test_replay_ring_wraps_and_samples_only_written_rows():
    buf = replay.init({"x": jnp.zeros(2), "i": jnp.zeros((), jnp.int32)}, capacity=5)
    buf = replay.add(buf, {"x": jnp.ones((3, 2)), "i": jnp.arange(3)})
    assert int(buf.size) == 3 and int(buf.cursor) == 3
    rows = replay.sample(buf, jax.random.PRNGKey(0), 200)
    assert set(np.asarray(rows["i"]).tolist()) <= {0, 1, 2}
    buf = replay.add(buf, {"x": jnp.ones((4, 2)), "i": jnp.arange(3, 7)})
    assert int(buf.size) == 5 and int(buf.cursor) == 2
    np.testing.assert_array_equal(np.asarray(buf.data["i"]), [5, 6, 2, 3, 4])
    with pytest.raises(ValueError):
        replay.add(buf, {"x": jnp.ones((6, 2)), "i": jnp.arange(6)})


def test_a_tagged_ring_draws_only_rows_whose_tags_were_not_dropped():
    buf = replay.init({"i": jnp.zeros((), jnp.int32)}, capacity=6, tagged=True)
    buf = replay.add_masked(
        buf, {"i": jnp.arange(4)}, jnp.array([True, True, True, False]), tags=jnp.array([7, 8, 7, 9])
    )
    np.testing.assert_array_equal(np.asarray(buf.tag[:3]), [7, 8, 7])
    assert int(replay.drawable(buf)) == 3
    buf = replay.drop(buf, jnp.array([7, 9]), jnp.array([True, False]))  # episode 7 failed; 9 not asked
    assert int(replay.drawable(buf)) == 1 and int(buf.size) == 3
    rows = replay.sample(buf, jax.random.PRNGKey(1), 300)
    assert set(np.asarray(rows["i"]).tolist()) == {1}  # only the row of tag 8
    buf = replay.add_masked(buf, {"i": jnp.arange(10, 15)}, jnp.ones(5, bool), tags=jnp.full(5, 11))
    # wrapping from the cursor (3): slots 3, 4, 5, 0, 1 take tag 11, so the tag-8 row (slot 1) is overwritten
    assert int(replay.drawable(buf)) == 5
    drawn = set(np.asarray(replay.sample(buf, jax.random.PRNGKey(2), 500)["i"]).tolist())
    assert drawn == set(range(10, 15))
    with pytest.raises(ValueError, match="tags"):
        replay.add(buf, {"i": jnp.arange(2)})


# --- the probe: a 1-D reach with a known optimum --------------------------------------------
# x starts in [-1, 1]; each of T steps moves it by SPEED x a (a in [-1, 1]); the grasp-like
# reward is 1 - |x'| each step, and one component's immediate reward is 0.1 (1 - |x'|). The best
# policy runs to 0 at full speed and stays: the return from x0 is sum_k 1 - max(|x0| - SPEED k, 0).
T, SPEED, ENVS = 8, 0.25, 32


def optimal_return(x0):
    return sum(1.0 - np.maximum(np.abs(x0) - SPEED * k, 0.0) for k in range(1, T + 1))


class ProbeActor(nn.Module):
    @nn.compact
    def __call__(self, obs):
        out = MLP((64, 64, 2), final_activation=False)(obs)
        return out[:, :1], jnp.clip(out[:, 1:], -20.0, 2.0)


class ProbeCritic(nn.Module):
    @nn.compact
    def __call__(self, obs, action):
        twin = nn.vmap(
            MLP, variable_axes={"params": 0}, split_rngs={"params": True}, in_axes=None, out_axes=0, axis_size=2
        )
        return twin((64, 64, 2), final_activation=False)(jnp.concatenate([obs, action], axis=-1))


def probe_obs(x, t):
    return jnp.stack([x, t / T], axis=-1)


@functools.partial(jax.jit, static_argnums=(1, 2), compiler_options=OPTIMIZED)  # 3000 steps: it runs long
def train_probe(key, iterations: int, batch: int):
    actor, critic = ProbeActor(), ProbeCritic()
    sac = Sac(lambda p, o: (*actor.apply(p, o), jnp.ones((o.shape[0], 1), bool)), critic.apply)
    k_a, k_c, k_x, key = jax.random.split(key, 4)
    obs0 = probe_obs(jnp.zeros(ENVS), jnp.zeros(ENVS))
    state = sac.init(actor.init(k_a, obs0), critic.init(k_c, obs0, jnp.zeros((ENVS, 1))))
    row = Batch(
        obs=jnp.zeros(2),
        action=jnp.zeros(1),
        reward_g=jnp.zeros(()),
        reward_c=jnp.zeros(1),
        done=jnp.zeros(()),
        next_obs=jnp.zeros(2),
    )
    buf = replay.init(row, 20_000)
    x = jax.random.uniform(k_x, (ENVS,), minval=-1, maxval=1)
    t = jnp.zeros(ENVS)

    def body(carry, k):
        state, buf, x, t = carry
        k_act, k_sample, k_update, k_reset = jax.random.split(k, 4)
        obs = probe_obs(x, t)
        action, _, _ = sac.policy_sample(state.actor, obs, k_act)
        x2 = x + SPEED * action[:, 0]
        r = 1.0 - jnp.abs(x2)
        done = t + 1 >= T
        buf = replay.add(
            buf,
            Batch(
                obs=obs,
                action=action,
                reward_g=r,
                reward_c=0.1 * r[:, None],
                done=done.astype(jnp.float32),
                next_obs=probe_obs(x2, t + 1),
            ),
        )
        state, _ = sac.update(state, replay.sample(buf, k_sample, batch), k_update)
        x = jnp.where(done, jax.random.uniform(k_reset, (ENVS,), minval=-1, maxval=1), x2)
        return (state, buf, x, jnp.where(done, 0.0, t + 1)), None

    (state, *_), _ = jax.lax.scan(body, (state, buf, x, t), jax.random.split(key, iterations))
    # the deterministic policy (tanh of the mean) from 21 fixed starts
    x = jnp.linspace(-1, 1, 21)
    ret = jnp.zeros_like(x)
    for k in range(T):
        mean, _ = actor.apply(state.actor, probe_obs(x, jnp.full_like(x, k)))
        x = x + SPEED * jnp.tanh(mean[:, 0])
        ret = ret + 1.0 - jnp.abs(x)
    return ret


def test_sac_reaches_95_percent_of_the_optimal_return_on_a_1d_reach_for_3_seeds():
    best = optimal_return(np.linspace(-1, 1, 21)).mean()
    ratios = [float(train_probe(jax.random.PRNGKey(seed), 3000, 128).mean()) / best for seed in range(3)]
    assert min(ratios) >= 0.95, ratios


def test_the_balanced_entry_alone_is_reweighted():
    """bc_balanced = 1 of two entries: entry 1's error weighs n / (2 n_class) per row, entry 0's
    stays as it is (a hand computation over three expert rows, two of them with a_1 > 0)."""

    def actor(params, obs):
        mean = jnp.concatenate([obs * params["w"], obs * params["v"]], axis=-1)
        return mean, jnp.full_like(mean, -0.3), jnp.ones(mean.shape, bool)

    def critic(params, obs, action):
        return params["k"][:, None, :] * jnp.concatenate([obs + action[:, :1], action[:, 1:] ** 2], axis=-1)[None]

    obs, key = jnp.array([[0.2], [-0.5], [0.9]]), jax.random.PRNGKey(7)
    expert_a = jnp.array([[0.3, 1.0], [-0.6, -1.0], [0.1, 1.0]])
    params, critic_params = {"w": jnp.array(0.7), "v": jnp.array(-0.4)}, {"k": jnp.array([[1.0, -0.2], [0.8, -0.1]])}
    sac = Sac(actor, critic, SacConfig(init_alpha=0.5, bc_weight=0.3, bc_balanced=1))
    _, (_, _, got, _) = sac.actor_loss(params, critic_params, jnp.log(0.5), obs, key, jnp.ones(3), expert_a)
    x, a = np.asarray(obs)[:, 0], np.asarray(expert_a)
    e0, e1 = (np.tanh(0.7 * x) - a[:, 0]) ** 2, (np.tanh(-0.4 * x) - a[:, 1]) ** 2
    weight = np.array([3 / 4, 3 / 2, 3 / 4])  # rows 0, 2: a_1 > 0 (n 2 of 3); row 1: the other class
    np.testing.assert_allclose(float(got), np.mean(e0 + weight * e1), rtol=1e-5)


# --- the shared point encoder (networks.point_sharing) -----------------------------------------


def shared_encoder_sac(sharing: str):
    """A tiny-net Sac whose critics share one point encoder, its initial state and a batch (made
    by one program: op by op, the networks' init compiles hundreds of small ones)."""
    net = dataclasses.replace(SMALL, point_sharing=sharing)
    policy, critic = Policy(net), CriticEnsemble(net)
    sac = Sac(config=SacConfig(init_alpha=0.5), **sac_networks(policy, critic))

    @jax.jit
    def start(key):
        k = jax.random.split(key, 6)
        obs, next_obs = random_tokens(k[0], b=4, n=32), random_tokens(k[1], b=4, n=32)
        action = jnp.tanh(jax.random.normal(k[2], (4, ACTION_DIM))) * action_mask(obs.present)
        batch = Batch(
            obs=obs,
            action=action,
            reward_g=jax.random.normal(k[3], (4,)),
            reward_c=jax.random.normal(k[4], (4, N_COMPONENTS)),
            done=jnp.zeros(4),
            next_obs=next_obs,
        )
        return sac.init(policy.init(k[5], obs), critic.init(jax.random.fold_in(k[5], 1), obs, action)), batch

    state, batch = start(jax.random.PRNGKey(20))
    return sac, policy, state, batch


@functools.partial(jax.jit, static_argnums=2)  # (one program, not an op-by-op compile per leaf shape)
def direction_on(tree, key, part: str):
    """A random unit direction in parameter space, nonzero only on the leaves whose path names
    `part`."""
    leaves, treedef = jax.tree_util.tree_flatten_with_path(tree)
    keys = jax.random.split(key, len(leaves))
    d = [
        jax.random.normal(kk, x.shape) if part in jax.tree_util.keystr(path) else jnp.zeros_like(x)
        for kk, (path, x) in zip(keys, leaves, strict=True)
    ]
    norm = jnp.sqrt(sum(jnp.sum(x**2) for x in d))
    return jax.tree.unflatten(treedef, [x / norm for x in d])


@jax.jit
def shifted(tree, d, step):
    """tree + step d, leaf by leaf (one program)."""
    return jax.tree.map(lambda p, x: p + step * x, tree, d)


def directional(f, tree, d, h=1e-2, grad=None):
    """(the autodiff derivative of f at tree along d, its central finite difference). `grad`:
    the jitted gradient of f, if the caller has one (one compile for both)."""
    grad = (grad or jax.jit(jax.grad(f)))(tree)
    dot = lambda a, b: float(np.vdot(np.asarray(a, np.float64), np.asarray(b, np.float64)))
    along = sum(dot(g, x) for g, x in zip(jax.tree.leaves(grad), jax.tree.leaves(d), strict=True))
    return along, (float(f(shifted(tree, d, h))) - float(f(shifted(tree, d, -h)))) / (2 * h)


ENCODER, ACTOR_POINTNET = "'points'", "['TokenEncoder_0']['MLP_0']"  # the critic's shared one, the actor's copy


def test_the_critic_loss_trains_the_shared_encoder_and_the_actor_loss_none_of_it():
    """point_sharing "all", finite differences: the critic loss's gradient on the shared encoder
    is its derivative (it reaches it, through every head); the actor loss as the update builds it
    (the critic's features of s behind a stop-gradient) depends on the encoder, yet its gradient
    there is exactly 0, and on the actor's own PointNet copy (which it does not read: the loss
    is flat along it) too; on the actor's other layers it is the derivative."""
    sac, _, state, batch = shared_encoder_sac("all")
    y_g = jax.random.normal(jax.random.PRNGKey(21), (4,))
    critic_loss = jax.jit(lambda p: sac.critic_loss(p, batch, y_g)[0])
    grad, fd = directional(critic_loss, state.critic, direction_on(state.critic, jax.random.PRNGKey(22), ENCODER))
    assert abs(fd) > 1e-3
    np.testing.assert_allclose(grad, fd, rtol=2e-2)

    key = jax.random.PRNGKey(23)

    def actor_loss(actor_params, critic_params):
        features = sac.encode(critic_params, batch.obs)
        return sac.actor_loss(actor_params, critic_params, state.log_alpha, batch.obs, key, features=features)[0]

    of_critic = jax.jit(lambda c: actor_loss(state.actor, c))
    grad_of_critic = jax.jit(jax.grad(of_critic))
    d_encoder = direction_on(state.critic, jax.random.PRNGKey(24), ENCODER)
    grad, fd = directional(of_critic, state.critic, d_encoder, grad=grad_of_critic)
    assert abs(fd) > 1e-3 and grad == 0.0  # read, not trained
    assert all(
        np.all(np.asarray(g) == 0.0)
        for path, g in jax.tree_util.tree_leaves_with_path(grad_of_critic(state.critic))
        if ENCODER in jax.tree_util.keystr(path)
    )
    of_actor = jax.jit(lambda a: actor_loss(a, state.critic))
    grad_of_actor = jax.jit(jax.grad(of_actor))
    actor_grad = grad_of_actor(state.actor)
    for path, g in jax.tree_util.tree_leaves_with_path(actor_grad):
        assert np.all(np.asarray(g) == 0.0) == (ACTOR_POINTNET in jax.tree_util.keystr(path)), path
    d_copy = direction_on(state.actor, jax.random.PRNGKey(25), ACTOR_POINTNET)
    assert float(of_actor(shifted(state.actor, d_copy, 1.0))) == float(of_actor(shifted(state.actor, d_copy, -1.0)))
    # (flat along the copy); then a direction off the copy
    d_rest = direction_on(jax.tree.map(np.zeros_like, d_copy), jax.random.PRNGKey(26), "")
    d_rest = jax.tree.map(lambda x, c: np.where(np.asarray(c) == 0, x, 0.0).astype(x.dtype), d_rest, d_copy)
    grad, fd = directional(of_actor, state.actor, d_rest, grad=grad_of_actor)
    assert abs(fd) > 1e-3
    np.testing.assert_allclose(grad, fd, rtol=2e-2)


@pytest.mark.parametrize("sharing", ["critic", "all"])
def test_updates_with_a_shared_encoder_are_finite_and_keep_the_actor_tied(sharing):
    """Two updates: finite metrics; the shared encoder trained and its target moved by tau.
    "all": the actor's PointNet copy is the critic's after each update, so the actor acting
    alone computes what the update's actor computed from the critic's features. "critic": the
    actor's own PointNet is trained by the actor loss."""
    sac, policy, state, batch = shared_encoder_sac(sharing)
    update = jax.jit(sac.update)
    first = state
    for i in range(2):
        old_target, state_before = state.target, state
        state, info = update(state, batch, jax.random.PRNGKey(30 + i))
        assert all(np.isfinite(float(v)) for v in info.values())
        for t, t0, p in zip(
            jax.tree.leaves(state.target["params"]["points"]),
            jax.tree.leaves(old_target["params"]["points"]),
            jax.tree.leaves(state.critic["params"]["points"]),
            strict=True,
        ):
            np.testing.assert_allclose(
                np.asarray(t), 0.995 * np.asarray(t0) + 0.005 * np.asarray(p), rtol=1e-5, atol=1e-7
            )
        assert not all(
            np.array_equal(a, b)
            for a, b in zip(
                jax.tree.leaves(state.critic["params"]["points"]),
                jax.tree.leaves(state_before.critic["params"]["points"]),
                strict=True,
            )
        )
    copy = state.actor["params"]["TokenEncoder_0"]["MLP_0"]
    alone = jax.jit(policy.apply)(state.actor, batch.obs)  # (programs: op by op, hundreds of compiles)
    if sharing == "all":
        for a, b in zip(jax.tree.leaves(copy), jax.tree.leaves(state.critic["params"]["points"]["MLP_0"]), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        read = jax.jit(lambda a, c, o: policy.apply(a, o, sac.encode(c, o)))(state.actor, state.critic, batch.obs)
        np.testing.assert_allclose(np.asarray(alone[0]), np.asarray(read[0]), rtol=1e-5, atol=1e-6)
    else:
        first_copy = first.actor["params"]["TokenEncoder_0"]["MLP_0"]
        assert not all(
            np.array_equal(a, b) for a, b in zip(jax.tree.leaves(copy), jax.tree.leaves(first_copy), strict=True)
        )
