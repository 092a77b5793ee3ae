"""`xhand report`: a run's evaluations on one markdown page and a bar chart, beside the paper.

It reads the eval_*.json files that `xhand evaluate` writes into a run folder (one per hand,
adapter and object set: `EvalResult.record` with the hand, the adapter label, the object set, the
poses and the seed) and runs no simulation. The page holds a row per evaluation (mean success,
the paper's success of that hand, mean Q1, mean episode length, and the failure modes: never
stopped, stopped but dropped, unstable), then a table per evaluation with those per object. The
chart shows each evaluation's mean success, the paper's bar beside it where the paper has the hand.

The means are the paper's (docs/method.md §12.3): success is the mean over an object's poses,
then over the objects; Q1 the mean over the episodes that stopped; length the mean over all
episodes. The paper's numbers are on YCB; beside another object set they are a reference only.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from xhand_mjx.env.evaluate import OUTCOMES, RECORD_FORMAT

# Success per YCB test object (24 poses each) and hand, in the order of PAPER_HANDS; the policy
# trained on Shadow, the other hands by transfer. She et al., "Learning Cross-hand Policies of
# High-DOF Reaching and Grasping", ECCV 2024, supplementary Table 2 (docs/method.md §12.3). The
# keys are the objects' names here (the YCB ids without the paper's "ycb_" prefix).
PAPER_HANDS = ("shadow", "schunk", "mano", "rutgers", "allegro")
PAPER_YCB_PER_OBJECT = {
    "002_master_chef_can": (0.67, 0.69, 0.77, 0.73, 0.81),
    "004_sugar_box": (0.77, 0.75, 0.79, 0.58, 0.58),
    "008_pudding_box": (0.88, 0.62, 0.67, 0.69, 0.67),
    "010_potted_meat_can": (0.73, 0.83, 0.79, 0.83, 0.85),
    "011_banana": (0.77, 0.67, 0.67, 0.56, 0.60),
    "013_apple": (0.88, 0.83, 0.73, 0.73, 0.65),
    "014_lemon": (0.83, 0.83, 0.77, 0.44, 0.44),
    "021_bleach_cleanser": (0.71, 0.46, 0.38, 0.60, 0.58),
    "033_spatula": (0.65, 0.62, 0.46, 0.46, 0.40),
    "037_scissors": (0.46, 0.42, 0.48, 0.31, 0.12),
    "038_padlock": (0.58, 0.50, 0.71, 0.42, 0.52),
    "044_flat_screwdriver": (0.48, 0.50, 0.50, 0.29, 0.56),
    "048_hammer": (0.77, 0.60, 0.67, 0.50, 0.67),
    "050_medium_clamp": (0.69, 0.46, 0.69, 0.29, 0.27),
    "052_extra_large_clamp": (0.46, 0.52, 0.60, 0.50, 0.44),
    "056_tennis_ball": (0.79, 0.85, 0.75, 0.52, 0.62),
    "061_foam_brick": (0.96, 0.85, 0.71, 0.81, 0.79),
    "063-a_marbles": (0.85, 0.83, 0.79, 0.67, 0.62),
    "065-f_cups": (0.96, 0.88, 0.98, 0.73, 0.60),
    "070-a_colored_wood_blocks": (0.62, 0.48, 0.29, 0.33, 0.54),
    "072-b_toy_airplane": (0.62, 0.67, 0.73, 0.46, 0.69),
    "073-b_lego_duplo": (0.67, 0.62, 0.48, 0.46, 0.17),
    "073-c_lego_duplo": (0.58, 0.33, 0.52, 0.44, 0.31),
    "073-g_lego_duplo": (0.69, 0.67, 0.54, 0.67, 0.60),
    "077_rubiks_cube": (0.85, 0.81, 0.83, 0.69, 0.62),
}
# The paper's mean success per hand over those 25 objects (its Table 2's means, within 0.4 points
# of its main table: 71.3 / 65.3 / 65.2 / 54.8 / 55.0).
PAPER_YCB_SUCCESS = {
    hand: round(sum(row[i] for row in PAPER_YCB_PER_OBJECT.values()) / len(PAPER_YCB_PER_OBJECT), 3)
    for i, hand in enumerate(PAPER_HANDS)
}
PAPER_SOURCE = "She et al., ECCV 2024, supplementary Table 2: YCB, 25 test objects x 24 poses"


def paper_object_success(hand: str, name: str) -> float | None:
    """The paper's success of `hand` on the YCB object `name` (None: not one of the paper's)."""
    row = PAPER_YCB_PER_OBJECT.get(name)
    return None if row is None or hand not in PAPER_HANDS else row[PAPER_HANDS.index(hand)]


# The failure modes of the page, in its column order: (EvalResult.outcome's name, heading).
FAILURES = (("never_stopped", "never stopped"), ("dropped", "stopped but dropped"), ("unstable", "unstable"))

# The keys the page reads: of a record and of each of its objects.
RECORD_KEYS = ("format", "hand", "label", "object_set_tag", "poses", "objects")
OBJECT_KEYS = ("name", "success", "q1", "length", "episodes", "stopped", "outcomes")

MAKE_EVALUATIONS = "xhand evaluate --run {run} --hand HAND (or --expert --out {run})"


class ReportError(ValueError):
    """A run folder the report cannot use; the message names the folder or file, and the
    command that makes evaluation files where there are none."""


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """One eval_*.json of a run folder and the means the page shows of it."""

    path: Path
    record: dict

    @property
    def hand(self) -> str:
        return self.record["hand"]

    @property
    def objects(self) -> list[dict]:
        return self.record["objects"]

    @property
    def episodes(self) -> int:
        return sum(o["episodes"] for o in self.objects)

    @property
    def success(self) -> float:
        """The mean over the objects of each object's success over its poses."""
        return sum(o["success"] for o in self.objects) / len(self.objects)

    @property
    def q1(self) -> float | None:
        """The mean Q1 of the stopped episodes of all objects (None where none stopped)."""
        stopped = sum(o["stopped"] for o in self.objects)
        return sum(o["q1"] * o["stopped"] for o in self.objects) / stopped if stopped else None

    @property
    def length(self) -> float:
        """The mean episode length (decision steps) over all episodes."""
        return sum(o["length"] * o["episodes"] for o in self.objects) / self.episodes

    def outcome_total(self, outcome: str) -> int:
        """Episodes of all objects that ended in `outcome` (one of evaluate.OUTCOMES)."""
        return sum(o["outcomes"][outcome] for o in self.objects)

    @property
    def paper(self) -> float | None:
        return PAPER_YCB_SUCCESS.get(self.hand)

    @property
    def heading(self) -> str:
        """hand, adapter label, object set and the number of start poses."""
        r = self.record
        return f"{self.hand}, {r['label']}, {r['object_set_tag']}, {len(r['poses'])} poses"


