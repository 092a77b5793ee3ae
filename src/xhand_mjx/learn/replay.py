"""A replay buffer on the device: a ring of fixed capacity over any pytree of transitions.

Pure functions, fixed shapes: `add` writes a batch of rows at the cursor (wrapping), `sample`
draws rows uniformly from those written. Everything stays inside one jitted train step.

A ring of S > 1 shards (init's `shards`, for training over several devices: learn.sharding) is S
rings of capacity / S rows laid end to end along the row axis, each with its own cursor and size
((S,) arrays): shard s owns rows [s c, (s + 1) c). Every function then works shard by shard (a vmap
over the shards), so with the row axis split over the devices each device writes and draws only
its own rows: `add` gives shard s the s-th S-th of the rows it is handed, `sample` draws batch / S
rows from each shard, in shard order.
"""

from __future__ import annotations

from typing import Any

import flax.struct
import jax
import jax.numpy as jnp


@flax.struct.dataclass
class Replay:
    data: Any  # pytree, each leaf (capacity, ...)
    cursor: jax.Array  # () int32: the next row written ((S,): each shard's)
    size: jax.Array  # () int32: rows written so far, at most the capacity ((S,): each shard's)
    # a tagged ring (init's `tagged`): each row's tag (e.g. its episode) and whether it may be
    # drawn; `drop` clears the rows of given tags. None: untagged, every written row is drawn.
    tag: jax.Array | None = None  # (capacity,) int32
    valid: jax.Array | None = None  # (capacity,) bool

    @property
    def capacity(self) -> int:
        return jax.tree.leaves(self.data)[0].shape[0]

    @property
    def shards(self) -> int:
        return 1 if jnp.ndim(self.cursor) == 0 else self.cursor.shape[0]


def init(example: Any, capacity: int, tagged: bool = False, shards: int = 1) -> Replay:
    """An empty buffer for rows shaped like `example` (a pytree of one transition, no batch axis);
    `tagged`: its rows carry tags that `drop` can take out of the draw; `shards` > 1: that many
    rings of capacity / shards rows (the module docstring)."""
    if shards < 1 or capacity % shards:
        raise ValueError(f"a ring of {capacity} rows does not split into {shards} shards")
    data = jax.tree.map(lambda x: jnp.zeros((capacity,) + jnp.shape(x), jnp.asarray(x).dtype), example)
    tags = (jnp.full(capacity, -1, jnp.int32), jnp.zeros(capacity, bool)) if tagged else (None, None)
    counter = jnp.zeros(() if shards == 1 else (shards,), jnp.int32)
    return Replay(data=data, cursor=counter, size=counter, tag=tags[0], valid=tags[1])


def _split(tree: Any, shards: int) -> Any:
    """Each leaf's leading axis n as (shards, n / shards)."""
    return jax.tree.map(lambda x: x.reshape((shards, x.shape[0] // shards) + x.shape[1:]), tree)


def _per_shard(buffer: Replay) -> Replay:
    """A sharded ring as a batch of S one-shard rings (leading axis S on every leaf)."""
    return buffer.replace(
        data=_split(buffer.data, buffer.shards),
        tag=_split(buffer.tag, buffer.shards),
        valid=_split(buffer.valid, buffer.shards),
    )


def _joined(shards: Replay) -> Replay:
    """The inverse of `_per_shard`."""
    flat = lambda tree: jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), tree)
    return shards.replace(data=flat(shards.data), tag=flat(shards.tag), valid=flat(shards.valid))


def add(buffer: Replay, rows: Any) -> Replay:
    """Writes a batch of rows (each leaf (n, ...), n <= capacity) at the cursor, wrapping."""
    return add_masked(buffer, rows, jnp.ones(jax.tree.leaves(rows)[0].shape[0], bool))


def add_masked(buffer: Replay, rows: Any, keep: jax.Array, tags: jax.Array | None = None) -> Replay:
    """Writes the rows where `keep` (n,) is True, in order, at the cursor (fixed shapes: the
    others are dropped inside the scatter); a tagged ring takes their `tags` (n,) too. A ring of
    S shards gives shard s rows [s n / S, (s + 1) n / S) (n a multiple of S)."""
    s = buffer.shards
    if s == 1:
        return _add_masked(buffer, rows, keep, tags)
    if keep.shape[0] % s:
        raise ValueError(f"{keep.shape[0]} rows do not split over {s} shards")
    split = (_split(rows, s), _split(keep, s), None if tags is None else _split(tags, s))
    return _joined(jax.vmap(_add_masked)(_per_shard(buffer), *split))


def _add_masked(buffer: Replay, rows: Any, keep: jax.Array, tags: jax.Array | None) -> Replay:
    cap = buffer.capacity
    rank = jnp.cumsum(keep) - 1  # position among the kept rows
    index = jnp.where(keep, (buffer.cursor + rank) % cap, cap)  # cap: out of bounds, dropped
    n = jnp.sum(keep).astype(jnp.int32)
    if keep.shape[0] > cap:
        raise ValueError(f"{keep.shape[0]} rows do not fit a buffer of {cap}")
    data = jax.tree.map(lambda d, r: d.at[index].set(r.astype(d.dtype), mode="drop"), buffer.data, rows)
    out = Replay(data=data, cursor=(buffer.cursor + n) % cap, size=jnp.minimum(buffer.size + n, cap))
    if buffer.tag is None:
        return out
    if tags is None:
        raise ValueError("a tagged ring needs the rows' tags")
    return out.replace(
        tag=buffer.tag.at[index].set(tags.astype(jnp.int32), mode="drop"),
        valid=buffer.valid.at[index].set(True, mode="drop"),
    )


def drop(buffer: Replay, tags: jax.Array, which: jax.Array) -> Replay:
    """A tagged ring with its rows of the tags `tags[which]` ((m,), (m,) bool) out of the draw
    (in every shard)."""
    if buffer.shards > 1:
        return _joined(jax.vmap(lambda b: drop(b, tags, which))(_per_shard(buffer)))
    hit = jnp.any((buffer.tag[:, None] == tags[None, :]) & which[None, :], axis=1)
    return buffer.replace(valid=buffer.valid & ~hit)


def drawable(buffer: Replay) -> jax.Array:
    """() int32: the rows a draw can take (written, and in a tagged ring not dropped; all shards')."""
    return jnp.sum(buffer.size) if buffer.valid is None else jnp.sum(buffer.valid).astype(jnp.int32)


def sample(buffer: Replay, key: jax.Array, batch: int) -> Any:
    """`batch` rows drawn uniformly (with replacement) from the rows written (in a tagged ring,
    those not dropped); the buffer must hold at least one. A ring of S shards draws batch / S
    rows from each shard (each must hold one), shard 0's first."""
    s = buffer.shards
    if s > 1:
        if batch % s:
            raise ValueError(f"a batch of {batch} does not split over {s} shards")
        drawn = jax.vmap(lambda b, k: sample(b, k, batch // s))(_per_shard(buffer), jax.random.split(key, s))
        return jax.tree.map(lambda x: x.reshape((batch,) + x.shape[2:]), drawn)
    if buffer.valid is None:
        index = jax.random.randint(key, (batch,), 0, jnp.maximum(buffer.size, 1))
    else:  # uniform over the valid rows: the k-th valid row for k uniform below their count
        rank = jnp.cumsum(buffer.valid)
        k = jax.random.randint(key, (batch,), 0, jnp.maximum(rank[-1], 1))
        index = jnp.minimum(jnp.searchsorted(rank, k, side="right"), buffer.capacity - 1)
    return jax.tree.map(lambda d: d[index], buffer.data)
