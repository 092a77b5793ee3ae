"""n-step rows (learn.rows.transition_rows): a scripted stream of steps of four envs, whose
rows are checked against an independent per-episode computation of the n-step returns and
against numbers worked by hand: a stop whose lift test ends steps later, a truncation by the
step limit, faults while reaching and during a lift test; and n 1 against the one-step rule."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from xhand_mjx.learn.sac import Batch
from xhand_mjx.learn.train import OpenRows, transition_rows

GAMMA = 0.5  # exact powers: the hand-worked sums below are exact in float32
TERMINAL = 100.0  # the stop's R_g once its lift test ends (180 S + 1200 Q1 in the env)

# one event per env and step: r reach, s stop, l a lift-test step, L the lift test ends, T a
# reach that the step limit truncates, U a fault while reaching, u a fault during a lift test,
# w an env that waits for its reset (not reaching)
SCRIPT = [
    "rrrrsllLrr",  # a stop after 4 reaches; its lift test ends 3 steps later
    "rrTrrUwrrr",  # a truncation at step 2; a fault while reaching at step 5
    "rsLrsuwwrr",  # a stop after 1 reach; a fault in the lift test of the next stop
    "rrrrrrrrrr",  # reaching throughout
]
STEPS = len(SCRIPT[0])


def step_reward(env, t):
    return -1.0 - t - 10.0 * env  # R_g of a reaching step that did not stop


def flags_at(t):
    ev = np.array([s[t] for s in SCRIPT])
    return {
        "reaching": jnp.asarray(np.isin(ev, list("rsTU"))),
        "terminate": jnp.asarray(ev == "s"),
        "truncated": jnp.asarray(ev == "T"),
        "lift_done": jnp.asarray(ev == "L"),
        "unstable": jnp.asarray(np.isin(ev, list("Uu"))),
    }


def step_rows_at(t):
    """s = 100 env + t, s' = s + 1, a = s / 1000, R_c = 0.1 t; R_g as the env gives it (0 where
    the step did not reach or stopped)."""
    env = np.arange(len(SCRIPT))
    ev = np.array([s[t] for s in SCRIPT])
    s = (100.0 * env + t)[:, None]
    r_g = np.where(np.isin(ev, list("rTU")), step_reward(env, t), 0.0)
    return Batch(
        obs=jnp.asarray(s, jnp.float32),
        action=jnp.asarray(s / 1000.0, jnp.float32),
        reward_g=jnp.asarray(r_g, jnp.float32),
        reward_c=jnp.full((len(SCRIPT), 6), 0.1 * t, jnp.float32),
        done=jnp.zeros(len(SCRIPT), jnp.float32),
        next_obs=jnp.asarray(s + 1.0, jnp.float32),
    )


def empty_state(n, example):
    """No stop pending and (n > 1) no row open, in the layout of `example` (rows of every env)."""
    e = example.reward_g.shape[0]
    pending = jax.tree.map(jnp.zeros_like, example)
    if n == 1:
        return pending, None
    slot = lambda x: jnp.zeros((e, n - 1) + x.shape[1:], x.dtype)
    open_rows = OpenRows(
        rows=jax.tree.map(slot, example.replace(done=None, next_obs=None)), count=jnp.zeros(e, jnp.int32)
    )
    return pending, open_rows


def run_script(n):
    """Every kept row as (step emitted, s, R_g, m, done, s', R_c[0], a), and the rows as arrays."""
    e = len(SCRIPT)
    pending, open_rows = empty_state(n, step_rows_at(0))
    step = jax.jit(transition_rows, static_argnums=5)
    kept, raw = [], []
    for t in range(STEPS):
        flags = flags_at(t)
        terminal = jnp.where(flags["lift_done"], TERMINAL, 0.0)
        rows, keep, pending, open_rows = step(step_rows_at(t), pending, open_rows, flags, terminal, GAMMA)
        raw.append((rows, keep))
        horizon = np.ones(n * e) if rows.horizon is None else np.asarray(rows.horizon)
        for k in np.flatnonzero(np.asarray(keep)):
            kept.append(
                (
                    t,
                    float(rows.obs[k, 0]),
                    float(rows.reward_g[k]),
                    float(horizon[k]),
                    float(rows.done[k]),
                    float(rows.next_obs[k, 0]),
                    float(rows.reward_c[k, 0]),
                    float(rows.action[k, 0]),
                )
            )
    return kept, raw


def expected_rows(n):
    """The same rows from each env's episodes directly: a row's sum covers the next n rewards,
    or fewer where the episode's rewards end first; it is kept when its n-th reward comes from
    a plain reach, else when the episode ends (a stop's lift test, a truncation, a fault)."""
    out = []
    for env, script in enumerate(SCRIPT):
        episode = []  # (t, R_g; None for a stop until its lift test ends) of the current episode
        for t, ev in enumerate(script):
            if ev in "rT":
                episode.append((t, step_reward(env, t)))
            elif ev == "s":
                episode.append((t, None))
            if ev == "r" and len(episode) >= n:
                out.append(row(env, episode[-n:], t, done=False))
            if ev in "LTUu":
                if ev == "L":
                    episode[-1] = (episode[-1][0], TERMINAL)
                if ev == "u":
                    episode.pop()  # the stop never gets its reward
                # the rows whose n-th reward would be this step's or later (a fault's step has none)
                first = len(episode) - n + (1 if ev in "Uu" else 0)
                out += [row(env, episode[j:], t, done=ev == "L") for j in range(max(first, 0), len(episode))]
                episode = []
    return sorted(out)


def row(env, steps, emitted, done):
    """The kept row of the first of `steps`, whose sum covers them all."""
    t0, t_last = steps[0][0], steps[-1][0]
    total = sum(GAMMA**k * r for k, (_, r) in enumerate(steps))
    s = 100.0 * env + t0
    return (emitted, s, total, float(len(steps)), float(done), 100.0 * env + t_last + 1.0, 0.1 * t0, s / 1000.0)


def close(a, b):
    return len(a) == len(b) and all(np.allclose(x, y, rtol=1e-6, atol=1e-5) for x, y in zip(a, b, strict=True))


@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_n_step_rows_equal_the_returns_of_each_episode(n):
    got, want = sorted(run_script(n)[0]), expected_rows(n)
    assert close(got, want), (got, want)


def test_n_step_rows_by_hand():
    """n 3, gamma 1/2. Env 0 reaches at steps 0-3 (R_g -1, -2, -3, -4), stops at 4, and its lift
    test ends at 7 with R_g 100: rows 0 and 1 are kept as their sums fill (steps 2 and 3),
    rows 2, 3 and the stop wait for the lift test and then end at the stop with done 1."""
    rows = [r for r in run_script(3)[0] if r[1] < 100]  # env 0's (s = t)
    assert [r[:6] for r in rows[:5]] == [
        (2, 0.0, -1 - 2 / 2 - 3 / 4, 3.0, 0.0, 3.0),
        (3, 1.0, -2 - 3 / 2 - 4 / 4, 3.0, 0.0, 4.0),
        (7, 2.0, -3 - 4 / 2 + 100 / 4, 3.0, 1.0, 5.0),
        (7, 3.0, -4 + 100 / 2, 2.0, 1.0, 5.0),
        (7, 4.0, 100.0, 1.0, 1.0, 5.0),  # the stop's row, its R_c (0.4) its own step's
    ]
    assert rows[4][6] == pytest.approx(0.4)
    # env 1: truncated at step 2 (rows 0, 1, 2 kept then, bootstrapped from s' = 3); then
    # reaches at 3, 4 and faults at 5: rows 3 and 4 end at the last state before the fault (5)
    rows = [r[:6] for r in run_script(3)[0] if 100 <= r[1] < 200]
    assert rows[:5] == [
        (2, 100.0, -11 - 12 / 2 - 13 / 4, 3.0, 0.0, 103.0),
        (2, 101.0, -12 - 13 / 2, 2.0, 0.0, 103.0),
        (2, 102.0, -13.0, 1.0, 0.0, 103.0),
        (5, 103.0, -14 - 15 / 2, 2.0, 0.0, 105.0),
        (5, 104.0, -15.0, 1.0, 0.0, 105.0),
    ]
    # env 2: its second stop (step 4) faults in the lift test (5): the reach before it (3) is
    # kept as truncated at the stop's s (204); the stop itself is dropped
    rows = [r[:6] for r in run_script(3)[0] if 200 <= r[1] < 300]
    assert (5, 203.0, -24.0, 1.0, 0.0, 204.0) in rows and not any(r[1] == 204.0 for r in rows)


def one_step_rule(step_rows, pending, flags, grasp_terminal):
    """The one-step rows as stored before n-step returns: a reach that did not stop as it is, a
    stop with the terminal reward and done 1 when its lift test ends, nothing of a fault."""
    terminate, lift_done = flags["terminate"], flags["lift_done"]
    where = lambda m, a, b: jax.tree.map(lambda x, y: jnp.where(m.reshape((-1,) + (1,) * (x.ndim - 1)), x, y), a, b)
    pending = where(terminate, step_rows, pending)
    terminal = pending.replace(reward_g=grasp_terminal, done=jnp.ones_like(pending.done))
    keep = (flags["reaching"] & ~terminate & ~flags["unstable"]) | lift_done
    return where(lift_done, terminal, step_rows), keep, pending


def test_one_step_rows_are_the_one_step_rule_exactly():
    _, raw = run_script(1)
    pending = jax.tree.map(jnp.zeros_like, step_rows_at(0))
    for t, (rows, keep) in enumerate(raw):
        flags = flags_at(t)
        want, want_keep, pending = one_step_rule(
            step_rows_at(t), pending, flags, jnp.where(flags["lift_done"], TERMINAL, 0.0)
        )
        np.testing.assert_array_equal(np.asarray(keep), np.asarray(want_keep))
        assert rows.horizon is None
        for a, b in zip(jax.tree.leaves(rows), jax.tree.leaves(want), strict=True):
            np.testing.assert_array_equal(np.asarray(a)[np.asarray(keep)], np.asarray(b)[np.asarray(keep)])


@pytest.mark.parametrize("n", [1, 3])
def test_an_expert_label_stays_with_the_row_of_its_own_state(n):
    """Rows with the expert's label (TrainConfig.expert_labels): each kept row, a stop's delayed
    one and the n-step sums' included, holds the label of its own s (label = -s / 500, unlike a)."""
    labelled = lambda t: step_rows_at(t).replace(label=-step_rows_at(t).obs / 500.0)
    pending, open_rows = empty_state(n, labelled(0))
    kept = 0
    for t in range(STEPS):
        flags = flags_at(t)
        terminal = jnp.where(flags["lift_done"], TERMINAL, 0.0)
        rows, keep, pending, open_rows = transition_rows(labelled(t), pending, open_rows, flags, terminal, GAMMA)
        k = np.flatnonzero(np.asarray(keep))
        np.testing.assert_allclose(np.asarray(rows.label)[k], -np.asarray(rows.obs)[k] / 500.0, rtol=1e-6)
        kept += len(k)
    assert kept == len(expected_rows(n))  # every row of the stream was checked
