"""The README's Python quick start and `xhand evaluate --expert` give the same table: the example's
first part (load a hand and an object, build the env with the CLI's env config, evaluate the
scripted expert on the validation poses) runs as written, and the command on the same hand,
object, N and grid poses prints the same row. So the library's defaults are the CLI's."""

import contextlib
import io
import re

import pytest
from conftest import REPO
from typer.testing import CliRunner

from xhand_mjx import cli


def readme_expert_part() -> str:
    """The README's first ```python block, up to and including its first print (the expert's
    table; the training after it is left out here: the train step's tests cover it)."""
    text = (REPO / "README.md").read_text()
    block = re.search(r"```python\n(.*?)```", text, re.DOTALL).group(1).splitlines()
    first_print = next(i for i, line in enumerate(block) if line.startswith("print("))
    return "\n".join(block[: first_print + 1])


def row(table: str, name: str) -> str:
    return next(line for line in table.splitlines() if line.startswith(f"| {name} |"))


# slow: it compiles Shadow's env step (about 2 minutes on a CI core); the CLI's call then loads it
# from the compilation cache
@pytest.mark.slow
def test_the_readme_example_and_the_command_print_the_same_expert_row(tmp_path):
    code = readme_expert_part()
    # what the CLI call below must match: one object at N 128 on the validation poses
    assert 'names=("box_7x7x3",)' in code and "n_points=128" in code and "validation_angles()" in code, code
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(code, "README.md", "exec"), {})  # noqa: S102 (the README's own code, the point of the test)
    ours = row(printed.getvalue(), "box_7x7x3")
    # the validation poses are the grid's 0, 11 and 22 (env.poses.VALIDATION_POSES, latitude-major);
    # --batch 3: the three episodes in one run, as the example's evaluate (batch None) runs them
    args = ["evaluate", "--expert", "--hand", "shadow", "--objects", "box_7x7x3", "--points", "128"]
    args += ["--poses", "0,11,22", "--batch", "3", "--out", str(tmp_path)]
    result = CliRunner().invoke(cli.app, args)
    assert result.exit_code == 0, result.output
    assert row(result.output, "box_7x7x3") == ours, (result.output, ours)
