"""JAX's persistent compilation cache, and a report of what each compile cost.

A program compiled once is stored on disk, and the next process that builds the same program
loads it instead of compiling it again: the second run of a command skips XLA's compile (its
tracing still runs). `enable()` turns the cache on; the `xhand` command calls it before anything
compiles, the Python API leaves it to the caller:

    from xhand_mjx import compile_cache
    compile_cache.enable()

The folder is $XHAND_JAX_CACHE, else $JAX_COMPILATION_CACHE_DIR (JAX's own variable), else
<xhand cache>/jax (`xhand_mjx.cache_root()`); XHAND_JAX_CACHE=off (or 0, none, an empty string)
turns the cache off.

`reporting()` says, while it is active, each program that took a while to build or that came
from the cache, so that a long silence before the first step is explained.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

from xhand_mjx import cache_root

OFF_WORDS = ("off", "0", "none", "")

# jax.monitoring's events of building one program, in the order they end
TRACE_EVENT = "/jax/core/compile/jaxpr_trace_duration"
LOWER_EVENT = "/jax/core/compile/jaxpr_to_mlir_module_duration"
CACHE_HIT_EVENT = "/jax/compilation_cache/cache_hits"
COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"  # an XLA compile or a load from the cache


def cache_folder() -> Path | None:
    """Where compiled programs are cached; None when XHAND_JAX_CACHE turns the cache off."""
    chosen = os.environ.get("XHAND_JAX_CACHE")
    if chosen is not None:
        return None if chosen.strip().lower() in OFF_WORDS else Path(chosen).expanduser()
    return Path(os.environ.get("JAX_COMPILATION_CACHE_DIR") or cache_root() / "jax")


def enable(min_compile_seconds: float = 1.0) -> Path | None:
    """Turns JAX's persistent cache on in `cache_folder()`, or off where XHAND_JAX_CACHE says so;
    returns the folder (None: off). Only programs whose compile took `min_compile_seconds` or more
    are stored: quicker ones cost about as much to read back as to compile. JAX decides once, at
    its first compile, whether it uses a cache, so call this before anything compiles."""
    folder = cache_folder()
    settings = {"jax_enable_compilation_cache": folder is not None}
    if folder is not None:
        settings |= {
            "jax_compilation_cache_dir": str(folder),
            "jax_persistent_cache_min_compile_time_secs": float(min_compile_seconds),
        }
    if "jax" in sys.modules:
        for name, value in settings.items():
            sys.modules["jax"].config.update(name, value)
    else:  # JAX reads these variables when it is imported: commands that never compile skip the import
        os.environ.update({name.upper(): str(value) for name, value in settings.items()})
    return folder


@dataclasses.dataclass
class _CompileWatch:
    """The listener of `reporting`: it pairs each program's compile (or load) with its tracing and
    lowering, which end just before it."""

    say: Callable[[str], None]
    min_seconds: float
    traced: float = 0.0  # the last trace to end: nested ones end first, the program's own last
    lowered: tuple[str, float] = ("", 0.0)  # (program, seconds of tracing and lowering)
    from_cache: bool = False

    def on_event(self, event: str, **_) -> None:
        if event == CACHE_HIT_EVENT:
            self.from_cache = True

    def on_duration(self, event: str, seconds: float, **info) -> None:
        name = str(info.get("fun_name", "a program"))
        if event == TRACE_EVENT:
            self.traced = seconds
        elif event == LOWER_EVENT:
            self.lowered, self.traced = (name, self.traced + seconds), 0.0
        elif event == COMPILE_EVENT:
            tracing = self.lowered[1] if self.lowered[0] == name else 0.0
            from_cache, self.from_cache, self.lowered = self.from_cache, False, ("", 0.0)
            total = tracing + seconds
            if total < self.min_seconds:  # small programs, from the cache or not, say nothing
                return
            if from_cache:
                self.say(f"{name} from the compilation cache in {total:.1f} s (tracing {tracing:.1f} s)")
            else:
                self.say(f"compiled {name} in {total:.1f} s (tracing {tracing:.1f} s, XLA {seconds:.1f} s)")


@contextlib.contextmanager
def reporting(say: Callable[[str], None] = print, min_seconds: float = 1.0) -> Iterator[None]:
    """While active, says (through `say`) each program built or loaded from the persistent cache
    in `min_seconds` or more (tracing included): its name, its seconds in all and those of tracing, and
    whether XLA compiled it or the cache had it. It listens to jax.monitoring's compile events, so
    it sees the compiles wherever they happen, inside the library's loops too."""
    from jax import monitoring

    watch = _CompileWatch(say, min_seconds)
    monitoring.register_event_listener(watch.on_event)
    monitoring.register_event_duration_secs_listener(watch.on_duration)
    try:
        yield
    finally:
        monitoring.unregister_event_listener(watch.on_event)
        monitoring.unregister_event_duration_listener(watch.on_duration)
