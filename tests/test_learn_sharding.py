"""Training over several devices (learn.sharding): sharded replay rings against one ring per
shard, the same program's numbers on one device and split over four host devices (a subprocess:
the device count is fixed when JAX starts), and a checkpoint written on four restored on one."""

import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from sharding_probe import CAPACITY, EXAMPLE, SHARDS, ring_inputs

from xhand_mjx.learn import checkpoint, replay, sharding

PROBE = Path(__file__).with_name("sharding_probe.py")


def _probe(mode: str, out: Path, devices: int = 4):
    env = dict(os.environ)
    env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={devices}".strip()
    env["PYTHONPATH"] = os.pathsep.join([str(PROBE.parent), *sys.path])
    done = subprocess.run(
        [sys.executable, str(PROBE), mode, str(out)], env=env, capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr[-3000:]


def _shifted(rows, i: int):
    return jax.tree.map(lambda x: x + 100 * i, rows)


def _block(tree, s: int, n: int):
    """Rows [s n, (s + 1) n) of every leaf."""
    return jax.tree.map(lambda x: x[s * n : (s + 1) * n], tree)


def test_a_sharded_ring_holds_what_one_ring_per_shard_holds():
    buffer, rows, keep, key, _ = ring_inputs()
    n, c = keep.shape[0] // SHARDS, CAPACITY // SHARDS
    # the reference: shard s's block of rows written into a ring of its own, three times
    rings = [replay.init(EXAMPLE, c) for _ in range(SHARDS)]
    for i in range(3):
        buffer = replay.add_masked(buffer, _shifted(rows, i), keep)
        rings = [replay.add_masked(r, _block(_shifted(rows, i), s, n), _block(keep, s, n)) for s, r in enumerate(rings)]
    assert buffer.shards == SHARDS and buffer.cursor.shape == (SHARDS,)
    for s, r in enumerate(rings):
        np.testing.assert_array_equal(buffer.data["id"][s * c : (s + 1) * c], r.data["id"])
        assert int(buffer.size[s]) == int(r.size) and int(buffer.cursor[s]) == int(r.cursor)
    assert int(replay.drawable(buffer)) == sum(int(r.size) for r in rings)
    # each shard's share of a draw comes from its own written rows, shard 0's first
    drawn = replay.sample(buffer, key, 16)["id"].reshape(SHARDS, 4)
    for s, r in enumerate(rings):
        assert set(np.asarray(drawn[s]).tolist()) <= set(np.asarray(r.data["id"][: int(r.size)]).tolist())


def test_a_tagged_sharded_ring_drops_a_tag_in_every_shard():
    ring = replay.init(EXAMPLE, 16, tagged=True, shards=2)
    rows = {"x": jnp.zeros((4, 3)), "id": jnp.arange(4, dtype=jnp.int32)}
    ring = replay.add_masked(ring, rows, jnp.ones(4, bool), tags=jnp.asarray([7, 8, 7, 9]))
    assert int(replay.drawable(ring)) == 4
    ring = replay.drop(ring, jnp.asarray([7, 9]), jnp.asarray([True, False]))
    assert int(replay.drawable(ring)) == 2  # the rows tagged 7, one in each shard
    drawn = replay.sample(ring, jax.random.PRNGKey(0), 32)["id"]
    assert set(np.asarray(drawn).tolist()) == {1, 3}


def test_shard_major_puts_each_shards_envs_rows_together():
    envs, slots, shards = 6, 2, 3
    rows = jnp.arange(slots * envs)  # slot-major: slot j of env e at j * envs + e
    order = np.asarray(sharding.shard_major(rows, shards, envs))
    env_of, slot_of = order % envs, order // envs
    for s in range(shards):  # shard s's block: its two envs, both slots
        block = slice(s * slots * 2, (s + 1) * slots * 2)
        assert set(env_of[block].tolist()) == {2 * s, 2 * s + 1}
        assert sorted(slot_of[block].tolist()) == [0, 0, 1, 1]
    np.testing.assert_array_equal(sharding.shard_major(rows, 1, envs), rows)


def test_sizes_that_do_not_split_are_refused_before_anything_is_built():
    with pytest.raises(ValueError, match="multiple of the 2 devices"):
        sharding.check_shards(3, 2, {"envs": 6})
    with pytest.raises(ValueError, match="batch 10 must be multiples of the 4 shards"):
        sharding.check_shards(4, 2, {"envs": 8, "batch": 10})
    with pytest.raises(ValueError, match="does not split into 3 shards"):
        replay.init(EXAMPLE, 16, shards=3)
    with pytest.raises(ValueError, match="asked for 2 devices"):
        sharding.mesh(len(jax.devices()) + 1)


def test_the_ring_program_split_over_four_devices_gives_the_one_device_numbers(tmp_path):
    _probe("ring", tmp_path / "ring.npz")
    got = np.load(tmp_path / "ring.npz")
    assert int(got["devices"]) == 4
    ones = sorted(k for k in got.files if k.startswith("one_"))
    assert ones
    for k in ones:
        np.testing.assert_allclose(got[k], got["four_" + k[4:]], rtol=1e-6, atol=1e-6, err_msg=k)
    # the ring stayed split: each device holds one shard's rows
    np.testing.assert_array_equal(got["four_rows_per_device"], [CAPACITY // 4] * 4)


def test_a_checkpoint_written_on_four_devices_restores_on_one(tmp_path):
    _probe("checkpoint", tmp_path / "run")
    buffer, rows, keep, _, _ = ring_inputs()
    want = replay.add_masked(buffer, rows, keep)
    like = {"ring": replay.init(EXAMPLE, CAPACITY, shards=SHARDS)}
    restored = checkpoint.restore(checkpoint.latest(tmp_path / "run"), like)["ring"]
    assert len(jax.devices()) == 1 or restored.data["x"].sharding.device_set == {jax.devices()[0]}
    for a, b in zip(jax.tree.leaves(restored), jax.tree.leaves(want), strict=True):
        np.testing.assert_array_equal(a, b)


# The attention's key bias gets no gradient (a softmax over the keys ignores a shift that every
# key shares), so Adam turns its rounding-level gradient into full steps of either sign: it is
# only checked finite. A contact's frame is defined only while it is active (dist < 0).
NO_GRADIENT = "['key']['bias']"


@pytest.mark.slow  # two train-step programs (one device, four): minutes of CPU compile
def test_train_steps_of_four_shards_give_the_same_numbers_on_one_device_and_on_four(tmp_path):
    """The warm-up steps (env, rings) and K updates on their rings agree to float rounding. The
    training step after them is only checked finite and filling each shard alike: once the
    policy acts, a batch per device rounds its matmuls otherwise, and the contact solver
    amplifies that (qacc differs by tens of % after one step of contact)."""
    _probe("train", tmp_path / "train.npz")
    got = np.load(tmp_path / "train.npz")
    assert int(got["devices_1_split"]) == 1 and int(got["devices_4_split"]) == 4
    assert got["devices_1_finite"] and got["devices_4_finite"]
    leaves = [k for k in got.files if k.startswith("devices_1/")]
    assert len(leaves) > 200 and any(k.startswith("devices_1/updates") for k in leaves)
    for k in sorted(leaves):  # the first difference names the leaf and the stage
        a, b = got[k], got["devices_4/" + k[len("devices_1/") :]]
        if NO_GRADIENT in k:
            assert np.isfinite(a).all() and np.isfinite(b).all(), k
        elif k.endswith("contact.frame"):
            active = got[k[: -len("frame")] + "dist"] < 0
            np.testing.assert_allclose(a[active], b[active], rtol=1e-4, atol=1e-5, err_msg=k)
        elif np.issubdtype(a.dtype, np.floating):
            if not k.startswith("devices_1/training"):
                np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-5, err_msg=k)
        else:
            np.testing.assert_array_equal(a, b, err_msg=k)