def evaluation_files(run: Path) -> list[Path]:
    """The run folder's eval_*.json, sorted by name; a missing folder or one without them is a
    ReportError naming the command that writes them."""
    run = Path(run)
    if not run.is_dir():
        raise ReportError(f"--run {run}: no such folder")
    found = sorted(run.glob("eval_*.json"))
    if not found:
        tables = sorted(run.glob("eval_*.md"))
        older = (
            f" ({len(tables)} eval_*.md table(s) there come from an older xhand evaluate, without the json)"
            if tables
            else ""
        )
        raise ReportError(
            f"--run {run} holds no evaluation files (eval_*.json){older}: make them with "
            + MAKE_EVALUATIONS.format(run=run)
        )
    return found


def load_evaluation(path: Path) -> Evaluation:
    """One eval_*.json; a file that does not parse, of another format or lacking a key the page
    reads is a ReportError naming it."""
    try:
        record = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ReportError(f"{path}: not a readable evaluation file ({e})") from e
    if not isinstance(record, dict) or record.get("format") != RECORD_FORMAT:
        found = record.get("format") if isinstance(record, dict) else None
        raise ReportError(f"{path}: evaluation format {found!r}, this xhand reads {RECORD_FORMAT}; evaluate again")
    missing = [k for k in RECORD_KEYS if k not in record]
    objects = record.get("objects")
    if not missing and (not isinstance(objects, list) or not objects):
        missing = ["objects (a non-empty list)"]
    if not missing:
        missing = sorted({k for o in objects for k in OBJECT_KEYS if k not in o})
        missing += sorted({f"outcomes.{k}" for o in objects for k in OUTCOMES if k not in o.get("outcomes", {})})
    if missing:
        raise ReportError(f"{path}: lacks {', '.join(missing)}; evaluate again")
    return Evaluation(Path(path), record)


def _hand_order(evaluation: Evaluation) -> tuple:
    """The paper's hands in its order first, then the others by name; then label and set."""
    paper = list(PAPER_YCB_SUCCESS)
    rank = paper.index(evaluation.hand) if evaluation.hand in paper else len(paper)
    return rank, evaluation.hand, evaluation.record["label"], evaluation.record["object_set_tag"], evaluation.path.name


def load_evaluations(run: Path) -> list[Evaluation]:
    """Every evaluation of the run folder, the paper's hands first in its order."""
    return sorted((load_evaluation(p) for p in evaluation_files(run)), key=_hand_order)


def _percent(x: float | None) -> str:
    return "–" if x is None else f"{x:.1%}"


def _q1(x: float | None) -> str:
    return "–" if x is None else f"{x:.3f}"


def summary_table(evaluations: list[Evaluation]) -> list[str]:
    """Markdown lines: one row per evaluation, its means beside the paper's success."""
    failures = " | ".join(title for _, title in FAILURES)
    lines = [
        f"| hand | adapter | objects | episodes | success | paper (YCB) | Q1 (stopped) | length | {failures} |",
        "|---" * (8 + len(FAILURES)) + "|",
    ]
    for e in evaluations:
        counts = " | ".join(str(e.outcome_total(k)) for k, _ in FAILURES)
        lines.append(
            f"| {e.hand} | {e.record['label']} | {e.record['object_set_tag']} | {len(e.objects)} x "
            f"{len(e.record['poses'])} | {_percent(e.success)} | {_percent(e.paper)} | {_q1(e.q1)} "
            f"| {e.length:.0f} | {counts} |"
        )
    return lines


