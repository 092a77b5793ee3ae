"""The "--set a.b.c=value" override syntax (xhand_mjx.overrides) under the root config
(xhand_mjx.config.RunConfig): values read as the field's type, nested dataclasses replaced, wrong
keys and values refused naming them; and the CLI refuses a bad --set before any slow work."""

import dataclasses

import pytest
from test_cli_bad_input import no_slow_work, refused  # noqa: F401 (a fixture)

from xhand_mjx import overrides
from xhand_mjx.config import RunConfig
from xhand_mjx.env.state import EnvConfig
from xhand_mjx.learn.train import TrainConfig


def roots():
    return RunConfig()


def test_values_are_read_as_the_fields_types_and_nested_fields_replaced():
    out = overrides.apply_all(
        roots(),
        [
            "train.sac.bc_weight=0.2",
            "train.net.point_mlp=64,128",
            "train.net.critic_layer_norm=yes",
            "train.envs=512",
            "train.sac.bc_balanced=none",
            "train.adapters=rutgers,allegro",
            "env.physics.impratio=10",
            "train.net.point_sharing=all",
        ],
    )
    t, e = out.train, out.env
    assert t.sac.bc_weight == 0.2 and isinstance(t.sac.bc_weight, float)
    assert t.net.point_mlp == (64, 128) and all(type(x) is int for x in t.net.point_mlp)
    assert t.net.critic_layer_norm is True and t.envs == 512 and t.sac.bc_balanced is None
    assert t.adapters == ("rutgers", "allegro") and t.net.point_sharing == "all"
    assert e.physics.impratio == 10.0
    # everything else is the default's, and the inputs are untouched
    assert dataclasses.replace(t.sac, bc_weight=0.0, bc_balanced=TrainConfig().sac.bc_balanced) == TrainConfig().sac
    assert roots().train == TrainConfig() and roots().env == EnvConfig()


def test_a_later_override_wins_and_changed_inverts_apply():
    out = overrides.apply_all(
        roots(),
        [
            "train.batch=64",
            "train.batch=128",
            "train.net.decoder=32,16",
            "train.sac.bc_balanced=none",
            "train.net.critic_layer_norm=true",
        ],
    )
    assert out.train.batch == 128
    diff = overrides.changed(out.train, TrainConfig())
    assert sorted(diff) == sorted(
        ["batch=128", "net.decoder=32,16", "net.critic_layer_norm=true", "sac.bc_balanced=none"]
    )
    # a dict of roots reads the same syntax (the experiments' single configs)
    again = overrides.apply_all({"train": TrainConfig()}, [f"train.{d}" for d in diff])
    assert again["train"] == out.train
    assert overrides.changed(TrainConfig(), TrainConfig()) == []


def test_the_root_config_sets_and_reports_both_parts_and_its_defaults_are_the_clis():
    run = RunConfig().set("env.physics.substeps=9", "train.batch=512", "train.sac.tau=0.01")
    assert run.env.physics.substeps == 9 and run.train.batch == 512 and run.train.sac.tau == 0.01
    assert run.changed() == ["train.batch=512", "train.sac.tau=0.01", "env.physics.substeps=9"]
    assert RunConfig().set(*run.changed()) == run and RunConfig().changed() == []
    # the defaults are the ones `xhand train` / `evaluate` start from (the env at N 1024)
    from xhand_mjx.cli.loaders import run_env_config

    assert RunConfig().env == run_env_config(1024)


@pytest.mark.parametrize(
    "item, named",
    [
        ("train.sac.bc_wieght=0.2", "bc_wieght"),  # a misspelt field: the fields there are listed
        ("train.envs=0.5", "train.envs"),  # an int field
        ("train.net.critic_layer_norm=maybe", "not a truth value"),
        ("model.envs=4", "unknown root"),
        ("train.sac=3", "group of settings"),
        ("train.envs", "key=value"),
        ("train", "key=value"),
        ("train.envs.x=1", "not a group"),
        ("train.envs=none", "cannot be none"),
        ("train.batch=x", "train.batch"),
    ],
)
def test_bad_overrides_are_refused_naming_the_key(item, named):
    with pytest.raises(overrides.OverrideError, match=named):
        overrides.apply(roots(), item)


def test_a_misspelt_field_lists_the_fields_there():
    with pytest.raises(overrides.OverrideError) as e:
        overrides.apply(roots(), "train.sac.bc_wieght=0.2")
    assert "bc_weight" in str(e.value) and "reward_scale" in str(e.value)


@pytest.mark.parametrize(
    "item, named",
    [
        ("train.sac.bc_wieght=0.2", "bc_wieght"),
        ("env.ibs.blocks=4", "env.physics"),  # only the physics is recorded in policy.json
        ("train.buffer=8", "train.buffer"),  # below train.envs (256 by default)
    ],
)
def test_the_cli_refuses_a_bad_set_before_slow_work(tmp_path, no_slow_work, item, named):  # noqa: F811
    out = tmp_path / "run"
    assert named in refused("train", "--out", out, "--hands", "shadow", "--set", item)
    assert not out.exists()
    assert "--set" in refused("evaluate", "--expert", "--hand", "shadow", "--out", out, "--set", "env.physics.x=1")
    # evaluate reads only env.*: a train setting there is refused, not ignored
    assert "env.*" in refused("evaluate", "--expert", "--hand", "shadow", "--out", out, "--set", "train.batch=4")


