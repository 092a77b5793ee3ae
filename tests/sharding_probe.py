"""Run by tests/test_learn_sharding.py in a subprocess of 4 host devices
(XLA_FLAGS=--xla_force_host_platform_device_count=4, which must be set before JAX starts):
`python sharding_probe.py MODE OUT` writes what the parent test compares into OUT (an .npz,
or a checkpoint folder).

ring:        a sharded ring's add, draw and a gradient on the drawn batch, one program run on
             one device and split over four; both results and each output's per-device rows
checkpoint:  a sharded ring split over four devices, saved as a checkpoint (learn.checkpoint)
train:       a small env's Trainer with 4 shards on one device and on four: two warm-up steps,
             K updates on their rings, a training step
"""

import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec

from xhand_mjx.learn import checkpoint, replay, sharding

EXAMPLE = {"x": jnp.zeros(3), "id": jnp.zeros((), jnp.int32)}
SHARDS, CAPACITY, ROWS, BATCH = 4, 32, 16, 8


def ring_inputs():
    rng = np.random.default_rng(0)
    buffer = replay.init(EXAMPLE, CAPACITY, shards=SHARDS)
    rows = {"x": jnp.asarray(rng.normal(size=(ROWS, 3)), jnp.float32), "id": jnp.arange(ROWS, dtype=jnp.int32)}
    keep = jnp.asarray(rng.random(ROWS) < 0.7)
    return buffer, rows, keep, jax.random.PRNGKey(3), jnp.asarray([0.5, -1.0, 2.0])


def ring_program(buffer, rows, keep, key, w):
    for i in range(3):  # three adds: each shard's cursor moves on its own
        buffer = replay.add_masked(buffer, {"x": rows["x"] + i, "id": rows["id"] + 100 * i}, keep)
    batch = replay.sample(buffer, key, BATCH)
    grad = jax.grad(lambda w: jnp.mean((batch["x"] @ w - batch["id"].astype(jnp.float32)) ** 2))(w)
    return buffer, batch, grad


def place(mesh, tree, split):
    spec = PartitionSpec(sharding.AXIS) if split else PartitionSpec()
    return jax.device_put(tree, NamedSharding(mesh, spec))


def ring(out: Path):
    buffer, rows, keep, key, w = ring_inputs()
    one = jax.jit(ring_program)(*jax.device_put((buffer, rows, keep, key, w), jax.devices()[0]))
    mesh = sharding.mesh(4)
    split_in = (place(mesh, buffer, True), place(mesh, rows, True), place(mesh, keep, True))
    four = jax.jit(ring_program)(*split_in, place(mesh, key, False), place(mesh, w, False))
    flat = {}
    for name, tree in (("one", one), ("four", four)):
        for i, leaf in enumerate(jax.tree.leaves(tree)):
            flat[f"{name}_{i}"] = np.asarray(leaf)
    # rows of the ring's data each device holds after the split program
    flat["four_rows_per_device"] = np.array([s.data.shape[0] for s in four[0].data["x"].addressable_shards])
    flat["devices"] = np.array(len(jax.devices()))
    np.savez(out, **flat)


def save_checkpoint(out: Path):
    buffer, rows, keep, _, _ = ring_inputs()
    buffer = replay.add_masked(buffer, rows, keep)
    split = place(sharding.mesh(4), buffer, True)
    assert len(split.data["x"].sharding.device_set) == 4
    checkpoint.save(out, {"ring": split}, steps=7)


def train(out: Path):
    import tempfile

    import trimesh
    from test_env_core import made_object
    from urdf_hand import write_urdf_hand

    from xhand_mjx import hands
    from xhand_mjx.env.core import GraspEnv
    from xhand_mjx.env.state import EnvConfig
    from xhand_mjx.geometry.ibs import IbsConfig
    from xhand_mjx.learn.networks import NetConfig
    from xhand_mjx.learn.train import TrainConfig, Trainer

    hand = hands.load_external(*write_urdf_hand(Path(tempfile.mkdtemp())))
    box = made_object("box", trimesh.creation.box((0.06, 0.04, 0.05)))
    env = GraspEnv(hand, [box], EnvConfig(ibs=IbsConfig(n_points=64, max_cells=512)))
    net = NetConfig(point_mlp=(16, 32), keypoint_mlp=(16,), width=32, layers=1, heads=2, ffn=32, decoder=(32,))
    config = TrainConfig(
        envs=4, batch=16, updates=2, buffer=64, expert_buffer=64, adapter_pretrain=0, reset_capacity=2, net=net,
        n_step=2, shards=SHARDS,
    )  # fmt: skip
    flat = {}

    def record(devices, label, tree):
        for path, leaf in jax.tree_util.tree_flatten_with_path(jax.device_get(tree))[0]:
            flat[f"devices_{devices}/{label}{jax.tree_util.keystr(path)}"] = np.asarray(leaf)

    for devices in (1, 4):
        trainer = Trainer({"a": env}, config, devices)
        state = trainer.init(jax.random.PRNGKey(0))
        for i in range(2):  # the expert's warm-up: the env steps and both rings' rows
            state, metrics = trainer.jit_step(state, expert=True)
            record(devices, f"warmup_{i}", (state, metrics))
        # K updates on those rings alone (the SAC math, apart from the physics' sensitivity)
        bc_weight = trainer.recipe.imitation_weight(state.env_steps)
        q_filter = trainer.recipe.q_filter_at(state.env_steps)
        updates = jax.jit(trainer._updates)(
            state.sac, state.agent, state.expert, jax.random.PRNGKey(5), trainer.recipe, bc_weight, q_filter
        )
        record(devices, "updates", updates)
        state, metrics = trainer.jit_step(state, expert=False)  # a training step: the policy acts
        record(devices, "training", (state.agent.size, metrics))
        flat[f"devices_{devices}_finite"] = np.array(all(np.isfinite(x).all() for x in jax.tree.leaves(state)))
        flat[f"devices_{devices}_split"] = np.array(len(state.agent.data.action.sharding.device_set))
    np.savez(out, **flat)


if __name__ == "__main__":
    mode, out = sys.argv[1], Path(sys.argv[2])
    {"ring": ring, "checkpoint": save_checkpoint, "train": train}[mode](out)