def object_table(evaluation: Evaluation) -> list[str]:
    """Markdown lines: the evaluation's success, Q1, length and failure modes per object, then the means."""
    failures = " | ".join(title for _, title in FAILURES)
    paper = [paper_object_success(evaluation.hand, o["name"]) for o in evaluation.objects]
    with_paper = any(p is not None for p in paper)  # a paper column only where it has the objects
    lines = [
        f"| object | success |{' paper |' if with_paper else ''} Q1 (stopped) | length | {failures} |",
        "|---" * (4 + with_paper + len(FAILURES)) + "|",
    ]
    for o, p in zip(evaluation.objects, paper, strict=True):
        counts = " | ".join(str(o["outcomes"][k]) for k, _ in FAILURES)
        q1 = o["q1"] if o["stopped"] else None
        cell = f" {_percent(p)} |" if with_paper else ""
        lines.append(f"| {o['name']} | {_percent(o['success'])} |{cell} {_q1(q1)} | {o['length']:.0f} | {counts} |")
    counts = " | ".join(f"**{evaluation.outcome_total(k)}**" for k, _ in FAILURES)
    known = [q for q in paper if q is not None]
    cell = f" {_percent(sum(known) / len(known))} |" if with_paper else ""  # over the objects it has
    lines.append(
        f"| **mean** | **{_percent(evaluation.success)}** |{cell} {_q1(evaluation.q1)} | {evaluation.length:.0f} "
        f"| {counts} |"
    )
    return lines


def page(run: Path, evaluations: list[Evaluation], chart: str) -> str:
    """The report's markdown: the summary, the chart (`chart`: its path relative to the page),
    then a section per evaluation."""
    lines = [
        f"# Report of {Path(run).name}",
        "",
        (
            f"{len(evaluations)} evaluation(s) of `{run}` (its eval_*.json, written by `xhand evaluate`). Success "
            "is the mean over an object's start poses, then over the objects; Q1 the mean over the episodes that "
            "stopped; length the mean decision steps of the policy phase. Failure modes, in episodes: never "
            "stopped (the step limit ended it), stopped but dropped (the lift test ran and failed), unstable."
        ),
        "",
        f"The paper's success per hand: {PAPER_SOURCE} (like for like only on those objects and poses).",
        "",
        *summary_table(evaluations),
        "",
        f"![mean success per evaluation beside the paper]({chart})",
    ]
    for e in evaluations:
        title = e.record.get("title")
        about = f"`{e.path.name}`" + (f": {title}" if title else "") + f"; poses {e.record['poses']}"
        about += f", seed {e.record['seed']}." if "seed" in e.record else "."
        lines += ["", f"## {e.heading}", "", about, "", *object_table(e)]
    return "\n".join(lines) + "\n"


def chart_figure(evaluations: list[Evaluation], title: str):
    """The bar chart: each evaluation's mean success, the paper's success of its hand beside it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    width = 0.38
    fig, ax = plt.subplots(figsize=(max(6.0, 1.4 * len(evaluations) + 1.5), 4.2))
    for i, e in enumerate(evaluations):
        bars = [(i - width / 2, e.success, "C0", "this run")]
        if e.paper is not None:
            bars.append((i + width / 2, e.paper, "C1", "paper (YCB)"))
        for x, value, colour, label in bars:
            ax.bar(x, 100 * value, width, color=colour, label=label)
            ax.text(x, 100 * value + 1, f"{100 * value:.1f}", ha="center", va="bottom", fontsize=8)
    ax.set_xticks(range(len(evaluations)))
    ax.set_xticklabels([e.heading.replace(", ", "\n", 1) for e in evaluations], fontsize=8)
    ax.set_ylabel("mean success (%)")
    ax.set_ylim(0, 118)  # room for the legend above a bar at 100
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))  # one legend entry per kind of bar
    ax.legend(unique.values(), unique.keys(), loc="upper center", ncol=2, fontsize=8)
    ax.set_title(title, fontsize=9)
    return fig


def write_report(run: Path, evaluations: list[Evaluation], out: Path | None = None) -> tuple[Path, Path]:
    """Writes the page of `evaluations` (those of `load_evaluations(run)`) to `out` (default
    RUN/report.md) and the chart beside it (the same name, .png); returns their paths."""
    from xhand_mjx.objects.figure import save_figure

    out = Path(run) / "report.md" if out is None else Path(out)
    chart = out.with_suffix(".png")
    save_figure(
        chart_figure(evaluations, f"{Path(run).name}: mean success beside the paper (She et al. 2024, YCB)"), chart
    )
    out.write_text(page(run, evaluations, chart.name))
    return out, chart
