"""Integrity of saved policies (learn.checkpoint.save_policy / load_policy): policy.json holds the
sha256 of policy.msgpack, a load refuses damaged, non-finite or absurd weights naming the file,
and a policy.json from before checksums still loads, with a warning (issue 26)."""

import dataclasses
import hashlib
import json

import jax
import numpy as np
import pytest
from test_cli_bad_input import SlowWorkStarted, no_slow_work, refused  # noqa: F401  (a fixture)
from test_learn_networks import SMALL, random_tokens
from typer.testing import CliRunner

from xhand_mjx import cli
from xhand_mjx.learn import checkpoint
from xhand_mjx.learn.adapter import AdapterConfig
from xhand_mjx.learn.networks import Policy

META = {"env_steps": 5, "hands": ["shadow"], "points": 64, "adapter": dataclasses.asdict(AdapterConfig())}


@pytest.fixture(scope="module")
def actor():
    """Random parameters of the SMALL policy network (its shapes, without running its init)."""
    shapes = jax.eval_shape(Policy(SMALL).init, jax.random.PRNGKey(0), random_tokens(jax.random.PRNGKey(1)))
    rng = np.random.default_rng(0)
    return jax.tree.map(lambda s: rng.normal(0.0, 0.1, s.shape).astype(s.dtype), shapes)


def saved(folder, actor):
    checkpoint.save_policy(folder, SMALL, actor, {}, META)
    return folder


def with_first_weight(actor, value):
    """The actor's parameters with the first entry of its first parameter set to `value`."""
    leaves, treedef = jax.tree.flatten(actor)
    first = np.array(leaves[0])
    first.flat[0] = value
    return jax.tree.unflatten(treedef, [first, *leaves[1:]])


def test_save_records_the_weights_checksum_and_load_returns_the_weights(tmp_path, actor):
    run = saved(tmp_path / "run", actor)
    head = json.loads((run / "policy.json").read_text())
    assert head["weights_sha256"] == hashlib.sha256((run / "policy.msgpack").read_bytes()).hexdigest()
    loaded = checkpoint.load_policy(run).actor
    for a, b in zip(jax.tree.leaves(loaded), jax.tree.leaves(actor), strict=True):
        np.testing.assert_array_equal(a, b)


def test_weights_changed_after_the_save_are_refused(tmp_path, actor):
    run = saved(tmp_path / "run", actor)
    body = bytearray((run / "policy.msgpack").read_bytes())
    weights = np.asarray(jax.tree.leaves(actor)[0]).tobytes()
    body[body.index(weights)] ^= 0x01  # the lowest bit of one weight: the file still decodes
    (run / "policy.msgpack").write_bytes(bytes(body))
    with pytest.raises(checkpoint.CheckpointError, match=r"policy\.msgpack is damaged: its sha256 differs"):
        checkpoint.load_policy(run)
    (run / "policy.msgpack").write_bytes(b"\x00not a policy")  # not msgpack at all: named as such
    with pytest.raises(checkpoint.CheckpointError, match=r"cannot read .*policy\.msgpack"):
        checkpoint.load_policy(run)


@pytest.mark.parametrize(
    "value, named", [(np.nan, "holds NaN or inf"), (np.inf, "holds NaN or inf"), (1e38, "> 1e+06")]
)
def test_non_finite_or_absurd_weights_are_refused_naming_the_file(tmp_path, actor, value, named):
    run = saved(tmp_path / "run", with_first_weight(actor, value))  # checksum of the bad weights
    with pytest.raises(checkpoint.CheckpointError, match=r"policy\.msgpack is damaged: parameter .*") as info:
        checkpoint.load_policy(run)
    assert named in str(info.value)


def without_checksum(run):
    head = json.loads((run / "policy.json").read_text())
    del head["weights_sha256"]
    (run / "policy.json").write_text(json.dumps(head))
    return run


def test_a_policy_json_from_before_checksums_loads_with_a_warning(tmp_path, actor):
    run = without_checksum(saved(tmp_path / "run", actor))
    with pytest.warns(UserWarning, match="no weights checksum"):
        checkpoint.load_policy(run)
    # the finite check still guards such a file
    bad = without_checksum(saved(tmp_path / "bad", with_first_weight(actor, np.nan)))
    with pytest.warns(UserWarning), pytest.raises(checkpoint.CheckpointError, match="NaN or inf"):
        checkpoint.load_policy(bad)


def test_the_cli_refuses_damaged_weights_before_the_env_build(tmp_path, actor, no_slow_work):  # noqa: F811
    run = saved(tmp_path / "run", with_first_weight(actor, np.nan))
    line = refused("evaluate", "--run", run, "--hand", "shadow", "--objects", "mug")
    assert "policy.msgpack is damaged" in line
    # an old policy.json: one warning line, then the work starts
    old = without_checksum(saved(tmp_path / "old", actor))
    result = CliRunner().invoke(cli.app, ["evaluate", "--run", str(old), "--hand", "shadow", "--objects", "mug"])
    assert isinstance(result.exception, SlowWorkStarted), result.output
    assert result.stderr.startswith("warning: ") and "no weights checksum" in result.stderr


def test_physics_values_out_of_range_in_policy_json_are_refused(tmp_path, actor, no_slow_work):  # noqa: F811
    """policy.json's physics record is checked by value too (substeps 0 would divide by zero)."""
    import dataclasses as dc

    from xhand_mjx.env.scene import PhysicsConfig

    for field, value in (("substeps", 0), ("iterations", -2), ("impratio", 0.0), ("max_contact_points", 0)):
        folder = tmp_path / field
        checkpoint.save_policy(
            folder, SMALL, actor, {}, META | {"physics": dc.asdict(PhysicsConfig()) | {field: value}}
        )
        assert field in refused("evaluate", "--run", folder, "--hand", "shadow", "--objects", "mug")


def test_the_shipped_policy_loads_and_acts_on_tokens_of_its_size():
    """The policy the package ships (learn.shipped) passes load_policy's checks (checksum, finite,
    the network its policy.json describes), says how it was made, and its actor gives finite actions
    in [-1, 1] (37 entries: wrist 6, keypoints 30, stop) on tokens of its N."""
    from xhand_mjx.learn.networks import sample_action
    from xhand_mjx.learn.shipped import shipped_folder, shipped_names

    assert "shadow" in shipped_names()
    folder = shipped_folder("shadow")
    bundle = checkpoint.load_policy(folder)
    assert bundle.hands == ("shadow",) and bundle.points == 1024 and bundle.adapters == {}
    assert "xhand train" in (folder / "ABOUT.md").read_text()
    assert json.loads((folder / "run.json").read_text())["hands"] == ["shadow"]
    mean, log_std = Policy(bundle.net).apply(bundle.actor, random_tokens(jax.random.PRNGKey(2), n=bundle.points))
    action, _ = sample_action(mean, log_std, np.ones(mean.shape, bool), jax.random.PRNGKey(3))
    assert mean.shape == (3, 37)
    assert np.all(np.isfinite(np.asarray(action))) and np.all(np.abs(np.asarray(action)) <= 1.0)


def test_an_unknown_shipped_policy_is_refused_naming_the_shipped_ones():
    from xhand_mjx.learn.shipped import shipped_folder

    with pytest.raises(checkpoint.CheckpointError, match="shipped: shadow"):
        shipped_folder("allegro_from_nowhere")
