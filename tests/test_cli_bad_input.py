"""Bad input to the `xhand` commands costs seconds: every bad option or file field is one line
naming it and exit code 2, before any object preparation or env build (issue 26).

The commands run in this process (typer's runner), with the slow entry points replaced by ones
that fail the test, so that "before any slow work" is checked, not timed."""

import json

import pytest
from test_cli import xhand
from typer.testing import CliRunner

from xhand_mjx import cli
from xhand_mjx.env import core
from xhand_mjx.hands.external import MAPPING_DIR, mjx_shadow_hand_path
from xhand_mjx.objects import prepare


class SlowWorkStarted(AssertionError):
    pass


@pytest.fixture
def no_slow_work(monkeypatch):
    """Object preparation and env builds raise: a bad input must be refused before them."""

    def started(*args, **kwargs):
        raise SlowWorkStarted("slow work started before the bad input was refused")

    for name in ("prepare_builtin", "prepare_folder", "prepare_mesh"):
        monkeypatch.setattr(prepare, name, started)
    monkeypatch.setattr(core, "GraspEnv", started)


def refused(*args) -> str:
    """Runs `xhand ARGS` in this process; asserts exit code 2 with one error line (warnings
    aside), no traceback; returns that line."""
    result = CliRunner().invoke(cli.app, [str(a) for a in args])
    assert not isinstance(result.exception, SlowWorkStarted), (args, result.exception)
    assert result.exit_code == 2, (args, result.exit_code, result.output, result.exception)
    lines = [line for line in result.stderr.splitlines() if line.strip() and not line.startswith("warning: ")]
    assert len(lines) == 1 and lines[0].startswith("error: "), (args, result.stderr)
    return lines[0]


@pytest.fixture
def a_file(tmp_path):
    path = tmp_path / "a_file"
    path.write_text("not a folder")
    return path


@pytest.mark.parametrize(
    "args, named",
    [
        (("--points", 0), "--points must be >= 1, got 0"),
        (("--points", -5), "--points must be >= 1, got -5"),
        (("--buffer", 0), "--buffer must be >= 1"),
        (("--buffer", 8, "--envs", 16), "--buffer must be >= --envs"),
        (("--save-every", 0), "--save-every must be >= 1"),
        (("--envs", 0), "--envs must be >= 1"),
        (("--warmup", -1), "--warmup must be >= 0"),
        (("--n-step", 0), "--n-step must be >= 1"),
        (("--length-scale", 0), "--length-scale must be > 0"),
        (("--devices", -1), "--devices must be >= 0"),
        (("--devices", 99), "--devices 99: only"),
        (("--set", "train.shards=3"), "must be multiples of the 3 shards"),
    ],
)
def test_train_refuses_bad_numbers_naming_the_option(tmp_path, no_slow_work, args, named):
    out = tmp_path / "run"
    assert named in refused("train", "--out", out, "--hands", "shadow", *args)
    assert not out.exists()


def test_output_folders_under_a_regular_file_are_refused_before_the_work(a_file, no_slow_work):
    under = a_file / "sub"
    assert "--out" in refused("train", "--out", under, "--hands", "shadow") and str(under) in refused(
        "train", "--out", under, "--hands", "shadow"
    )
    assert "--out" in refused("evaluate", "--expert", "--hand", "shadow", "--out", under)
    assert "--out" in refused("train", "--out", a_file, "--hands", "shadow")  # the file itself
    assert "--out" in refused("hands", "build", "--out", under)
    assert "--out" in refused("objects", "generate", "--out", under)


def test_evaluate_refuses_bad_numbers_and_makes_its_folder_first(tmp_path, no_slow_work):
    assert "--points must be >= 1" in refused("evaluate", "--expert", "--hand", "shadow", "--points", 0)
    assert "--batch must be >= 0" in refused("evaluate", "--expert", "--hand", "shadow", "--batch", -1)
    # a good command makes the table's folder before the (here: refused) slow work
    out = tmp_path / "deep" / "expert"
    result = CliRunner().invoke(
        cli.app, ["evaluate", "--expert", "--hand", "shadow", "--objects", "mug", "--out", str(out)]
    )
    assert isinstance(result.exception, SlowWorkStarted) and out.is_dir()


