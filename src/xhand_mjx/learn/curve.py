"""The learning curve of a run, from its log.jsonl (learn.fitting.fit): a PNG for people.

Each log line holds, per hand, the episodes ended and the lifts so far (cumulative counts). The
success rate between two lines is (lifts added) / (episodes added): the rate of the episodes
that ended in that window, which is what the policy did then, not an average since step 0.
Windows with no ended episode are left out. Beside it, when the run validated (learn.fitting.fit's
`validate_every`), the greedy success on the validation grid, from the log's validation lines.
Below: the losses and the temperature.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

VALIDATION = "validation/success"  # the key that marks a validation line (learn.fitting.validate)


def _lines(path: Path, validation: bool) -> list[dict]:
    by_step = {}
    for line in Path(path).read_text().splitlines():
        try:
            row = json.loads(line)
            if (VALIDATION in row) == validation:
                by_step[int(row["env_steps"])] = row
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            continue  # blank, or cut short by a killed run (the next append went on after it)
    return [by_step[k] for k in sorted(by_step)]


def read_log(path: Path) -> list[dict]:
    """The log's training lines in order of env steps; a step logged twice (a run continued
    from an older checkpoint repeats steps) keeps its last line; lines that do not parse, and
    validation lines (`read_validation`), are skipped."""
    return _lines(path, validation=False)


def read_validation(path: Path) -> list[dict]:
    """The log's validation lines (learn.fitting.fit's `validate_every`) in order of env steps, a
    step validated twice keeping its last line: [] for a run that did not validate."""
    return _lines(path, validation=True)


def validation_success(rows: list[dict], hand: str, hands: int) -> tuple[np.ndarray, np.ndarray]:
    """(env steps, greedy validation success of `hand`) from validation lines: its own
    "validation/<hand>/success", or "validation/success" for the only hand of a run (`hands`
    1, where no per-hand entry is logged). Steps without it are left out."""
    key = VALIDATION if hands == 1 else f"validation/{hand}/success"
    kept = [r for r in rows if key in r]
    return np.array([r["env_steps"] for r in kept]), np.array([r[key] for r in kept], float)


def window_success(rows: list[dict], hand: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(env steps at each window's end, success rate of the episodes that ended in the window,
    whether the scripted expert acted in it: the warm-up, or a refill after a portable restart)."""
    steps = np.array([r["env_steps"] for r in rows])
    episodes = np.array([r[f"{hand}/episodes"] for r in rows], float)
    lifted = np.array([r[f"{hand}/successes"] for r in rows], float)
    expert = np.array([bool(r.get("expert", False)) for r in rows])
    d_ep, d_lift = np.diff(episodes, prepend=0.0), np.diff(lifted, prepend=0.0)
    keep = d_ep > 0
    return steps[keep], d_lift[keep] / d_ep[keep], expert[keep]


def hands_in(rows: list[dict]) -> list[str]:
    return sorted({k.split("/")[0] for r in rows for k in r if k.endswith("/episodes")})


def plot_curve(log: Path, out: Path, warmup: int | None = None) -> Path:
    """Writes the learning curve of `log` (success per hand, training and, when logged,
    validation; losses, alpha) to `out` (PNG)."""
    from xhand_mjx.objects.figure import save_figure

    fig = curve_figure(log, warmup)
    return save_figure(fig, out)


def curve_figure(log: Path, warmup: int | None = None):
    """The figure of `plot_curve`: success per hand (training windows solid with dots; greedy
    validation, when logged, dashed with squares in the hand's colour) above the losses and alpha."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_log(log)
    if not rows:
        raise ValueError(f"{log} holds no log lines")
    validation = read_validation(log)
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    hands = hands_in(rows)
    for hand in hands:
        steps, rate, expert = window_success(rows, hand)
        (line,) = top.plot(steps[~expert], rate[~expert], marker=".", label=hand)
        if np.any(expert):  # the expert's own episodes: not the policy's success
            top.plot(
                steps[expert],
                rate[expert],
                ls="none",
                marker="x",
                color=line.get_color(),
                alpha=0.5,
                label=f"{hand} (scripted expert)",
            )
        steps, rate = validation_success(validation, hand, len(hands))
        if steps.size:
            top.plot(
                steps,
                rate,
                ls="--",
                marker="s",
                markersize=4,
                color=line.get_color(),
                label=f"{hand} (greedy, validation grid)",
            )
    top.set_ylabel("lift success (episodes ended in the window" + ("; validation" if validation else "") + ")")
    top.set_ylim(-0.02, 1.02)
    top.legend()
    steps = np.array([r["env_steps"] for r in rows])
    for name in ("critic_loss", "actor_loss", "alpha"):
        values = np.array([r.get(name, np.nan) for r in rows], float)
        # lines of the expert's steps carry zeros for the metrics of the updates they skipped
        trained = np.array([r.get("updates", 0) > 0 and not r.get("expert", False) for r in rows])
        if np.any(trained & np.isfinite(values)):
            bottom.plot(steps[trained], values[trained], marker=".", label=name)
    bottom.set_yscale("symlog", linthresh=1e-2)
    bottom.set_xlabel("env steps (per hand)")
    bottom.legend()
    if warmup:
        for ax in (top, bottom):
            ax.axvline(warmup, color="grey", lw=0.8, ls="--")
        top.text(warmup, 1.0, " expert warm-up ends", va="top", fontsize=8, color="grey")
    fig.suptitle(Path(log).parent.name)
    return fig