def test_train_hands_its_set_and_validate_every_to_the_run(tmp_path, monkeypatch):
    """The parsed settings reach train_joint (the env build and the training replaced by stubs
    that record what they were given, then stop the command)."""
    from typer.testing import CliRunner

    from xhand_mjx import cli
    from xhand_mjx.env import core
    from xhand_mjx.learn import train

    seen = {}

    class Stop(Exception):
        pass

    def env(hand, objects, config):
        seen["env"] = config
        return object()

    def joint(envs, config, folder, steps, warmup, seed, **fit_args):
        seen.update(train=config, fit=fit_args)
        raise Stop

    monkeypatch.setattr(core, "GraspEnv", env)
    named = type("Prepared", (), {"name": "cube_5"})
    monkeypatch.setattr(cli.loaders, "prepared_objects", lambda objects: [named()])  # no object preparation
    monkeypatch.setattr(train, "train_joint", joint)
    result = CliRunner().invoke(
        cli.app,
        [
            "train",
            "--out",
            str(tmp_path / "run"),
            "--hands",
            "shadow",
            "--objects",
            "cube_5",
            "--imitation",
            "0.3",
            "--validate-every",
            "50",
            "--set",
            "train.net.point_sharing=all",
            "--set",
            "train.sac.bc_weight=0.1",
            "--set",
            "env.physics.iterations=3",
        ],
    )
    assert isinstance(result.exception, Stop), result.output
    assert seen["train"].net.point_sharing == "all" and seen["train"].sac.bc_weight == 0.1  # --set after --imitation
    assert seen["env"].physics.iterations == 3 and seen["fit"]["validate_every"] == 50
    assert "train.net.point_sharing=all" in result.output and "env.physics.iterations=3" in result.output


def test_a_preset_fills_the_options_left_at_their_defaults_and_its_sets_come_first(tmp_path, monkeypatch):
    """--preset cpu-smoke: its options where the command line gives none (an option given wins),
    its --set items before the command line's (which win); every preset names real options."""
    import inspect

    from typer.testing import CliRunner

    from xhand_mjx import cli
    from xhand_mjx.env import core
    from xhand_mjx.learn import presets, train

    options = set(inspect.signature(cli.training.train_from_options).parameters)
    for name, p in presets.PRESETS.items():
        assert set(p.options) <= options, name
        overrides.apply_all(roots(), p.sets)  # its sets are valid overrides
    seen = {}

    class Stop(Exception):
        pass

    def joint(envs, config, folder, steps, warmup, seed, **fit_args):
        seen.update(train=config, steps=steps, warmup=warmup, fit=fit_args, hands=list(envs))
        raise Stop

    monkeypatch.setattr(core, "GraspEnv", lambda hand, objects, config: seen.setdefault("env", config))
    monkeypatch.setattr(train, "train_joint", joint)
    monkeypatch.setattr(
        cli.loaders, "prepared_objects", lambda objects: [type("P", (), {"name": n})() for n in objects.split(",")]
    )
    result = CliRunner().invoke(
        cli.app,
        [
            "train",
            "--preset",
            "cpu-smoke",
            "--out",
            str(tmp_path / "r"),
            "--envs",
            "2",
            "--set",
            "train.net.point_sharing=critic",
        ],
    )
    assert isinstance(result.exception, Stop), result.output
    smoke = presets.PRESETS["cpu-smoke"]
    assert seen["train"].envs == 2  # given on the command line: not the preset's 4
    assert seen["train"].batch == smoke.options["batch"] and seen["steps"] == smoke.options["steps"]
    assert seen["env"].ibs.n_points == smoke.options["points"] and seen["hands"] == ["shadow"]
    assert seen["train"].expert_buffer == 2000  # the preset's --set
    assert seen["train"].net.point_sharing == "critic"  # the command line's --set after the preset's
    assert seen["fit"]["validate_every"] == 0 and seen["fit"]["save_every"] == smoke.options["save_every"]
    assert "preset cpu-smoke" in result.output


def test_a_preset_keeps_typers_converted_values_not_clicks_raw_ones():
    """Some typer versions leave click's raw values in ctx.params (a str where the option is a
    Path): the parameters handed on are the converted ones given, with or without a preset."""
    from pathlib import Path

    from xhand_mjx import cli

    class RawContext:  # what such a typer hands the command: raw strings, sources by name
        def __init__(self):
            self.params = {"out": "runs/x", "envs": "4", "sets": []}

        def get_parameter_source(self, key):
            return type("Source", (), {"name": "DEFAULT"})()

    given = {"out": Path("runs/x"), "envs": 4, "batch": 16, "steps": 10, "points": 256, "sets": []}
    given |= {k: None for k in ("save_every", "warmup", "updates", "buffer", "hand_names", "objects", "n_step")}
    for name in (None, "cpu-smoke"):
        params = cli.training.with_preset(RawContext(), name, given)
        assert isinstance(params["out"], Path), name
    assert params["envs"] != "4" and given["out"] == Path("runs/x")  # the preset's value; `given` untouched
