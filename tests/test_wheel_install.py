"""A wheel of the repo (`pip install .`, not only `pip install -e .`) carries the built-in hands and
objects: the wheel is built offline, installed into a temporary folder and used from there, in a
Python that cannot see the repo's copy of the package (no site, so no editable-install path)."""

import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest
from conftest import REPO, TABLE1

PACKAGE = REPO / "src" / "xhand_mjx"

# Runs in the installed copy; prints what the parent test checks.
PROBE = """
import inspect, json, sys
from pathlib import Path

import xhand_mjx
from xhand_mjx import hands
from xhand_mjx.hands.external import MAPPING_DIR
from xhand_mjx.objects.meshio import load_mesh
from xhand_mjx.objects.prepare import BUILTIN_DIR, builtin_manifest

shadow = hands.load("shadow")
hands_dir = inspect.signature(hands.build_all).parameters["out_dir"].default  # `xhand hands build`'s
entries = builtin_manifest()
first = BUILTIN_DIR / entries[0]["file"]
mesh = load_mesh(first, units="m")
print(json.dumps({
    "package": str(Path(xhand_mjx.__file__).resolve().parent),
    "sys_path": sys.path,
    "names": list(hands.builtin_names()),
    "shadow_dof": list(shadow.finger_dof),
    "hands_dir": str(hands_dir.resolve()),
    "hand_files": sorted(p.name for p in hands_dir.glob("*")),
    "shadow_xml_is_built": (hands_dir / "shadow.xml").read_text() == shadow.xml,
    "objects_dir": str(BUILTIN_DIR.resolve()),
    "objects": len(entries),
    "first_mesh": str(first.resolve()),
    "first_mesh_faces": len(mesh.faces),
    "mapping": (MAPPING_DIR / "mjx_shadow.toml").is_file(),
}))
"""


def copy_sources(dst: Path) -> Path:
    """The files a wheel is built from, plus tests/ and experiments/ (which it must leave out).
    setuptools writes build/ and *.egg-info into the tree it builds, so it builds a copy."""
    dst.mkdir()
    for entry in REPO.iterdir():
        if entry.is_file():
            shutil.copy2(entry, dst / entry.name)
    for name in ("src", "tests", "experiments"):
        shutil.copytree(REPO / name, dst / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"))
    return dst


def pip(*args, cwd):
    cmd = [sys.executable, "-m", "pip", "--disable-pip-version-check", "--no-input", *map(str, args)]
    result = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=300, check=False)
    assert result.returncode == 0, f"{' '.join(cmd)}\n{result.stdout}\n{result.stderr}"


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    # the build backend, used without isolation (no network); setuptools >= 70.1 writes wheels itself
    assert importlib.util.find_spec("setuptools"), "setuptools missing: pip install -e '.[dev]'"
    tmp = tmp_path_factory.mktemp("wheel")
    src = copy_sources(tmp / "repo")
    pip("wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q", "-w", tmp / "dist", src, cwd=tmp)
    (built,) = (tmp / "dist").glob("xhand_mjx-*.whl")
    return built


