"""Named recipes of `xhand train --preset NAME`: the options and `--set` overrides of a run.

A preset fills in the train options that the command line leaves at their defaults (an option
given on the command line wins), and its `sets` come before the command line's own `--set`
items (so those win too). Each preset says what it is for and where its recipe was measured;
a recipe joins here only with a measurement behind it (experiments/results).
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Preset:
    about: str  # what it is for, and the measurement behind it
    options: dict  # `xhand train` options by their Python names (envs, batch, n_step, ...)
    sets: tuple[str, ...] = ()  # "--set" overrides (xhand_mjx.overrides), before the command line's


PRESETS = {
    "cpu-smoke": Preset(
        about="30 steps of the whole loop on a CPU (expert warm-up, SAC updates, a checkpoint and the policy "
        "files): shows that training runs, learns nothing; minutes, mostly compile",
        options={
            "hand_names": "shadow",
            "objects": "cube_5,cylinder_r3_h10",
            "envs": 4,
            "points": 128,
            "batch": 32,
            "updates": 1,
            "buffer": 2000,
            "steps": 30,
            "warmup": 10,
            "save_every": 30,
            "n_step": 3,
        },
        sets=("train.expert_buffer=2000", "train.net.point_sharing=all"),
    ),
}


def preset(name: str) -> Preset:
    """The preset of that name; KeyError naming the known ones."""
    if name not in PRESETS:
        raise KeyError(f"unknown preset {name!r}; known: {', '.join(sorted(PRESETS))}")
    return PRESETS[name]
