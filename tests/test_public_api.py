"""The package's public API (xhand_mjx/__init__.py): each name is the library function it stands
for, and `import xhand_mjx` alone imports none of them (no JAX)."""

import subprocess
import sys

import pytest


def test_the_public_names_are_the_library_functions():
    import xhand_mjx
    from xhand_mjx import GraspEnv, RunConfig, config, evaluate, hands, load_hand, prepare_objects, train
    from xhand_mjx.env import core
    from xhand_mjx.env import evaluate as evaluation
    from xhand_mjx.learn import train as training
    from xhand_mjx.objects import prepare

    assert load_hand is hands.load and prepare_objects is prepare.prepare_builtin
    assert GraspEnv is core.GraspEnv and train is training.train_joint and evaluate is evaluation.evaluate
    assert RunConfig is config.RunConfig
    assert set(xhand_mjx.__all__) <= set(dir(xhand_mjx))
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        xhand_mjx.nothing  # noqa: B018


def test_importing_the_package_stays_light():
    code = "import sys, xhand_mjx; assert 'jax' not in sys.modules and 'mujoco' not in sys.modules, 'heavy import'"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
