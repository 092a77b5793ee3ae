"""experiments/ keeps its layout (experiments/README.md): its four rooms, every script compiles and
imports as it would when run (`python experiments/<room>/<script>.py`, its own folder first on
sys.path, its own line adding experiments/ for common.py), the lent-GPU shell scripts name files
that exist, and no doc names a script path that is gone. Cheap: the imports of jax and the
package happen once, in this process; nothing is run or compiled."""

import importlib.util
import py_compile
import re
import sys

import pytest
from conftest import REPO

EXPERIMENTS = REPO / "experiments"
ROOMS = ("bench", "probes", "prep", "gpu")
SCRIPTS = sorted(p for p in EXPERIMENTS.rglob("*.py") if "results" not in p.relative_to(EXPERIMENTS).parts)
# a path of a script under experiments/ as the docs, comments and shell scripts name it
SCRIPT_PATH = re.compile(r"experiments/[\w/.-]*?\.(?:py|sh)\b")


def test_the_rooms_hold_every_script():
    assert all((EXPERIMENTS / room).is_dir() for room in ROOMS)
    assert (EXPERIMENTS / "results" / "INDEX.md").is_file() and (EXPERIMENTS / "README.md").is_file()
    strays = [
        p.relative_to(EXPERIMENTS).as_posix()
        for p in EXPERIMENTS.rglob("*")
        if p.suffix in (".py", ".sh") and p.parent.relative_to(EXPERIMENTS).as_posix() not in ROOMS
    ]
    assert strays == ["common.py"], f"scripts outside a room: {strays}"


@pytest.mark.parametrize("path", SCRIPTS, ids=lambda p: p.relative_to(EXPERIMENTS).as_posix())
def test_script_compiles_and_imports(path, monkeypatch, tmp_path):
    py_compile.compile(str(path), cfile=str(tmp_path / "script.pyc"), doraise=True)
    # as `python path` would: the script's folder first on sys.path (the script adds experiments/
    # itself), and common.py not yet imported, so that a script that cannot reach it fails here
    monkeypatch.setattr(sys, "path", [str(path.parent), *sys.path])
    monkeypatch.delitem(sys.modules, "common", raising=False)
    monkeypatch.setattr(sys, "argv", [str(path)])
    monkeypatch.setattr(sys, "dont_write_bytecode", True)  # no __pycache__ in the rooms
    name = f"experiments_{path.parent.name}_{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, name, module)  # dataclasses and pickling look the module up
    spec.loader.exec_module(module)  # __name__ is not "__main__": main() does not run
    assert module.__doc__, f"{path.name} has no docstring saying what it does and how to run it"


def test_gpu_scripts_name_files_that_exist():
    for script in sorted((EXPERIMENTS / "gpu").glob("*.sh")):
        text = script.read_text()
        sourced = re.findall(r"^\s*(?:source|\.)\s+(\S+)", text, re.MULTILINE)
        for name in sourced:
            assert (REPO / name).is_file(), f"{script.name} sources {name}, which is not there"
        if script.name != "setup.sh" and "pack_jax_cache" in text:
            assert "experiments/gpu/setup.sh" in sourced, f"{script.name} calls setup.sh's pack_jax_cache unsourced"


def test_the_results_index_lists_every_results_file():
    results = EXPERIMENTS / "results"
    index = (results / "INDEX.md").read_text()
    unlisted = [
        p.relative_to(results).as_posix()
        for p in sorted(results.rglob("*"))
        if p.is_file() and p.name != "INDEX.md"
        if f"`{p.name}`" not in index or (p.parent != results and f"`{p.parent.name}/`" not in index)
    ]
    assert not unlisted, f"results files missing from experiments/results/INDEX.md: {unlisted}"


def test_named_script_paths_exist():
    """Every experiments/<...>.py or .sh named outside experiments/results/ (whose files record the
    commands as they were run: experiments/results/INDEX.md maps the old paths) is there."""
    texts = [REPO / "README.md", REPO / "Makefile", *(REPO / "docs").glob("*.md"), *EXPERIMENTS.glob("*.md")]
    texts += [*(REPO / "src").rglob("*.py"), *(REPO / "tests").glob("*.py"), *(REPO / ".ci").glob("*")]
    texts += [p for room in ROOMS for p in (EXPERIMENTS / room).glob("*") if p.suffix in (".py", ".sh")]
    missing = {
        f"{t.relative_to(REPO)}: {m}"
        for t in texts
        if t.is_file()
        for m in SCRIPT_PATH.findall(t.read_text(errors="replace"))
        if not (REPO / m).is_file()
    }
    assert not missing, sorted(missing)
