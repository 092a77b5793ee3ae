"""Shared fixtures: CPU JAX with a persistent compile cache, and the hands every test uses."""

import os
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# LLVM at -O0 and without its expensive passes, and XLA's older (elemental) fusion emitters in
# place of the new MLIR ones: the suite's time is mostly XLA compiling small CPU programs that
# then run a few steps, and these flags shorten it (the emitters alone: 20-40% off an MJX
# program's compile; experiments/results/test_suite_cpu.md); the numerics are XLA's own either
# way (no fast-math). Set XLA_FLAGS yourself to override.
os.environ.setdefault(
    "XLA_FLAGS",
    "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true --xla_cpu_use_fusion_emitters=false",
)
# A program that runs for many seconds once compiled (a long scan, a large batch) runs several
# times slower at -O0 than it saves in compile time: `jax.jit(f, compiler_options=OPTIMIZED)`
# compiles it with XLA's default LLVM optimization instead (its numerics are the same either way)
OPTIMIZED = {"xla_backend_optimization_level": 3, "xla_llvm_disable_expensive_passes": False}

import jax
import pytest

REPO = Path(__file__).resolve().parents[1]
# JAX_COMPILATION_CACHE_DIR, when set, picks another cache (a fresh folder measures a cold run)
CACHE = os.environ.get("JAX_COMPILATION_CACHE_DIR", str(REPO / ".cache" / "jax"))
os.environ["JAX_COMPILATION_CACHE_DIR"] = CACHE  # the `xhand` commands the tests run use it too
jax.config.update("jax_compilation_cache_dir", CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

from urdf_hand import write_urdf_hand

from xhand_mjx import hands
from xhand_mjx.hands.external import load_mjx_shadow

# The paper's Table 1: independent finger DoF, pinky -> thumb.
TABLE1 = {
    "shadow": (4, 3, 3, 3, 5),
    "schunk": (4, 4, 3, 4, 4),
    "mano": (4, 4, 4, 4, 4),
    "rutgers": (4, 4, 4, 4, 3),
    "allegro": (4, 4, 4, 4),
}


@pytest.fixture(scope="session")
def urdf_hand_files(tmp_path_factory):
    return write_urdf_hand(tmp_path_factory.mktemp("urdf_hand"))


@pytest.fixture(scope="session")
def all_hands(urdf_hand_files):
    """The five built-in hands, the mujoco-mjx Shadow hand and the test-written URDF hand."""
    out = {name: hands.build(name) for name in hands.builtin_names()}
    out["mjx_shadow"] = load_mjx_shadow()
    urdf, mapping = urdf_hand_files
    out["urdf_hand"] = hands.load_external(urdf, mapping)
    return out


HAND_NAMES = list(TABLE1) + ["mjx_shadow", "urdf_hand"]


@pytest.fixture(scope="session")
def small_env(all_hands):
    """The small env of test_env_lift and test_env_step (tests/small_env.py), one per worker:
    a file that follows the other on the same worker reuses its compiled init and step."""
    import small_env

    return small_env.make_env(all_hands["urdf_hand"])


# `make test` runs whole files on its two workers (--dist loadfile), so that a module's compiled
# fixtures are built once, not once per worker. The files go out in this order (xdist would sort
# them by their test count: pytest_configure turns that off), each worker holding two at a time:
# the train step's file (the longest, ~12 min cold) first, so that it never starts last while the
# other worker idles; test_env_lift before test_env_step, on the other worker while the first is
# busy, so that the second reuses the first's env programs (tests/small_env.py). A file missing
# here runs after these, in collection order.
SLOW_FIRST = (
    "test_learn_train.py",
    "test_env_lift.py",
    "test_learn_networks.py",
    "test_env_step.py",
    "test_learn_adapter.py",
    "test_env_scene.py",
    "test_env_core.py",
    "test_hands_sim.py",
    "test_cli.py",
    "test_learn_sac.py",
    "test_geometry_q1.py",
    "test_geometry_ibs.py",
    "test_objects_prepare.py",
    "test_objects_physics_hulls.py",
)


def pytest_configure(config):
    if hasattr(config.option, "loadscopereorder"):  # pytest-xdist's --loadscope-reorder (on by default)
        config.option.loadscopereorder = False


# XHAND_TEST_COMPILE_LOG=FILE: every program a test compiles (or loads from the cache) in 2 s or more,
# fixtures' set-up included, appended to FILE as "test id<TAB>what": where the suite's time goes
COMPILE_LOG = os.environ.get("XHAND_TEST_COMPILE_LOG")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if not COMPILE_LOG:
        yield
        return
    from xhand_mjx import compile_cache

    lines = []
    with compile_cache.reporting(say=lines.append, min_seconds=2.0):
        yield
    with open(COMPILE_LOG, "a") as log:
        log.writelines(f"{item.nodeid}\t{line}\n" for line in lines)


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(SLOW_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(SLOW_FIRST)))  # stable: a file's order stays
