"""xhand_mjx: cross-hand IBS reaching-and-grasping policies, batched on GPU with MuJoCo MJX."""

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
