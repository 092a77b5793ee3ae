"""xhand_mjx: cross-hand IBS reaching-and-grasping policies, batched on GPU with MuJoCo MJX."""

import os as _os

# MuJoCo picks its offscreen GL backend when it is imported. Without a display, EGL (GPU or Mesa
# software) renders headless; osmesa is the fallback a user can select with MUJOCO_GL=osmesa.
if "MUJOCO_GL" not in _os.environ and not _os.environ.get("DISPLAY"):
    _os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"