@pytest.mark.parametrize(
    "args, named",
    [
        (("--sdf-resolution", 0), "--sdf-resolution must be >= 2, got 0"),
        (("--max-hulls", 0), "--max-hulls must be >= 1, got 0"),
        (("--max-vertices", 0), "--max-vertices must be >= 4, got 0"),
        (("--units", "furlong"), "--units must be auto, m, cm, mm, got 'furlong'"),
    ],
)
def test_objects_prepare_refuses_bad_settings_naming_the_option(tmp_path, no_slow_work, args, named):
    assert named in refused("objects", "prepare", tmp_path, *args)
    assert named in refused("objects", "prepare", *args)  # the built-in set


def test_objects_show_refuses_a_bad_out_before_preparing(tmp_path, a_file, no_slow_work):
    line = refused("objects", "show", "mug", "--out", tmp_path / "mug.xyz")
    assert "--out" in line and "unknown image extension '.xyz'" in line
    assert "--out's folder" in refused("objects", "show", "mug", "--out", a_file / "mug.png")
    assert "--sdf-resolution must be >= 2" in refused(
        "objects", "show", "mug", "--out", tmp_path / "m.png", "--sdf-resolution", 1
    )


def test_image_commands_refuse_a_bad_out(tmp_path, a_file, no_slow_work):
    assert "unknown image extension" in refused("hands", "render", "shadow", "--out", tmp_path / "x.xyz")
    assert "--out's folder" in refused("hands", "render", "shadow", "--out", a_file / "x.png")
    assert "--size must be >= 1" in refused("hands", "render", "shadow", "--out", tmp_path / "x.png", "--size", 0)
    assert "unknown image extension" in refused("env", "show", "--out", tmp_path / "env")


def write_policy_json(run, **fields):
    """A run folder whose policy.json has the minimum load_policy reads, with `fields` changed
    (the weights file is empty: these fields are refused before it is read)."""
    run.mkdir(exist_ok=True)
    (run / "policy.msgpack").write_bytes(b"")
    head = {"format": 1, "net": {}, "adapter": {}, "points": 64, "env_steps": 0, "learned_adapters": []}
    (run / "policy.json").write_text(json.dumps(head | fields))


@pytest.mark.parametrize(
    "fields, named",
    [
        ({"points": -5}, "points must be a whole number >= 1, got -5"),
        ({"points": "many"}, "points must be a whole number >= 1, got 'many'"),
        ({"env_steps": 1.5}, "env_steps must be a whole number >= 0"),
        ({"learned_adapters": "shadow"}, "learned_adapters must be a list of hand names"),
        ({"net": {"width": "wide"}}, "NetConfig.width = 'wide' has the wrong type"),
        ({"net": {"point_mlp": [16, "x"]}}, "NetConfig.point_mlp"),
        ({"adapter": {"lr": "fast"}}, "AdapterConfig.lr = 'fast'"),
        ({"physics": {"substeps": "nine"}}, "physics: PhysicsConfig.substeps = 'nine'"),
    ],
)
def test_policy_json_fields_of_the_wrong_type_or_range_are_named(tmp_path, no_slow_work, fields, named):
    run = tmp_path / "run"
    write_policy_json(run, **fields)
    line = refused("evaluate", "--run", run, "--hand", "shadow")
    assert named in line and "policy.json" in line
    assert named in refused("transfer", "--run", run, "--hand", "rutgers", "--out", tmp_path / "t")


MAPPING_TEXT = (MAPPING_DIR / "mjx_shadow.toml").read_text()


@pytest.mark.parametrize(
    "old, new, named",
    [
        ("ratio = 0.8", 'ratio = "fast"', "couplings[0].ratio: expected a number, got 'fast'"),
        ("normal = [0.0, -1.0, 0.0]", "normal = [0, 0, 0]", "palm_normal [0.0, 0.0, 0.0] has no direction"),
        ("normal = [0.0, -1.0, 0.0]", 'normal = "010"', "palm.normal: expected 3 numbers, got '010'"),
        ("centre = [0.0, -0.012, 0.05]", 'centre = [0.0, "a", 0.05]', "palm.centre: expected 3 numbers"),
    ],
)
def test_mappings_with_a_wrong_value_are_one_line_naming_the_key(tmp_path, old, new, named):
    assert old in MAPPING_TEXT
    mapping = tmp_path / "mapping.toml"
    mapping.write_text(MAPPING_TEXT.replace(old, new, 1))
    assert named in refused("hands", "show", mjx_shadow_hand_path(), "--mapping", mapping)


