"""`xhand evaluate`'s json beside its table, and `xhand report` reading it: no env is built.

The evaluation results are made by hand (an analytic case with every outcome in it) and handed
to the command in place of the batch evaluation, so the tests check what is written and read,
not the physics."""

import json
import types

import numpy as np
import pytest
from PIL import Image
from test_cli_bad_input import refused
from typer.testing import CliRunner

from xhand_mjx import cli, report
from xhand_mjx.env import core
from xhand_mjx.env import evaluate as evaluation
from xhand_mjx.env.evaluate import DROPPED, LIFTED, NEVER_STOPPED, OUTCOMES, UNSTABLE, EvalResult
from xhand_mjx.env.poses import grid_angles

POSES = [0, 5, 9, 20]  # grid indices given to --poses


# An episode's flags (success, stopped, truncated, unstable) by a letter: lifted, dropped after
# a stop, never stopped (the step limit), unstable after a stop, unstable before any stop.
FLAGS = {
    "L": (True, True, False, False),
    "D": (False, True, False, False),
    "N": (False, False, True, False),
    "U": (False, True, False, True),
    "u": (False, False, False, True),
}
PATTERNS = ("LDNU", "LLuD", "LDNN")  # per object, per pose of POSES


def made_result(names=("cube_5", "mug", "bowl"), shift=0) -> EvalResult:
    """len(names) objects x 4 poses with the flags of PATTERNS (each rolled by `shift` poses),
    distinct Q1 for the stopped episodes and distinct lengths."""
    b, p = len(names), len(POSES)
    rows = [pattern[shift:] + pattern[:shift] for pattern in PATTERNS[:b]]
    flags = np.array([[FLAGS[c] for c in row] for row in rows])  # (b, p, 4)
    latitude, longitude = grid_angles()
    return EvalResult(
        names=tuple(names),
        latitude=latitude[POSES],
        longitude=longitude[POSES],
        success=flags[..., 0],
        stopped=flags[..., 1],
        truncated=flags[..., 2],
        unstable=flags[..., 3],
        q1=np.where(flags[..., 1], 0.01 * (1 + np.arange(b * p).reshape(b, p)), 0.0),
        length=10 + np.arange(b * p).reshape(b, p) + 5 * shift,
        raised=np.arange(b * p).reshape(b, p) % 3 == 0,
        decision_steps=77,
    )


def test_outcomes_follow_the_flags_one_per_episode():
    result = made_result()
    code = result.outcome()
    assert code[0].tolist() == [LIFTED, DROPPED, NEVER_STOPPED, UNSTABLE]  # unstable after a stop: not dropped
    assert code[1].tolist() == [LIFTED, LIFTED, UNSTABLE, DROPPED]  # unstable unstopped: not never stopped
    assert code[2].tolist() == [LIFTED, DROPPED, NEVER_STOPPED, NEVER_STOPPED]
    counts = result.outcome_counts()
    assert counts.shape == (3, len(OUTCOMES))
    assert counts.sum(axis=1).tolist() == [len(POSES)] * 3 and counts.sum() == result.success.size
    assert counts[:, LIFTED].tolist() == result.success.sum(axis=1).tolist() == [1, 2, 1]
    assert counts[:, UNSTABLE].tolist() == result.unstable.sum(axis=1).tolist() == [1, 1, 0]


