"""Integrity of training checkpoints (learn.checkpoint.save / verify / restore): a checkpoint
records its files' sizes, a truncated or missing file is refused naming it (and the older
checkpoint to fall back on) before orbax reads anything, and `xhand train` refuses a damaged
checkpoint or a folder of another run before it builds any env (issue 26)."""

import json
from pathlib import Path

import numpy as np
import pytest
from test_cli_bad_input import no_slow_work, refused  # noqa: F401  (a fixture)

from xhand_mjx import cli
from xhand_mjx.env.state import train_env_config
from xhand_mjx.learn import checkpoint
from xhand_mjx.learn.train import TrainConfig, check_resume, run_identity

STATE = {"a": np.arange(50_000, dtype=np.float32), "b": np.ones((200, 200), np.float32)}


def largest_file(path: Path) -> Path:
    return max((f for f in path.rglob("*") if f.is_file()), key=lambda f: f.stat().st_size)


def test_a_truncated_or_missing_file_is_refused_naming_it_and_the_older_checkpoint(tmp_path, monkeypatch):
    checkpoint.save(tmp_path, STATE, 5)
    path = checkpoint.save(tmp_path, STATE, 10)
    restored = checkpoint.restore(path, STATE)  # intact: restores
    np.testing.assert_array_equal(np.asarray(restored["a"]), STATE["a"])
    sizes = json.loads((tmp_path / "checkpoints" / "10.json").read_text())["files"]
    assert sizes and all(v > 0 for v in sizes.values())
    big = largest_file(path)
    with big.open("r+b") as f:
        f.truncate(big.stat().st_size // 2)

    def no_orbax(*args, **kwargs):
        raise AssertionError("orbax was asked to read a damaged checkpoint")

    monkeypatch.setattr(checkpoint.ocp, "StandardCheckpointer", no_orbax)
    with pytest.raises(checkpoint.CheckpointError) as e:
        checkpoint.restore(path, STATE)
    message = str(e.value)
    assert str(big.relative_to(path)) in message and "when saved" in message and "checkpoint 5" in message
    big.unlink()
    with pytest.raises(checkpoint.CheckpointError, match="is missing"):
        checkpoint.verify(path)
    checkpoint.verify(tmp_path / "checkpoints" / "5")  # the older one is intact


def test_a_checkpoint_without_recorded_sizes_is_not_checked(tmp_path):
    path = checkpoint.save(tmp_path, STATE, 3)
    marker = tmp_path / "checkpoints" / "3.json"
    marker.write_text(json.dumps({"portable": False}))  # as written before sizes were recorded
    largest_file(path).unlink()
    checkpoint.verify(path)  # nothing to compare with: passes (the restore would fail in orbax)


class Prepared:
    def __init__(self, name):
        self.name = name


@pytest.fixture
def run_folder(tmp_path):
    """A run folder of `xhand train --hands shadow --objects cube_5` with the CLI's defaults
    and one checkpoint, as fit writes them (the identity from run_identity)."""
    run = run_identity("joint", ["shadow"], ["cube_5"], train_env_config(1024), _cli_config(), 0)
    checkpoint.write_run(tmp_path, run)
    checkpoint.save(tmp_path, STATE, 100)
    return tmp_path, run


def _cli_config():
    """The TrainConfig that `xhand train` makes from its default options."""
    import dataclasses

    config = TrainConfig(envs=256, batch=256, updates=1, buffer=100_000, adapters=(), n_step=1)
    return dataclasses.replace(config, sac=dataclasses.replace(config.sac, bc_weight=0.0, reward_scale=1.0))


def test_check_resume_passes_the_same_run_and_refuses_another(run_folder, tmp_path_factory):
    folder, run = run_folder
    check_resume(folder, run)
    check_resume(tmp_path_factory.mktemp("fresh"), run)  # no checkpoint: a new run starts
    with pytest.raises(checkpoint.CheckpointError, match="seed"):
        check_resume(folder, run | {"seed": 1})


def test_train_refuses_a_damaged_checkpoint_or_another_run_before_the_env_build(
    run_folder,
    no_slow_work,  # noqa: F811
    monkeypatch,
):
    folder, _ = run_folder
    monkeypatch.setattr(cli.loaders, "prepared_objects", lambda objects: [Prepared(n) for n in objects.split(",")])
    assert "seed" in refused("train", "--out", folder, "--hands", "shadow", "--objects", "cube_5", "--seed", "3")
    big = largest_file(folder / "checkpoints" / "100")
    with big.open("r+b") as f:
        f.truncate(1)
    line = refused("train", "--out", folder, "--hands", "shadow", "--objects", "cube_5")
    assert "is damaged" in line and str(big.name) in line


def test_a_run_or_policy_of_another_format_version_is_refused_before_the_env_build(
    run_folder,
    no_slow_work,  # noqa: F811
    monkeypatch,
):
    folder, run = run_folder
    record = json.loads((folder / "run.json").read_text())
    (folder / "run.json").write_text(json.dumps(record | {"format": checkpoint.FORMAT + 1}))
    with pytest.raises(checkpoint.CheckpointError, match="checkpoint format"):
        check_resume(folder, run)
    monkeypatch.setattr(cli.loaders, "prepared_objects", lambda objects: [Prepared(n) for n in objects.split(",")])
    assert "checkpoint format" in refused("train", "--out", folder, "--hands", "shadow", "--objects", "cube_5")
    policy = folder / "policy"
    policy.mkdir()
    (policy / "policy.msgpack").write_bytes(b"")
    (policy / "policy.json").write_text(json.dumps({"format": checkpoint.POLICY_FORMAT + 1}))
    assert "policy format" in refused("evaluate", "--run", policy, "--hand", "shadow", "--objects", "cube_5")