def test_the_installed_command_refuses_bad_input_in_seconds(tmp_path):
    """The real `xhand` process, as a user runs it: the bad option is named and nothing is made."""
    out = tmp_path / "run"
    r = xhand("train", "--out", out, "--save-every", 0, check=False)
    assert r.returncode == 2 and "--save-every must be >= 1" in r.stderr and "Traceback" not in r.stderr
    assert not out.exists()


def test_objects_prepare_of_only_bad_files_exits_2_after_listing_them(tmp_path):
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "broken.obj").write_bytes(b"")
    (bad / "notes.stl").write_text("not a mesh")
    result = CliRunner().invoke(cli.app, ["objects", "prepare", str(bad)])
    assert result.exit_code == 2, result.output
    assert "skipped" in result.stdout and "broken.obj: empty file" in result.stdout
    assert result.stderr.startswith("error: nothing prepared") and "reasons above" in result.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    line = refused("objects", "prepare", empty)
    assert "nothing prepared" in line and "holds no usable mesh file (none of .obj" in line


def test_an_unexpected_exception_exits_3_with_its_traceback(monkeypatch, capsys):
    def bug():
        raise RuntimeError("a bug")

    monkeypatch.setattr(cli, "app", bug)
    monkeypatch.setattr(cli.compile_cache, "enable", lambda: None)
    with pytest.raises(SystemExit) as info:
        cli.main()
    assert info.value.code == cli.EXIT_INTERNAL == 3
    err = capsys.readouterr().err
    assert "Traceback" in err and "RuntimeError: a bug" in err and "internal error" in err


def test_no_failed_to_import_warp_lines():
    """mujoco-mjx prints "Failed to import warp" at import where warp-lang is absent; the package
    imports it quietly (xhand_mjx.mjx_import), so no command prints those lines."""
    import subprocess
    import sys

    code = "import xhand_mjx.env.core, xhand_mjx.learn.train, xhand_mjx.env.scene; print('imported')"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, check=False)
    assert r.returncode == 0 and "imported" in r.stdout, r.stderr
    assert "Failed to import" not in r.stdout + r.stderr


def test_objects_may_be_a_folder_of_meshes(tmp_path, monkeypatch):
    """--objects DIR: a folder of meshes by objects prepare's rules; a missing folder or one
    without a usable mesh is refused before any env build."""
    import trimesh

    monkeypatch.setattr(core, "GraspEnv", lambda *a, **k: (_ for _ in ()).throw(SlowWorkStarted("env build")))
    assert "no such folder" in refused(
        "evaluate", "--expert", "--hand", "shadow", "--objects", tmp_path / "nope", "--out", tmp_path / "t"
    )
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "notes.obj").write_text("not a mesh")
    assert "no usable mesh" in refused(
        "evaluate", "--expert", "--hand", "shadow", "--objects", empty, "--out", tmp_path / "t"
    )
    meshes = tmp_path / "meshes"
    (meshes / "crate").mkdir(parents=True)
    trimesh.creation.box(extents=(0.05, 0.04, 0.03)).export(meshes / "crate" / "mesh.obj")
    trimesh.creation.box(extents=(0.01, 0.01, 0.01)).export(meshes / "crate" / "collision_0.stl")  # a part: left out
    monkeypatch.setenv("XHAND_CACHE", str(tmp_path / "cache"))
    assert [o.name for o in cli.loaders.prepared_objects(str(meshes))] == ["crate"]
    assert cli.loaders.objects_tag(str(meshes)) == "meshes" and cli.loaders.objects_tag("test") == "test"


