"""`mjx`: mujoco.mjx, imported without its "Failed to import warp" lines.

mujoco-mjx prints two such lines on stdout at import whenever the optional warp-lang package
is absent, although this project runs MJX's JAX implementation, which needs no Warp. Every
`xhand` command printed them; where warp is absent the import runs with stdout captured, and
anything else it printed is passed on. With warp installed nothing is captured, and Warp's own
progress lines (its banner, one per kernel module loaded) are turned off, unless
XHAND_WARP_LOG=info: then each module's line says how long it took and whether Warp compiled it
or its kernel cache had it (Warp compiles MJX's kernels once per machine, minutes cold)."""

from __future__ import annotations

import contextlib
import importlib.util
import io
import os
import sys

if importlib.util.find_spec("warp") is None:
    _printed = io.StringIO()
    with contextlib.redirect_stdout(_printed):
        from mujoco import mjx
    for _line in _printed.getvalue().splitlines():
        if not _line.startswith(("Failed to import warp:", "Failed to import mujoco_warp:")):
            print(_line, file=sys.stdout)
else:
    import warp

    # Warp (MJX's Warp backend, PhysicsConfig.impl="warp") prints its banner and a line per kernel
    # module it loads at its default log level (INFO); WARNING keeps its warnings and errors.
    # (warp-lang 1.18 replaced `config.quiet`, which it no longer reads, by `config.log_level`.)
    if os.environ.get("XHAND_WARP_LOG", "").lower() != "info":
        warp.config.log_level = warp.LOG_WARNING
    from mujoco import mjx

__all__ = ["mjx"]
