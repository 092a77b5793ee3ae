"""A replay buffer on the device: a ring of fixed capacity over any pytree of transitions.

Pure functions, fixed shapes: `add` writes a batch of rows at the cursor (wrapping), `sample`
draws rows uniformly from those written. Everything stays inside one jitted train step.
"""

from __future__ import annotations

from typing import Any

import flax.struct
import jax
import jax.numpy as jnp


@flax.struct.dataclass
class Replay:
    data: Any  # pytree, each leaf (capacity, ...)
    cursor: jax.Array  # () int32: the next row written
    size: jax.Array  # () int32: rows written so far, at most the capacity

    @property
    def capacity(self) -> int:
        return jax.tree.leaves(self.data)[0].shape[0]


def init(example: Any, capacity: int) -> Replay:
    """An empty buffer for rows shaped like `example` (a pytree of one transition, no batch axis)."""
    data = jax.tree.map(lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.asarray(x).dtype), example)
    return Replay(data=data, cursor=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32))


def add(buffer: Replay, rows: Any) -> Replay:
    """Writes a batch of rows (each leaf (n, ...), n <= capacity) at the cursor, wrapping."""
    return add_masked(buffer, rows, jnp.ones(jax.tree.leaves(rows)[0].shape[0], bool))


def add_masked(buffer: Replay, rows: Any, keep: jax.Array) -> Replay:
    """Writes the rows where `keep` (n,) is True, in order, at the cursor (fixed shapes: the
    others are dropped inside the scatter)."""
    cap = buffer.capacity
    rank = jnp.cumsum(keep) - 1  # position among the kept rows
    index = jnp.where(keep, (buffer.cursor + rank) % cap, cap)  # cap: out of bounds, dropped
    n = jnp.sum(keep).astype(jnp.int32)
    if keep.shape[0] > cap:
        raise ValueError(f"{keep.shape[0]} rows do not fit a buffer of {cap}")
    data = jax.tree.map(lambda d, r: d.at[index].set(r.astype(d.dtype), mode="drop"), buffer.data, rows)
    return Replay(data=data, cursor=(buffer.cursor + n) % cap, size=jnp.minimum(buffer.size + n, cap))


def sample(buffer: Replay, key: jax.Array, batch: int) -> Any:
    """`batch` rows drawn uniformly (with replacement) from the rows written; the buffer must hold
    at least one."""
    index = jax.random.randint(key, (batch,), 0, jnp.maximum(buffer.size, 1))
    return jax.tree.map(lambda d: d[index], buffer.data)
