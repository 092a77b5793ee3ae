"""`xhand report` (a run's evaluations on one page) and `xhand export` (its policy for
PyTorch): what a run folder gives out, with no simulation."""

from __future__ import annotations

from pathlib import Path

import typer

from xhand_mjx.cli.checks import fail, out_folder
from xhand_mjx.cli.loaders import load_hand, shipped_run


def report(
    run: Path = typer.Option(..., "--run", "-r", help="Run folder holding the eval_*.json of xhand evaluate."),
    out: Path | None = typer.Option(
        None, "--out", "-o", help="Markdown page to write (default: RUN/report.md); the PNG chart beside it (.png)."
    ),
):
    """A run's evaluations on one markdown page and a PNG bar chart beside the paper's numbers:
    per-object and mean success per hand, Q1, episode length, failure modes. No simulation."""
    from xhand_mjx.report import ReportError, load_evaluations, write_report

    if out is not None:
        if out.suffix.lower() != ".md":
            fail(f"--out {out}: the page is markdown, give a .md file (the chart goes beside it as .png)")
        if out.is_dir():
            fail(f"--out {out}: is a folder, give a file name")
    try:
        evaluations = load_evaluations(run)  # a bad folder or file is refused before anything is made
    except ReportError as e:
        fail(str(e))
    if out is not None:
        out_folder("--out's folder", out.parent)
    page, chart = write_report(run, evaluations, out)
    typer.echo(f"wrote {page} and {chart}")


def export(
    run: Path | None = typer.Option(
        None, "--run", "-r", help="Run folder of xhand train or transfer (its policy.json / policy.msgpack)."
    ),
    shipped: str | None = typer.Option(None, "--shipped", help="A policy the package ships instead (shadow)."),
    out: Path | None = typer.Option(
        None, "--out", "-o", help="Export folder (default: RUN/export, or runs/shipped_NAME/export with --shipped)."
    ),
):
    """The trained actor and learned adapters as safetensors plus config.json, for PyTorch
    (xhand_mjx.torch_policy.load, from the optional torch extra)."""
    from xhand_mjx.learn.checkpoint import CheckpointError

    if run is None and shipped is None:
        fail("give --run (a training run's folder) or --shipped NAME (a policy the package ships)")
    if out is None:  # never into the installed package's folder
        out = run / "export" if shipped is None else Path(f"runs/shipped_{shipped}/export")
    run = shipped_run(run, shipped)

    try:
        from xhand_mjx.learn.export import export_run
    except ImportError as e:  # safetensors comes with the [torch] extra
        fail(f"export needs safetensors ({e}): pip install 'xhand_mjx[torch]'")
    try:
        written = export_run(run, out_folder("--out", out), load_hand=lambda name: load_hand(name, None))
    except CheckpointError as e:
        fail(str(e))
    typer.echo(
        f"wrote {', '.join(p.name for p in written)} to {written[-1].parent} (xhand_mjx.torch_policy.load reads it)"
    )
