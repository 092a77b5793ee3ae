"""Training over the devices of one host: the envs and the replay rings split, the rest copied.

A run has `TrainConfig.shards` S (1 by default): each hand's envs and both replay rings are cut
into S equal shards (learn.replay's sharded rings: shard s holds the rows of envs
[s E / S, (s + 1) E / S) and draws batch / S rows of each update's batch). The shards are what
the program computes, so a run gives the same numbers on any number of devices D that divides
S: on D devices each holds S / D shards (its envs, their rows, its part of each batch), and the
networks, their optimizers, the adapters and the counters are copied on every device. Nothing
else changes: the train step is the same function, jit partitions it over the mesh (GSPMD), and
the gradients of a batch split over the devices are summed across them by the partitioned mean.

`xhand train --devices D` starts a run of S = D shards on the first D devices; a run continued on
fewer devices keeps its S (the checkpoint holds its shards), e.g. a run of 4 shards written on
4 cards continues on 1.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "shards"  # the mesh axis the envs and the replay rows are split along


def mesh(devices: int | None = None) -> Mesh:
    """A 1-D mesh over the first `devices` devices (None: all visible)."""
    available = jax.devices()
    n = len(available) if devices is None else devices
    if not 1 <= n <= len(available):
        raise ValueError(f"asked for {n} devices, {len(available)} are visible ({available[0].platform})")
    return Mesh(np.array(available[:n]), (AXIS,))


def check_shards(shards: int, devices: int, sizes: dict[str, int]) -> None:
    """ValueError unless `shards` is a multiple of `devices` and divides every size in `sizes`
    (envs per hand, batch, ring capacities), before anything is built."""
    if shards < 1 or shards % devices:
        raise ValueError(f"shards must be a positive multiple of the {devices} devices, got {shards}")
    bad = {k: v for k, v in sizes.items() if v % shards}
    if bad:
        raise ValueError(f"{', '.join(f'{k} {v}' for k, v in bad.items())} must be multiples of the {shards} shards")


def check_config(config, devices: int) -> None:
    """`check_shards` of a TrainConfig: its shards over `devices`, its envs, batch and rings."""
    sizes = {"envs": config.envs, "batch": config.batch, "buffer": config.buffer, "expert_buffer": config.expert_buffer}
    check_shards(config.shards, devices, sizes)


def state_shardings(state, mesh: Mesh, envs: int):
    """Where each leaf of a TrainState lives: every hand's per-env arrays (leading axis `envs`)
    and the replay rings (rows, and the shards' cursors and sizes) split along their first axis,
    everything else copied on every device."""
    split, copied = NamedSharding(mesh, PartitionSpec(AXIS)), NamedSharding(mesh, PartitionSpec())

    def per_env(tree):
        return jax.tree.map(lambda x: split if np.ndim(x) >= 1 and np.shape(x)[0] == envs else copied, tree)

    def ring(buffer):
        return jax.tree.map(lambda x: split if np.ndim(x) >= 1 else copied, buffer)

    everywhere = jax.tree.map(lambda _: copied, state)
    hands = tuple(
        h.replace(
            env=per_env(run.env),
            obs=per_env(run.obs),
            pending=per_env(run.pending),
            open_rows=per_env(run.open_rows),
            episode_id=per_env(run.episode_id),
        )
        for h, run in zip(everywhere.hands, state.hands, strict=True)
    )
    return everywhere.replace(agent=ring(state.agent), expert=ring(state.expert), hands=hands)


def replicated(tree, mesh: Mesh):
    """`tree` copied on every device of `mesh` (as is on one device: no copy of its arrays)."""
    if mesh.devices.size == 1:
        return tree
    return jax.device_put(tree, NamedSharding(mesh, PartitionSpec()))


def shard_major(x: jax.Array, shards: int, envs: int) -> jax.Array:
    """Rows ordered slot-major over the envs ((k E, ...): slot j of env e at j E + e) reordered
    shard by shard (shard s's envs, all their slots, first), as a sharded ring's `add` takes them."""
    if shards == 1:
        return x
    k = x.shape[0] // envs
    y = x.reshape((k, shards, envs // shards) + x.shape[1:])
    return y.swapaxes(0, 1).reshape(x.shape)
