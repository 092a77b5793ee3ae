"""Copies the prepared-object cache files of the named built-in objects into another cache folder,
so that a lent-GPU call carries only the objects its runs use (the whole built-in set's cache is
17 MB; 14 objects' are 1.4 MB), leaving room in the call's 64 MiB for the JAX compilation cache.

    python experiments/gpu/trim_cache.py gpu_carry/cache gpu_carry/cache_small cube_5,box_6x4x2,...
    python experiments/gpu/trim_cache.py gpu_carry/cache gpu_carry/cache_train train   # a built-in split

The command on the GPU machine then renames the folder to what setup.sh reads:
`rm -rf gpu_carry/cache; mv gpu_carry/cache_small gpu_carry/cache`. Fails naming an object that
is not built in or whose cache file is missing (prepare it first: `xhand objects prepare`).
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from xhand_mjx.objects.prepare import BUILTIN_DIR, PrepareSettings, builtin_manifest, cache_key, load_mesh


def main() -> int:
    if len(sys.argv) != 4:
        print(__doc__)
        return 2
    source, target, names = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3].split(",")
    entries = {e["name"]: e for e in builtin_manifest()}
    if names in (["train"], ["test"]):  # a split: its objects
        names = [n for n, e in entries.items() if e["split"] == names[0]]
    unknown = [n for n in names if n not in entries]
    if unknown:
        raise SystemExit(f"not built-in objects: {', '.join(unknown)}")
    (target / "objects").mkdir(parents=True, exist_ok=True)
    for name in names:
        mesh = load_mesh(BUILTIN_DIR / entries[name]["file"], units="m")
        file = source / "objects" / f"{cache_key(mesh.content_hash, PrepareSettings())}.npz"
        if not file.exists():
            raise SystemExit(f"{name}: no cache file {file} (prepare the objects into {source} first)")
        shutil.copy(file, target / "objects" / file.name)
    print(f"{len(names)} objects' cache files copied to {target / 'objects'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
