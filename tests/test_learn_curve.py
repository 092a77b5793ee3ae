"""The learning curve: success rates per window from the cumulative counts of log.jsonl."""

import json

import numpy as np
from PIL import Image

from xhand_mjx.learn.curve import plot_curve, read_log, window_success


def write_log(path, rows):
    path.write_text("".join(json.dumps(r) + "\n" for r in rows))


def row(step, updates, a_ep, a_ok, b_ep, b_ok, loss=1.0):
    return {
        "env_steps": step,
        "updates": updates,
        "critic_loss": loss,
        "actor_loss": -loss,
        "alpha": 0.02,
        "a/episodes": a_ep,
        "a/successes": a_ok,
        "b/episodes": b_ep,
        "b/successes": b_ok,
    }


def test_window_rates_come_from_the_episodes_that_ended_in_each_window(tmp_path):
    log = tmp_path / "run" / "log.jsonl"
    log.parent.mkdir()
    rows = [row(10, 0, 4, 1, 0, 0), row(20, 10, 4, 1, 5, 5), row(30, 20, 12, 7, 10, 5)]
    # a continued run repeats step 20 with what it counted then: the last line of a step is kept
    write_log(log, rows[:2] + [row(20, 10, 4, 1, 5, 5, loss=3.0), rows[2]])
    read = read_log(log)
    assert [r["env_steps"] for r in read] == [10, 20, 30] and read[1]["critic_loss"] == 3.0
    steps, rate, expert = window_success(read, "a")
    # hand a: 1 of 4 by step 10, none ended by 20 (window left out), 6 of 8 by 30
    np.testing.assert_array_equal(steps, [10, 30])
    np.testing.assert_allclose(rate, [0.25, 0.75])
    assert not expert.any()  # lines without the flag (older logs): the policy's
    steps, rate, _ = window_success(read, "b")
    np.testing.assert_array_equal(steps, [20, 30])
    np.testing.assert_allclose(rate, [1.0, 0.0])
    # windows the scripted expert played (warm-up, refill) are marked as such
    write_log(log, [rows[0] | {"expert": True}, rows[1], rows[2] | {"expert": True}])
    np.testing.assert_array_equal(window_success(read_log(log), "a")[2], [True, True])
    png = plot_curve(log, tmp_path / "curve.png", warmup=10)
    with Image.open(png) as im:
        assert im.size[0] > 400 and len(np.unique(np.asarray(im.convert("L")))) > 10  # drawn, not blank


def test_validation_lines_are_drawn_beside_the_training_success_only_when_logged(tmp_path):
    import matplotlib.pyplot as plt

    from xhand_mjx.learn.curve import curve_figure, read_validation

    log = tmp_path / "run" / "log.jsonl"
    log.parent.mkdir()
    training = [row(10, 0, 4, 1, 2, 1), row(20, 10, 8, 3, 6, 2), row(30, 20, 12, 7, 10, 5)]
    write_log(log, training)

    def labels(fig):
        return [line.get_label() for line in fig.axes[0].get_lines()]

    plain = curve_figure(log)
    assert labels(plain) == ["a", "b"] and read_validation(log) == []
    plt.close(plain)
    # validation lines share their step with a training line: each kind keeps its own
    checks = [
        {
            "env_steps": 20,
            "validation/success": 0.5,
            "validation/a/success": 0.25,
            "validation/b/success": 0.75,
            "validation/episodes": 12,
            "validation/seconds": 3.0,
        },
        {
            "env_steps": 30,
            "validation/success": 0.5,
            "validation/a/success": 0.5,
            "validation/b/success": 0.5,
            "validation/episodes": 12,
            "validation/seconds": 1.0,
        },
    ]
    write_log(log, training[:2] + checks[:1] + training[2:] + checks[1:])
    assert read_log(log) == training and read_validation(log) == checks
    fig = curve_figure(log)
    assert labels(fig) == ["a", "a (greedy, validation grid)", "b", "b (greedy, validation grid)"]
    a_train, a_valid = fig.axes[0].get_lines()[:2]
    np.testing.assert_array_equal(a_valid.get_xdata(), [20, 30])
    np.testing.assert_allclose(a_valid.get_ydata(), [0.25, 0.5])
    assert a_valid.get_color() == a_train.get_color() and a_valid.get_linestyle() != a_train.get_linestyle()
    plt.close(fig)
    # one hand: its validation is the overall "validation/success" (no per-hand entry is logged)
    one = [{k: v for k, v in r.items() if not k.startswith("b/")} for r in training]
    alone = [{k: v for k, v in c.items() if "/a/" not in k and "/b/" not in k} for c in checks]
    write_log(log, one + alone)
    fig = curve_figure(log)
    assert labels(fig) == ["a", "a (greedy, validation grid)"]
    np.testing.assert_allclose(fig.axes[0].get_lines()[1].get_ydata(), [0.5, 0.5])
    plt.close(fig)
    png = plot_curve(log, tmp_path / "curve.png", warmup=10)
    with Image.open(png) as im:
        assert im.size[0] > 400 and len(np.unique(np.asarray(im.convert("L")))) > 10
