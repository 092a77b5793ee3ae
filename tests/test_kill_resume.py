"""kill -9 of a real `xhand train` process, then the same command: the run continues from its
newest whole checkpoint and its log equals an uninterrupted run's line by line (issue 26).

Slow (three training processes on the CPU, the first compiling the train step): run with
`pytest -m slow`. The fast tests of the same rules (a save cut before orbax's rename, log lines
past the checkpoint, a cut line) are in test_learn_train.py."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ARGS = ["train", "--preset", "cpu-smoke", "--steps", "24", "--save-every", "4"]


def xhand(*args, **kwargs):
    exe = Path(sys.executable).parent / "xhand"
    return subprocess.Popen(
        [str(exe), *map(str, args)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, **kwargs
    )


def log_lines(folder: Path) -> list[dict]:
    drop = ("call_seconds", "validation_seconds")
    return [
        {k: v for k, v in json.loads(line).items() if k not in drop}
        for line in (folder / "log.jsonl").read_text().splitlines()
    ]


def test_kill_9_then_the_same_command_continues_as_if_uninterrupted(tmp_path):
    env = dict(os.environ, XHAND_JAX_CACHE=str(tmp_path / "jax"))  # the second and third load the first's programs
    straight = xhand(*ARGS, "--out", tmp_path / "straight", env=env)
    assert straight.wait(timeout=1800) == 0, straight.stderr.read()
    killed = xhand(*ARGS, "--out", tmp_path / "killed", env=env)
    checkpoints = tmp_path / "killed" / "checkpoints"
    deadline = time.monotonic() + 1200
    while not any(p.name.isdigit() and int(p.name) >= 8 for p in checkpoints.glob("*")):  # a few saves in
        assert killed.poll() is None and time.monotonic() < deadline, "the run ended before it could be killed"
        time.sleep(0.2)
    time.sleep(1.0)  # somewhere in the next steps or the save at 12
    killed.send_signal(signal.SIGKILL)
    killed.wait(timeout=60)
    again = xhand(*ARGS, "--out", tmp_path / "killed", env=env)
    assert again.wait(timeout=1800) == 0, again.stderr.read()
    assert log_lines(tmp_path / "killed") == log_lines(tmp_path / "straight")
    assert (tmp_path / "killed" / "policy.json").read_text() == (tmp_path / "straight" / "policy.json").read_text()
