"""The persistent compilation cache: stored, loaded by the next process, moved or turned off by
the environment. Every JAX run here is a subprocess, so the suite's own JAX config stays as
conftest set it."""

import json
import os
import subprocess
import sys

import pytest

from xhand_mjx import compile_cache

CACHE_VARIABLES = (
    "XHAND_JAX_CACHE",
    "XHAND_CACHE",
    "JAX_COMPILATION_CACHE_DIR",
    "JAX_ENABLE_COMPILATION_CACHE",
    "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
)

# enable() before or after jax is imported (two ways of setting JAX's config), then one
# program compiled under reporting(); prints what JAX's config became and what was said.
PROGRAM = """
import json, sys
from xhand_mjx import compile_cache
if sys.argv[1] == "jax-first":
    import jax
compile_cache.enable(min_compile_seconds=0)
import jax
import jax.numpy as jnp

def sine_square(x):
    return jnp.sin(x) @ x

said = []
with compile_cache.reporting(say=said.append, min_seconds=0):
    jax.jit(sine_square)(jnp.ones((8, 8))).block_until_ready()
print(json.dumps({"enabled": jax.config.jax_enable_compilation_cache,
                  "folder": jax.config.jax_compilation_cache_dir, "said": said}))
"""


def run_program(order: str, **variables) -> dict:
    """PROGRAM in a fresh process whose cache variables are only `variables`."""
    env = {k: v for k, v in os.environ.items() if k not in CACHE_VARIABLES} | variables
    done = subprocess.run(
        [sys.executable, "-c", PROGRAM, order], env=env, capture_output=True, text=True, timeout=120, check=False
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def entries(folder) -> set:
    return {p.name for p in folder.iterdir()} if folder.exists() else set()


@pytest.mark.parametrize("order", ["jax-first", "cache-first"])
def test_second_process_loads_what_the_first_compiled(tmp_path, order):
    folder = tmp_path / "jax"
    first = run_program(order, XHAND_JAX_CACHE=str(folder))
    assert first["enabled"] and first["folder"] == str(folder)
    stored = entries(folder)
    assert any(name.startswith("jit_sine_square") for name in stored), stored
    assert any(line.startswith("compiled jit(sine_square) in ") for line in first["said"]), first["said"]
    second = run_program(order, XHAND_JAX_CACHE=str(folder))
    assert entries(folder) == stored  # the same keys: nothing new written
    assert any(line.startswith("jit(sine_square) from the compilation cache in ") for line in second["said"]), second[
        "said"
    ]


def test_off_turns_the_cache_off_even_where_jax_has_a_folder(tmp_path):
    jax_folder = tmp_path / "jax_own"
    for order in ("jax-first", "cache-first"):
        out = run_program(order, XHAND_JAX_CACHE="off", JAX_COMPILATION_CACHE_DIR=str(jax_folder))
        assert not out["enabled"]
        assert entries(jax_folder) == set()
        assert not any("from the compilation cache" in line for line in out["said"])


def test_jax_variable_is_used_when_xhand_names_no_folder(tmp_path):
    jax_folder = tmp_path / "jax_own"
    out = run_program("cache-first", XHAND_CACHE=str(tmp_path / "xhand"), JAX_COMPILATION_CACHE_DIR=str(jax_folder))
    assert out["enabled"] and out["folder"] == str(jax_folder)
    assert entries(jax_folder) and not (tmp_path / "xhand").exists()


def test_cache_folder_follows_the_environment(tmp_path, monkeypatch):
    for name in CACHE_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("XHAND_CACHE", str(tmp_path / "xhand"))
    assert compile_cache.cache_folder() == tmp_path / "xhand" / "jax"  # beside the prepared objects
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jax_own"))
    assert compile_cache.cache_folder() == tmp_path / "jax_own"
    monkeypatch.setenv("XHAND_JAX_CACHE", str(tmp_path / "mine"))
    assert compile_cache.cache_folder() == tmp_path / "mine"
    for word in ("off", "OFF", "0", "none", ""):
        monkeypatch.setenv("XHAND_JAX_CACHE", word)
        assert compile_cache.cache_folder() is None, word
