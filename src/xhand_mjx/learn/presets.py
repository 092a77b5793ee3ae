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
    "gpu-dagger": Preset(
        about="Shadow on 8 train boxes and cylinders, 512 envs, DAgger (the expert labels every row, "
        "imitation weight 1) with half of each batch from the expert ring, 3-step returns, a shared point "
        "encoder, a success bonus of 300 on the terminal grasp reward: one GPU. Measured on an H200 "
        "(experiments/results/gpu_success_bonus_nvidia_h200.md): after 2800 updates (5 minutes, its program "
        "from the compilation cache) the greedy policy lifts 90.3% of 3 test objects x 24 poses (68.1% "
        "without the bonus; the expert 100%) and 47.3% of the 32 test objects (the expert 46.9%); one seed",
        options={
            "hand_names": "shadow",
            "objects": "cube_5,box_6x4x2,brick_10x6x4,box_12x8x3,soap_9x6x3,cylinder_r3_h10,cylinder_r4_h8,puck_r5_h4",
            "envs": 512,
            "points": 1024,
            "batch": 1024,
            "updates": 4,
            "buffer": 50000,
            "warmup": 100,
            "steps": 100000,
            "n_step": 3,
            "reward_scale": 0.01,
            "length_scale": 0.05,
            "critic_layer_norm": True,
            "imitation": 1.0,
            "save_every": 1000000,
        },
        sets=(
            "train.net.point_sharing=all",
            "train.expert_buffer=50000",
            "train.sac.init_alpha=0.0002",
            "train.expert_labels=true",
            "train.expert_fraction=0.5",
            "train.success_bonus=300",
        ),
    ),
}


# the learning issue's recipe: gpu-dagger's on the 71 built-in train objects
PRESETS["shadow"] = Preset(
    about="gpu-dagger's recipe on the 71 built-in train objects (Shadow, 512 envs, DAgger, a success bonus of "
    "300): one GPU. Measured on an H200 (experiments/results/gpu_train_set_nvidia_h200.md): 4136 updates in a "
    "7.2-minute run that compiled for 5.5 of them, then the greedy policy lifts 56.0% of the 32 test objects "
    "(the expert 46.9%); one seed. The package's shipped Shadow policy is that run. A warm 8-minute run "
    "(another seed, 14.8k updates: experiments/results/gpu_seeds_nvidia_h200.md) lifted 50.9%",
    options=PRESETS["gpu-dagger"].options | {"objects": "train"},
    sets=PRESETS["gpu-dagger"].sets,
)


def preset(name: str) -> Preset:
    """The preset of that name; KeyError naming the known ones."""
    if name not in PRESETS:
        raise KeyError(f"unknown preset {name!r}; known: {', '.join(sorted(PRESETS))}")
    return PRESETS[name]