def test_a_hand_file_without_sidecar_or_mapping_and_a_latitude_out_of_range_are_named(tmp_path, no_slow_work):
    xml = tmp_path / "my_hand.xml"
    xml.write_text("<mujoco/>")
    line = refused("hands", "show", xml)
    assert "no sidecar my_hand.json" in line and "--mapping" in line
    assert "no such file" in refused("hands", "show", tmp_path / "absent.urdf")
    assert "--latitude must be 0..90" in refused("env", "show", "--latitude", "500", "--out", tmp_path / "e.png")


# The three below ran each command in its own `xhand` process (test_cli.py, 16 processes, about
# 100 s of the suite on 2 cores); here in this process, each refusal is the same message, exit
# code 2 and no traceback, and now checked to come before any slow work. The real process's
# refusal: test_the_installed_command_refuses_bad_input_in_seconds above.


@pytest.mark.usefixtures("no_slow_work")
def test_train_refuses_bad_input_before_any_slow_work(tmp_path):
    out = tmp_path / "run"
    for args, message in [
        (("--hands", "nope"), "unknown hand 'nope'"),
        (("--hands", "shadow,shadow"), "distinct hand names"),
        (("--objects", "mug,no_such_thing"), "unknown objects ['no_such_thing']"),
        (("--hands", "shadow", "--learned-adapters", "allegro"), "not in --hands"),
        (("--steps", "0"), "must be >= 1"),
    ]:
        assert message in refused("train", "--out", out, *args), args
    assert not out.exists()


@pytest.mark.usefixtures("no_slow_work")
def test_evaluate_refuses_bad_input_before_any_slow_work(tmp_path):
    run = tmp_path / "run"
    assert "holds no trained policy" in refused("evaluate", "--run", run, "--hand", "shadow")
    run.mkdir()
    (run / "policy.msgpack").write_bytes(b"")
    (run / "policy.json").write_text("{not json")
    assert "cannot read" in refused("evaluate", "--run", run, "--hand", "shadow")
    (run / "policy.json").write_text(json.dumps({"format": 1, "net": {"no_such_knob": 3}}))
    assert "lacks what this code reads" in refused("evaluate", "--run", run, "--hand", "shadow")
    assert "--adapter must be" in refused("evaluate", "--run", run, "--hand", "shadow", "--adapter", "fancy")
    assert "give --run" in refused("evaluate", "--hand", "shadow")
    assert "no shipped policy 'nope'; shipped: shadow" in refused("evaluate", "--shipped", "nope", "--hand", "shadow")
    for other in (("--run", run), ("--expert",)):
        assert "without --run and --expert" in refused("evaluate", "--shipped", "shadow", *other, "--hand", "shadow")
    assert "give --run" in refused("export")
    assert "without --run" in refused("export", "--shipped", "shadow", "--run", run)
    assert "no shipped policy 'nope'" in refused("export", "--shipped", "nope")
    line = refused("transfer", "--run", tmp_path / "none", "--hand", "rutgers", "--out", tmp_path / "t")
    assert "holds no trained policy" in line


@pytest.mark.usefixtures("no_slow_work")
def test_evaluate_poses_and_film_refuse_bad_input_before_any_slow_work(tmp_path):
    base = ("evaluate", "--expert", "--hand", "shadow", "--out", tmp_path / "t")
    for args, message in [
        (("--poses", "24"), "--poses must be all or comma-separated indices 0..23"),
        (("--poses", "x"), "--poses must be"),
        (("--film-every", "0"), "--film-every must be >= 1"),
        (("--film", tmp_path / "a.mp4"), "unknown image extension"),
    ]:
        assert message in refused(*base, *args), args


def test_a_film_of_more_envs_than_one_batch_is_refused_before_the_env_build(tmp_path, monkeypatch):
    """(It needs the objects prepared, so only the env build is held off.)"""

    def started(*args, **kwargs):
        raise SlowWorkStarted("the env build started before the bad input was refused")

    monkeypatch.setattr(core, "GraspEnv", started)
    base = ("evaluate", "--expert", "--hand", "shadow", "--out", tmp_path / "t")
    assert "in one batch" in refused(*base, "--objects", "box_7x7x3", "--film", tmp_path / "a.gif")
    assert not (tmp_path / "a.gif").exists()