def test_record_survives_json_with_every_episode():
    result = made_result()
    record = json.loads(json.dumps(result.record()))
    assert record["format"] == evaluation.RECORD_FORMAT and record["decision_steps"] == 77
    np.testing.assert_allclose(record["latitude_deg"], np.degrees(result.latitude), rtol=1e-6)
    np.testing.assert_allclose(record["longitude_deg"], np.degrees(result.longitude), rtol=1e-6)
    assert [o["name"] for o in record["objects"]] == list(result.names)
    for i, o in enumerate(record["objects"]):
        poses = o["poses"]
        for flag in ("success", "stopped", "truncated", "unstable", "raised"):
            assert poses[flag] == getattr(result, flag)[i].tolist(), flag
        np.testing.assert_allclose(poses["q1"], result.q1[i], rtol=1e-6)
        assert poses["length"] == result.length[i].tolist()
        assert poses["outcome"] == [OUTCOMES[k] for k in result.outcome()[i]]
        assert o["outcomes"] == {k: poses["outcome"].count(k) for k in OUTCOMES}
        assert sum(o["outcomes"].values()) == o["episodes"] == len(POSES)
        assert o["success"] == pytest.approx(np.mean(poses["success"]))
        assert o["q1"] == pytest.approx(np.mean([q for q, s in zip(poses["q1"], poses["stopped"]) if s]))
        assert o["length"] == pytest.approx(np.mean(poses["length"]))
        assert o["stopped"] == sum(poses["stopped"]) and o["raised"] == sum(poses["raised"])


@pytest.fixture
def evaluated(tmp_path, monkeypatch):
    """`evaluate(hand, result)` runs `xhand evaluate --expert --hand HAND --out RUN --poses ...`
    with `result` in place of the batch evaluation; returns the run folder."""
    run = tmp_path / "run"

    def evaluate(hand: str, result: EvalResult, seed: int = 0):
        def batch(env, policy, params, key, latitude, longitude, **kwargs):
            np.testing.assert_allclose(latitude, result.latitude)  # the poses picked reach the evaluation
            return result

        monkeypatch.setattr(evaluation, "evaluate", batch)
        monkeypatch.setattr(core, "GraspEnv", lambda hand, objects, config: types.SimpleNamespace(config=config))
        monkeypatch.setattr(
            cli.loaders, "prepared_objects", lambda objects: [types.SimpleNamespace(name=n) for n in result.names]
        )
        poses = ",".join(map(str, POSES))
        args = ["evaluate", "--expert", "--hand", hand, "--out", str(run), "--poses", poses, "--seed", str(seed)]
        outcome = CliRunner().invoke(cli.app, [*args, "--points", "64"])
        assert outcome.exit_code == 0, (outcome.output, outcome.exception)
        return run

    return evaluate


def test_evaluate_writes_its_json_beside_the_table(evaluated):
    result = made_result()
    run = evaluated("shadow", result, seed=3)
    table = run / "eval_shadow_expert_test_poses.md"
    record = json.loads(table.with_suffix(".json").read_text())
    assert table.read_text().strip() == result.table(record["title"]).strip()
    assert record["hand"] == "shadow" and record["label"] == "expert" and record["seed"] == 3
    assert record["object_set"] == record["object_set_tag"] == "test" and record["poses"] == POSES
    assert record["points"] == 64
    assert {k: v for k, v in record.items() if k in result.record()} == json.loads(json.dumps(result.record()))


def summary_rows(page: str) -> dict:
    """hand -> the summary table's cells of that hand's row."""
    lines = page.split("## ")[0].splitlines()
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in lines if line.startswith("| ")]
    header = rows[0]
    return {r[0]: dict(zip(header, r, strict=True)) for r in rows[1:]}


