"""`xhand objects`: list, generate, prepare and show object sets (the built-in set and mesh
folders)."""

from __future__ import annotations

from pathlib import Path

import typer

from xhand_mjx.cli.checks import EXIT_PARTIAL, FIGURE_IMAGES, at_least, fail, out_folder, out_image

app = typer.Typer(no_args_is_help=True, help="Object sets: the built-in set and mesh folders.")


def _prepare_settings(max_hulls: int, max_vertices: int, sdf_resolution: int, units: str):
    """The object preparation settings of the options, each checked (a bad one would cache a
    broken grid or skip every file with an internal message)."""
    from xhand_mjx.objects.decompose import DecomposeSettings
    from xhand_mjx.objects.meshio import UNIT_SCALE
    from xhand_mjx.objects.prepare import PrepareSettings

    at_least(1, max_hulls=max_hulls)
    at_least(4, max_vertices=max_vertices)  # a hull of fewer has no volume
    at_least(2, sdf_resolution=sdf_resolution)  # the grid's spacing divides by resolution - 1
    if units != "auto" and units not in UNIT_SCALE:
        fail(f"--units must be auto, {', '.join(UNIT_SCALE)}, got {units!r}")
    return PrepareSettings(
        decompose=DecomposeSettings(max_hulls=max_hulls, max_vertices=max_vertices),
        sdf_resolution=sdf_resolution,
        units=units,
    )


@app.command("list")
def objects_list(split: str | None = typer.Option(None, help="train or test (default: both).")):
    """The built-in object set: name, split, family, size, volume, mass, friction."""
    from xhand_mjx.objects.prepare import builtin_manifest

    rows = [e for e in builtin_manifest() if split is None or e["split"] == split]
    typer.echo(f"{'name':<22} {'split':<6} {'family':<16} {'extents (cm)':<20} {'cm^3':>7} {'kg':>5} {'mu':>4}")
    for e in rows:
        ext = "x".join(f"{x * 100:.1f}" for x in e["extents"])
        typer.echo(
            f"{e['name']:<22} {e['split']:<6} {e['family']:<16} {ext:<20} {e['volume'] * 1e6:>7.1f} "
            f"{e['mass']:>5.2f} {e['friction']:>4.1f}"
        )
    typer.echo(f"{len(rows)} objects")


@app.command("generate")
def objects_generate(
    out: Path = typer.Option(None, "--out", "-o", help="Folder (default: the package's data/objects/)."),
):
    """Regenerate the built-in object meshes and manifest from the project's own code."""
    from xhand_mjx.objects.prepare import BUILTIN_DIR
    from xhand_mjx.objects.procedural import generate

    entries = generate(out_folder("--out", out) if out is not None else BUILTIN_DIR)
    typer.echo(f"wrote {len(entries)} objects to {out or BUILTIN_DIR}")


# The library's defaults (the CLI must hit the same cache entries as the Python API).
DEFAULT_HULLS, DEFAULT_VERTICES = 64, 64
HULLS_OPT = typer.Option(
    DEFAULT_HULLS, help="Most convex hulls per object (only objects that CoACD's 8 parts do not fit get more than 8)."
)
VERTS_OPT = typer.Option(DEFAULT_VERTICES, help="Most vertices per hull.")
RES_OPT = typer.Option(64, help="SDF grid samples along the longest side.")


@app.command("prepare")
def objects_prepare(
    folder: Path | None = typer.Argument(None, help="A folder of meshes (default: the built-in set)."),
    units: str = typer.Option("auto", help="auto (metres unless > 10 units: mm), m, cm or mm."),
    keep: list[str] = typer.Option([], help="Keep this object even if over the volume filter (repeatable)."),
    max_hulls: int = HULLS_OPT,
    max_vertices: int = VERTS_OPT,
    sdf_resolution: int = RES_OPT,
    glob: str | None = typer.Option(
        None,
        help="Only the mesh files this pattern matches under FOLDER (e.g. "
        "'*/mesh.obj'), instead of the rule: one object per subfolder, its main mesh "
        "(named after the folder, or mesh/textured/model), collision parts ignored.",
    ),
):
    """Decompose into hulls and build SDF grids (cached: a second run is instant)."""
    from xhand_mjx.objects.meshio import MESH_SUFFIXES, MeshError, find_mesh_files
    from xhand_mjx.objects.prepare import prepare_builtin, prepare_folder

    settings = _prepare_settings(max_hulls, max_vertices, sdf_resolution, units)
    try:
        if folder is None:
            objs, skipped = prepare_builtin(settings=settings), []
        else:
            if not folder.is_dir():
                fail(f"{folder} is not a folder")
            found = find_mesh_files(folder, glob)
            typer.echo(
                f"{len(found)} objects under {folder}"
                + (f" matching {glob!r}" if glob else "")
                + (
                    f" ({len(found)} x about a minute to prepare when not cached; --glob picks fewer)"
                    if len(found) > 50
                    else ""
                )
            )
            objs, skipped = prepare_folder(folder, settings, keep=tuple(keep), glob=glob)
    except MeshError as e:
        fail(str(e))
    typer.echo(f"{'name':<26} {'hulls':>5} {'verts':>5} {'cm^3':>8} {'union/mesh':>10} {'<=2mm':>7} {'s':>6}")
    for o in objs:
        valid = o.hulls.valid
        typer.echo(
            f"{o.name:<26} {int(valid.sum()):>5} {int(o.hulls.counts[valid].max()):>5} {o.volume * 1e6:>8.1f} "
            f"{o.fit['volume_ratio']:>10.3f} {o.fit['coverage_2mm']:>7.1%} "
            f"{'cached' if o.from_cache else f'{o.seconds:.1f}':>6}"
        )
    typer.echo(f"prepared {len(objs)}, skipped {len(skipped)}")
    for s in skipped:
        typer.echo(f"  skipped {s.path}: {s.reason}")
    if not objs:
        fail(
            f"nothing prepared: {folder} holds no usable mesh file"
            + (" (the reasons above)" if skipped else f" (none of {', '.join(MESH_SUFFIXES)})")
        )
    if skipped:
        raise typer.Exit(code=EXIT_PARTIAL)


@app.command("show")
def objects_show(
    name: str = typer.Argument(..., help="A built-in object name, or a mesh file."),
    out: Path = typer.Option(..., "--out", "-o", help="PNG file to write."),
    max_hulls: int = HULLS_OPT,
    max_vertices: int = VERTS_OPT,
    sdf_resolution: int = RES_OPT,
):
    """Picture of one object: mesh, hulls, an SDF slice. Headless."""
    from xhand_mjx.objects.figure import object_figure
    from xhand_mjx.objects.meshio import MeshError, load_mesh
    from xhand_mjx.objects.prepare import builtin_manifest, prepare_builtin, prepare_mesh

    settings = _prepare_settings(max_hulls, max_vertices, sdf_resolution, "auto")
    out_image("--out", out, FIGURE_IMAGES)
    try:
        if Path(name).is_file():
            obj = prepare_mesh(load_mesh(Path(name)), settings)
        else:
            known = [e["name"] for e in builtin_manifest()]
            if name not in known:
                fail(f"unknown object {name!r}: not a file and not a built-in object (see `xhand objects list`)")
            obj = prepare_builtin(settings=settings, names=(name,), progress=False)[0]
    except MeshError as e:
        fail(f"{name}: {e}")
    typer.echo(f"wrote {object_figure(obj, out)}")
