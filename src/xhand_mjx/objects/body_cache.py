"""An object's physics hulls and rest orientation, computed once and kept on disk.

Building an env simplifies every object's hulls to the physics budget (`objects.physics_hulls`)
and finds the orientation the object rests in on those hulls (`objects.rest`): about 50 ms an
object, 3.6 of the 5.8 s a Warp env of the 71 built-in train objects took to build on a CPU, the
same numbers every time. `physics_body` keeps them under `cache_root()/physics/`, one small .npz
per (hulls, budget), and reads them back at the next build. A file that cannot be read is
computed again; a cache folder that cannot be written is left alone.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from xhand_mjx import cache_root
from xhand_mjx.objects.physics_hulls import HullBudget, physics_hulls
from xhand_mjx.objects.rest import rest_rotation

VERSION = 1  # raise when physics_hulls or rest_rotation change what they return


def key(hulls: list[np.ndarray], budget: HullBudget | None) -> str:
    """The cache key of these hulls under `budget` (None: the hulls as they are)."""
    digest = hashlib.sha256(f"v{VERSION} {budget}".encode())
    for h in hulls:
        h = np.ascontiguousarray(h, np.float64)
        digest.update(str(h.shape).encode())
        digest.update(h.tobytes())
    return digest.hexdigest()[:32]


def physics_body(hulls: list[np.ndarray], budget: HullBudget | None) -> tuple[list[np.ndarray], np.ndarray]:
    """(the hulls the simulator collides: within `budget`, or `hulls` when None; the rest
    orientation (3, 3) on them), from the cache when it has them."""
    path = cache_root() / "physics" / f"{key(hulls, budget)}.npz"
    try:
        with np.load(path) as z:
            return [z[f"hull{i}"] for i in range(int(z["count"]))], z["rest"]
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        pass
    body = list(hulls) if budget is None else physics_hulls(hulls, budget)
    rest = rest_rotation(np.concatenate(body))
    tmp = None
    try:  # written whole, then renamed: a reader never sees half a file
        path.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=path.parent, suffix=".npz", delete=False) as f:
            tmp = Path(f.name)
            np.savez(f, count=len(body), rest=rest, **{f"hull{i}": h for i, h in enumerate(body)})
        os.replace(tmp, path)
    except OSError:
        if tmp is not None:
            tmp.unlink(missing_ok=True)
    return body, rest
