"""The option and path checks every command shares, and the exit codes they end with.

A bad value is refused with one `error:` line naming it (exit EXIT_BAD_INPUT) before the slow
work it would crash; output folders and image paths are made or checked before the work whose
results go there.
"""

from __future__ import annotations

from pathlib import Path
from typing import NoReturn

import typer

# Exit codes (README, Errors): 0 done; 1 partial (some of the work done: objects skipped, or
# interrupted); 2 bad input (an option, file or field refused, one `error:` line naming it, or
# nothing could be done with the input); 3 internal error (an unexpected exception: a bug).
EXIT_DONE, EXIT_PARTIAL, EXIT_BAD_INPUT, EXIT_INTERNAL = 0, 1, 2, 3


def fail(message: str) -> NoReturn:
    """Ends the command with one red `error: message` line on stderr and EXIT_BAD_INPUT."""
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(code=EXIT_BAD_INPUT)


def at_least(minimum: int, **options: int) -> None:
    """Fails on the first option below `minimum`, naming it (keyword `save_every` is the option
    `--save-every`): a bad number is refused before the slow work it would crash."""
    for name, value in options.items():
        if value < minimum:
            fail(f"--{name.replace('_', '-')} must be >= {minimum}, got {value}")


def out_folder(option: str, folder: Path) -> Path:
    """Creates an output folder now, before the work whose results go there; a regular file in
    the way (at the folder or above it) or a folder that cannot be written is a clear error."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:  # FileExistsError, NotADirectoryError, PermissionError
        fail(f"{option} {folder}: cannot create this folder ({e.strerror or e})")
    return folder


def out_image(option: str, path: Path, suffixes: tuple[str, ...]) -> Path:
    """Checks an image path before the work that draws it: a known extension and a parent folder
    that exists or can be made (it is made now)."""
    if path.suffix.lower() not in suffixes:
        fail(f"{option} {path}: unknown image extension {path.suffix or '(none)'!r}; use one of {', '.join(suffixes)}")
    if path.is_dir():
        fail(f"{option} {path}: is a folder, give a file name")
    out_folder(f"{option}'s folder", path.parent)
    return path


# Extensions of the images the commands write: PIL's (hands and envs) and matplotlib's (objects).
PIL_IMAGES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
FIGURE_IMAGES = (".png", ".jpg", ".jpeg", ".pdf", ".svg", ".tif", ".tiff", ".webp")