def test_report_numbers_are_the_means_of_the_json_and_the_chart_is_a_png(evaluated):
    run = evaluated("shadow", made_result())
    evaluated("allegro", made_result(("cube_5", "mug"), shift=1))
    outcome = CliRunner().invoke(cli.app, ["report", "--run", str(run)])
    assert outcome.exit_code == 0, (outcome.output, outcome.exception)
    page = (run / "report.md").read_text()
    rows = summary_rows(page)
    assert list(rows) == ["shadow", "allegro"]  # the paper's order
    for hand, row in rows.items():
        record = json.loads((run / f"eval_{hand}_expert_test_poses.json").read_text())
        poses = [o["poses"] for o in record["objects"]]
        success = np.mean([np.mean(p["success"]) for p in poses])  # per object, then over objects
        q1 = [q for p in poses for q, s in zip(p["q1"], p["stopped"], strict=True) if s]
        outcomes = [k for p in poses for k in p["outcome"]]
        assert row["success"] == f"{success:.1%}"
        assert row["paper (YCB)"] == f"{report.PAPER_YCB_SUCCESS[hand]:.1%}"
        assert row["Q1 (stopped)"] == f"{np.mean(q1):.3f}"
        assert row["length"] == f"{np.mean([n for p in poses for n in p['length']]):.0f}"
        assert row["episodes"] == f"{len(poses)} x {len(POSES)}"
        for key, title in report.FAILURES:
            assert row[title] == str(outcomes.count(key)), title
        section = page.split(f"## {hand}, expert, test, {len(POSES)} poses")[1].split("## ")[0]
        for o, p in zip(record["objects"], poses, strict=True):
            line = next(x for x in section.splitlines() if x.startswith(f"| {o['name']} |"))
            assert line.split("|")[2].strip() == f"{np.mean(p['success']):.1%}"
    assert "71.7%" in page and "54.9%" in page and "(report.png)" in page
    png = run / "report.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with Image.open(png) as image:
        image.verify()
    with Image.open(png) as image:
        assert image.format == "PNG" and image.width > 100 and image.height > 100


def test_report_out_elsewhere(evaluated, tmp_path):
    run = evaluated("rutgers", made_result())
    out = tmp_path / "pages" / "rutgers.md"
    outcome = CliRunner().invoke(cli.app, ["report", "--run", str(run), "--out", str(out)])
    assert outcome.exit_code == 0, (outcome.output, outcome.exception)
    assert "54.8%" in out.read_text() and out.with_suffix(".png").is_file()
    assert not (run / "report.md").exists()


def test_report_refuses_a_folder_without_evaluations_naming_the_command(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    line = refused("report", "--run", empty)
    assert "no evaluation files" in line and "xhand evaluate --run" in line and str(empty) in line
    assert not (empty / "report.md").exists() and not (empty / "report.png").exists()
    assert "no such folder" in refused("report", "--run", tmp_path / "missing")
    (empty / "eval_shadow_learned_test.md").write_text("| object |\n")
    assert "older xhand evaluate" in refused("report", "--run", empty)
    broken = empty / "eval_shadow_learned_test.json"
    broken.write_text("{not json")
    assert broken.name in refused("report", "--run", empty)
    broken.write_text(json.dumps({"format": evaluation.RECORD_FORMAT, "hand": "shadow"}))
    assert "lacks label" in refused("report", "--run", empty)
    assert ".md file" in refused("report", "--run", empty, "--out", tmp_path / "page.txt")


def test_the_papers_per_object_rows_give_its_printed_means_and_a_column_on_ycb_objects(tmp_path):
    """The per-object YCB rows average to the means the paper prints (71.7 / 65.2 / 65.2 / 54.8 /
    54.9), and an object table of YCB names gets the paper's column for that hand."""
    printed = {"shadow": 0.717, "schunk": 0.652, "mano": 0.652, "rutgers": 0.548, "allegro": 0.549}
    assert len(report.PAPER_YCB_PER_OBJECT) == 25
    for hand, mean in printed.items():
        assert report.PAPER_YCB_SUCCESS[hand] == pytest.approx(mean, abs=5e-4), hand
    names = ("037_scissors", "061_foam_brick", "cube_5")  # two of the paper's, one not
    record = {"hand": "allegro", "label": "expert", "object_set_tag": "x", "poses": POSES}
    record |= made_result(names).record()
    lines = report.object_table(report.Evaluation(tmp_path / "eval.json", record))
    assert "paper" in lines[0]
    assert lines[2].startswith("| 037_scissors |") and " 12.0% |" in lines[2]  # Allegro's scissors
    assert " – |" in lines[4]  # cube_5: not in the paper
    assert f" {(0.12 + 0.79) / 2:.1%} |" in lines[-1]  # the mean over the paper's objects only
    plain = made_result(("cube_5", "mug")).record() | {k: record[k] for k in ("hand", "label", "object_set_tag")}
    assert "paper" not in report.object_table(report.Evaluation(tmp_path / "e.json", plain | {"poses": POSES}))[0]
