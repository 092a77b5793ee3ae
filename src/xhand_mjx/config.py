"""The root of a run's settings: `RunConfig` composes the env's (`EnvConfig`) and the learner's
(`TrainConfig`), so that one dotted path names any setting, e.g. `env.physics.impratio` or
`train.sac.bc_weight`, in the CLI's `--set`, in the experiments and in Python:

    from xhand_mjx.config import RunConfig
    run = RunConfig().set("env.physics.substeps=9", "train.batch=512")
    run.changed()   # ['train.batch=512', 'env.physics.substeps=9']

Every default is the one the CLI uses (`xhand train` / `evaluate` start from `RunConfig()` and
their options), so the library, the CLI and the measurements run the same physics.
"""

from __future__ import annotations

import dataclasses

from xhand_mjx import overrides
from xhand_mjx.env.state import EnvConfig
from xhand_mjx.learn.train_state import TrainConfig


@dataclasses.dataclass(frozen=True)
class RunConfig:
    """A run's settings: `env` (what each hand's GraspEnv simulates and observes) and `train` (the
    train step: envs, replay, networks, SAC, the expert's recipe)."""

    env: EnvConfig = EnvConfig()
    train: TrainConfig = TrainConfig()

    def set(self, *items: str) -> RunConfig:
        """A copy with the "root.field...=value" overrides `items` applied in order (a later one
        wins; xhand_mjx.overrides reads the values); a bad one raises overrides.OverrideError."""
        return overrides.apply_all(self, items)

    def changed(self, default: RunConfig | None = None) -> list[str]:
        """The overrides that turn `default` (RunConfig()) into this config, train's first, in the
        syntax `set` reads: what a run changed."""
        default = RunConfig() if default is None else default
        return [f"train.{c}" for c in overrides.changed(self.train, default.train)] + [
            f"env.{c}" for c in overrides.changed(self.env, default.env)
        ]
