"""Shrink the lent-GPU wheels in .whl (the team's GPU tooling fetches them) so that a call's
64 MiB carry has room for JAX's compilation cache and a portable run beside the object cache.

Only for the team's lent-GPU calls. Drops the wheels the project never imports (brax and the web/CLI
stack it pulls in) and, inside the mujoco wheels, the parts no xhand_mjx code path loads:
mujoco/experimental (the studio app, ImGui; 14 MB), mujoco/mjx/test_data (6.5 MB) and the Filament
renderer. Rewrites each kept wheel in place, with its RECORD listing only what is left; idempotent.
  python3 experiments/gpu/slim_wheels.py [--folder .whl]
"""

import argparse
import zipfile
from pathlib import Path

UNUSED_WHEELS = (
    "brax",
    "jaxopt",
    "ml_collections",
    "tensorboardx",
    "flask",
    "flask_cors",
    "itsdangerous",
    "blinker",
    "werkzeug",
    "tyro",
    "docstring_parser",
    "typeguard",
    "shtab",
)
UNUSED_PREFIXES = ("mujoco/experimental/", "mujoco/mjx/test_data/", "mujoco/_render_filament")


def slim_wheel(path: Path) -> tuple[int, int]:
    """Rewrite one wheel without UNUSED_PREFIXES; returns (bytes before, bytes after)."""
    before = path.stat().st_size
    with zipfile.ZipFile(path) as src:
        infos = src.infolist()
        kept = [i for i in infos if not i.filename.startswith(UNUSED_PREFIXES)]
        if len(kept) == len(infos):
            return before, before
        tmp = path.with_suffix(".tmp")
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
            for info in kept:
                data = src.read(info)
                if info.filename.endswith(".dist-info/RECORD"):  # keep the record true to the contents
                    lines = data.decode().splitlines()
                    data = ("\n".join(ln for ln in lines if not ln.startswith(UNUSED_PREFIXES)) + "\n").encode()
                dst.writestr(info, data, compress_type=zipfile.ZIP_DEFLATED)
    tmp.replace(path)
    return before, path.stat().st_size


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--folder", type=Path, default=Path(".whl"))
    args = parser.parse_args()
    total_before = total_after = 0
    for wheel in sorted(args.folder.glob("*.whl")):
        name = wheel.name.split("-")[0].lower()
        if name in UNUSED_WHEELS:
            total_before += wheel.stat().st_size
            wheel.unlink()
            continue
        before, after = slim_wheel(wheel)
        total_before += before
        total_after += after
    print(f"{args.folder}: {total_before / 1e6:.1f} MB -> {total_after / 1e6:.1f} MB")


if __name__ == "__main__":
    main()
