"""The `xhand` command line. Thin: it parses, calls library functions and prints.

This module wires the commands into one typer app and holds the entry point; each command lives
in the module of its job: hands, objects and env (their command groups), training (train,
transfer), evaluate, results (report, export). The option checks and exit codes they share are
cli.checks'; what they load from their options (hands, object sets, a run's policy, env configs,
`--set` overrides) is cli.loaders'.

Exit codes (README, Errors): 0 done; 1 partial (some of the work done: objects skipped, or
interrupted); 2 bad input (an option, file or field refused, one `error:` line naming it, or
nothing could be done with the input); 3 internal error (an unexpected exception: a bug).
"""

from __future__ import annotations

import typer

from xhand_mjx import compile_cache
from xhand_mjx.cli import env, evaluate, hands, objects, results, training
from xhand_mjx.cli.checks import EXIT_BAD_INPUT, EXIT_DONE, EXIT_INTERNAL, EXIT_PARTIAL

__all__ = ["EXIT_BAD_INPUT", "EXIT_DONE", "EXIT_INTERNAL", "EXIT_PARTIAL", "app", "main"]

app = typer.Typer(no_args_is_help=True, add_completion=False, help="Cross-hand grasping with MuJoCo MJX.")
app.add_typer(hands.app, name="hands")
app.add_typer(objects.app, name="objects")
app.add_typer(env.app, name="env")
app.command("train")(training.train)
app.command("transfer")(training.transfer)
app.command("evaluate")(evaluate.evaluate_run)
app.command("report")(results.report)
app.command("export")(results.export)


def main() -> None:
    """The `xhand` entry point: an unexpected exception prints its traceback and exits with
    EXIT_INTERNAL, so that a script can tell a bug from bad input (2) or partial work (1)."""
    import sys
    import traceback

    compile_cache.enable()  # before anything compiles, for every command
    try:
        app()
    except Exception:  # noqa: BLE001  (typer re-raises what is not its own or click's)
        traceback.print_exc()
        typer.secho(
            "internal error: the traceback above is a bug of xhand_mjx, please report it", fg=typer.colors.RED, err=True
        )
        sys.exit(EXIT_INTERNAL)
