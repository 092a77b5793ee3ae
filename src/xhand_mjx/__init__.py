"""xhand_mjx: cross-hand IBS reaching-and-grasping policies, batched on GPU with MuJoCo MJX.

The public API, imported on first use (so that `import xhand_mjx` stays light, without JAX):

    load_hand(name)          a built-in hand by name, or a saved hand's .xml (hands.load)
    prepare_objects(split)   the built-in object set, prepared (objects.prepare.prepare_builtin)
    GraspEnv(hand, objects, config)   the batched grasping env (env.core.GraspEnv)
    RunConfig()              the env's and the trainer's settings, the CLI's defaults; .set("a.b=v")
                             changes one by its path, as `--set` does (config.RunConfig)
    train(envs, config, folder, steps, warmup)   joint training over several hands' envs,
                             resumable in a run folder (learn.train.train_joint)
    evaluate(env, policy, params)   lift success over the grid of start poses (env.evaluate.evaluate)
"""

import ctypes.util as _ctypes_util
import os as _os
from pathlib import Path as _Path

# MuJoCo picks its offscreen GL backend when it is imported, and importing it with a backend whose
# library is missing fails. Without a display, choose one that exists: EGL (GPU or Mesa), else
# OSMesa (software); with neither, leave it unset (rendering then says what to install).
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    for _backend, _lib in (("egl", "EGL"), ("osmesa", "OSMesa")):
        if _ctypes_util.find_library(_lib):
            _os.environ["MUJOCO_GL"] = _backend
            break

__version__ = "0.1.0"


def cache_root() -> _Path:
    """The folder of everything xhand caches (prepared objects, compiled programs): $XHAND_CACHE,
    else ~/.cache/xhand_mjx. Here, not in a submodule, so that reading it imports nothing heavy."""
    return _Path(_os.environ.get("XHAND_CACHE", _Path.home() / ".cache" / "xhand_mjx"))


# public name -> (module, attribute), imported by __getattr__ when first asked for
_PUBLIC = {
    "load_hand": ("xhand_mjx.hands", "load"),
    "prepare_objects": ("xhand_mjx.objects.prepare", "prepare_builtin"),
    "GraspEnv": ("xhand_mjx.env.core", "GraspEnv"),
    "RunConfig": ("xhand_mjx.config", "RunConfig"),
    "train": ("xhand_mjx.learn.train", "train_joint"),
    "evaluate": ("xhand_mjx.env.evaluate", "evaluate"),
}

__all__ = ["GraspEnv", "RunConfig", "cache_root", "evaluate", "load_hand", "prepare_objects", "train"]


def __getattr__(name: str):
    """The public API's names (_PUBLIC), each imported from its module when first used."""
    if name not in _PUBLIC:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    import importlib

    module, attribute = _PUBLIC[name]
    value = getattr(importlib.import_module(module), attribute)
    globals()[name] = value  # later lookups find it without this call
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))
