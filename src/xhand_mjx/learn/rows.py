"""The learning rows of a train step: one-step rows, the delayed terminal transition of a stop
(held until its lift test ends), and n-step returns whose sums stay open per env until they
close (`transition_rows`, docs/method.md §7.1).
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp

from xhand_mjx.learn.sac import Batch


@flax.struct.dataclass
class OpenRows:
    """Per env, the learning rows of the current episode whose n-step sums are still open: at
    most n - 1, right-aligned (the newest in the last slot). Each holds its own step's (s, a,
    R_g, R_c); they all share one s', the newest one's, which is the env's current observation
    (or, while a stop waits for its lift test, the stop's s), so none is stored."""

    rows: Batch  # (E, n - 1, ...); done and next_obs None
    count: jax.Array  # (E,) int32 rows open, in the last `count` slots


def empty_rows(example: Batch, n: int) -> Batch:
    """`n` rows of zeros shaped like the row `example` (leading axis n)."""
    return jax.tree.map(lambda x: jnp.zeros((n,) + x.shape, x.dtype), example)


def where_rows(mask: jax.Array, a: Batch, b: Batch) -> Batch:
    """Per row (the leading axis), `a` where `mask`, else `b`."""
    return jax.tree.map(lambda x, y: jnp.where(mask.reshape((-1,) + (1,) * (x.ndim - 1)), x, y), a, b)


def terminal_reward(grasp_terminal: jax.Array, lift_done: jax.Array, success: jax.Array, bonus: jax.Array) -> jax.Array:
    """The terminal R_g the learner stores (E,): the env's (180 S + 1200 Q1 where the lift test
    ended this step, else 0) plus `bonus` where that test succeeded (TrainConfig.success_bonus)."""
    return grasp_terminal + jnp.where(lift_done & success, bonus, 0.0)


def transition_rows(
    step_rows: Batch, pending: Batch, open_rows: OpenRows | None, flags: dict, grasp_terminal: jax.Array, gamma: float
):
    """This step's learning rows and which to keep, the stops still waiting, and the open rows.

    `step_rows` are (s, a, R_g = the step's, R_c, done = 0, s') of every env (E,). With
    `open_rows` None (n_step 1): a reaching step that did not stop is kept as it is (a
    truncation too: done stays 0, s' is bootstrapped). A stop is not kept now: its row waits in
    `pending` until its lift test ends ("lift_done"), when it is kept with R_g = `grasp_terminal`
    (180 S + 1200 Q1) and done = 1. An unstable env keeps nothing.

    With n > 1 (`open_rows` of n - 1 slots) a row is the n-step return from its s: R_g = sum_{k<m}
    gamma^k R_g(t+k), s' the state m steps later, `horizon` m, R_c its own step's. Per env the
    episode's rows wait in `open_rows` until their sums close:
      - a reaching step's row joins; the oldest open row, once it holds n rewards, is kept with
        m = n and done = 0;
      - a stop is the last row of every sum that reaches it, and its R_g is known only when its
        lift test ends: the stop waits in `pending` and the open rows (the n - 1 before it at
        most) wait with it; when the lift test ends, the stop and all of them are kept with
        their sums up to the stop's R_g = `grasp_terminal` and done = 1 (m counts the stop);
      - a truncation (step limit) keeps the step's row and all open rows with done = 0 and s'
        the last real state (each m the steps to it);
      - an unstable env keeps its open rows as truncated at the last state before the fault
        (the step's own row and a waiting stop are dropped, as with n 1).
    Every episode end thus empties the open rows. n 1 is the same rule with no open rows, and
    gives the rows above exactly (with no `horizon`: one-step rows keep their layout).

    Returns rows (n E,) (slot-major: for n 1, env order), keep (n E,), pending and open_rows."""
    terminate, lift_done, unstable = flags["terminate"], flags["lift_done"], flags["unstable"]
    e = step_rows.reward_g.shape[0]
    pending = where_rows(terminate, step_rows, pending)
    if open_rows is None:  # n 1: no rows open before the newest
        opened = jax.tree.map(
            lambda x: jnp.zeros((e, 0) + x.shape[1:], x.dtype), step_rows.replace(done=None, next_obs=None)
        )
        open_rows = OpenRows(rows=opened, count=jnp.zeros(e, jnp.int32))
    n = open_rows.rows.reward_g.shape[1] + 1
    joins = flags["reaching"] & ~unstable  # this step's row enters (a stop's waits in pending)
    ended = lift_done | (joins & flags["truncated"]) | unstable  # every open sum closes
    newest = where_rows(lift_done, pending.replace(reward_g=grasp_terminal), step_rows)
    newest_valid = (joins & ~terminate) | lift_done
    # the window: the open rows then the newest, (E, n); valid slots are contiguous, ending at
    # the newest (or, without it, at the last open row)
    window = jax.tree.map(
        lambda o, x: jnp.concatenate([o, x[:, None]], axis=1), open_rows.rows, newest.replace(done=None, next_obs=None)
    )
    slot = jnp.arange(n)
    valid = jnp.concatenate([slot[None, :-1] >= n - 1 - open_rows.count[:, None], newest_valid[:, None]], axis=1)
    later = (slot[None, :] >= slot[:, None])[None] & valid[:, None, :]  # (E, i, j): reward j is in row i's sum
    powers = gamma ** jnp.maximum(slot[None, :] - slot[:, None], 0).astype(jnp.float32)  # gamma^(j - i)
    reward_g = jnp.sum(jnp.where(later, powers[None] * window.reward_g[:, None, :], 0.0), axis=-1)
    horizon = jnp.sum(later, axis=-1).astype(jnp.float32)
    # s' of the closed sums: the newest row's, or without it the last state before this step
    last = where_rows(flags["reaching"], step_rows.obs, pending.obs)
    next_obs = where_rows(newest_valid, newest.next_obs, last)
    regular = joins & ~terminate & ~flags["truncated"]
    keep = valid & (ended[:, None] | (regular[:, None] & (slot == 0)[None]))
    done = jnp.broadcast_to(lift_done[:, None], (e, n)).astype(step_rows.done.dtype)
    rows = window.replace(
        reward_g=reward_g,
        done=done,
        horizon=None if n == 1 else horizon,
        next_obs=jax.tree.map(lambda x: jnp.broadcast_to(x[:, None], (e, n) + x.shape[1:]), next_obs),
    )
    slot_major = lambda x: jnp.swapaxes(x, 0, 1).reshape((n * e,) + x.shape[2:])
    rows, keep = jax.tree.map(slot_major, rows), slot_major(keep)
    # what stays open: after a row joins, the window less its oldest slot; after an episode end,
    # nothing; otherwise (a stop waiting, a lift test, an env waiting for its reset) as it was
    shifted = OpenRows(rows=jax.tree.map(lambda x: x[:, 1:], window), count=jnp.minimum(open_rows.count + 1, n - 1))
    kept = where_rows(regular, shifted, open_rows)
    kept = kept.replace(count=jnp.where(ended, 0, kept.count))
    return rows, keep, pending, (None if n == 1 else kept)