@pytest.fixture(scope="module")
def probe(wheel, tmp_path_factory):
    """PROBE's answers, run against the wheel installed with `pip install --target`."""
    tmp = tmp_path_factory.mktemp("installed")
    site = tmp / "site"
    pip("install", "--no-deps", "--no-index", "-q", "--target", site, wheel, cwd=tmp)
    result = subprocess.run(
        [sys.executable, "-S", "-c", PROBE],
        cwd=tmp,
        env=installed_env(site),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    return site.resolve(), json.loads(result.stdout.strip().splitlines()[-1])


def installed_env(site: Path) -> dict:
    """The environment of a Python that sees the installed copy first, then the venv's
    dependencies only (run it with -S: no site module, so no .pth file of the editable install)."""
    deps = dict.fromkeys(sysconfig.get_paths()[k] for k in ("purelib", "platlib"))
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = os.pathsep.join([str(site), *deps])
    return env


def test_wheel_holds_the_package_and_all_its_data_only(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert "xhand_mjx" in tops and all(t == "xhand_mjx" or t.endswith(".dist-info") for t in tops), tops
    assert not [n for n in names if n.startswith(("tests/", "experiments/", "xhand_mjx/tests/"))]
    # every file of the package that is not Python (hand specs, mappings, built-in hands, objects)
    data = {
        p.relative_to(PACKAGE.parent).as_posix()
        for p in PACKAGE.rglob("*")
        if p.is_file() and p.suffix not in (".py", ".pyc") and "__pycache__" not in p.parts
    }
    missing = sorted(data - set(names))
    assert not missing, f"{len(missing)} package files not in the wheel (pyproject package-data): {missing[:5]}"
    assert "xhand_mjx/data/objects/manifest.json" in names and "xhand_mjx/data/hands_mjcf/shadow.xml" in names
    assert sum(n.startswith("xhand_mjx/data/objects/test/") for n in names) > 10  # nested folders too


def test_installed_package_is_the_wheel_not_the_repo(probe):
    site, got = probe
    assert Path(got["package"]) == site / "xhand_mjx", got["package"]
    assert not any(Path(p).resolve() == REPO / "src" for p in got["sys_path"] if p), got["sys_path"]


def test_builtin_hands_list_and_load_from_the_wheel(probe):
    site, got = probe
    assert set(got["names"]) == set(TABLE1)
    assert tuple(got["shadow_dof"]) == TABLE1["shadow"]
    assert Path(got["hands_dir"]).is_relative_to(site / "xhand_mjx")
    assert set(got["hand_files"]) == {f"{n}{ext}" for n in TABLE1 for ext in (".xml", ".json")}
    assert got["shadow_xml_is_built"]
    assert got["mapping"], "hand_specs/external/mjx_shadow.toml missing from the installed package"


def test_builtin_objects_load_from_the_wheel(probe):
    site, got = probe
    assert Path(got["objects_dir"]).is_relative_to(site / "xhand_mjx")
    assert got["objects"] >= 100
    first = Path(got["first_mesh"])
    assert first.is_relative_to(site / "xhand_mjx") and first.is_file()
    assert got["first_mesh_faces"] > 0


def installed_xhand(site: Path, cwd: Path, *args) -> str:
    """The `xhand` of the wheel, run as `python -S -m xhand_mjx.cli` from the installed copy, with
    its objects prepared into a fresh cache under `cwd`; its stdout (fails on a non-zero exit)."""
    env = installed_env(site) | {"XHAND_CACHE": str(cwd / "cache")}
    env["JAX_COMPILATION_CACHE_DIR"] = os.environ["JAX_COMPILATION_CACHE_DIR"]  # the suite's (conftest)
    cmd = [sys.executable, "-S", "-m", "xhand_mjx.cli", *map(str, args)]
    result = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert result.returncode == 0, f"{' '.join(cmd)}\n{result.stdout}\n{result.stderr}"
    return result.stdout


def test_the_installed_command_lists_the_hands(probe, tmp_path):
    site, _ = probe
    assert (site / "bin" / "xhand").is_file()  # the console script is installed too
    listed = installed_xhand(site, tmp_path, "hands", "list")
    assert all(name in listed for name in TABLE1), listed


# slow: its env programs compile for about a minute and the episode runs for another on a CI core
@pytest.mark.slow
def test_the_installed_command_evaluates_an_episode(probe, tmp_path):
    """One expert episode (Shadow, N 64; box_7x7x3 from grid pose 0: Shadow's expert lifts that box
    from every grid pose under the CLI's physics, where Allegro's lifts cube_5 from 7 of 24 and a
    lone env's episode differs from the batch's), the objects prepared from the wheel's data, as a
    user's first evaluation would."""
    site, _ = probe
    out = tmp_path / "eval"
    args = ("--hand", "shadow", "--objects", "box_7x7x3", "--poses", "0", "--points", 64, "--out", out)
    table = installed_xhand(site, tmp_path, "evaluate", "--expert", *args)
    (written,) = out.glob("eval_shadow_*.md")
    row = next(line for line in written.read_text().splitlines() if line.startswith("| box_7x7x3 |"))
    assert row in table and "100.0%" in row, row  # the expert's grasp (1 of 1), as in the repo
    assert any((tmp_path / "cache").rglob("*")), "the objects were prepared in XHAND_CACHE"
