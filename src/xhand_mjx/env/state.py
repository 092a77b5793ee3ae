"""The env's configuration (`EnvConfig`) and the pytrees its pure functions pass: the object
library on the device (`Library`), the per-env state between decision steps (`EnvState`) and
what the policy sees (`Obs`)."""

from __future__ import annotations

import dataclasses

import flax.struct
import jax

from xhand_mjx.env.actions import ActionConfig
from xhand_mjx.env.lift import LiftConfig
from xhand_mjx.env.rewards import RewardConfig
from xhand_mjx.env.scene import PhysicsConfig
from xhand_mjx.geometry.ibs import IbsConfig
from xhand_mjx.mjx_import import mjx


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    physics: PhysicsConfig = PhysicsConfig()
    # N = 1024 points by default (the paper used 4096): the policy's point encoders cost
    # scales with N; the counts the rewards read come from all cells whatever N is. Coarse to
    # fine over 1536 blocks: the IBS of a decision step at 0.39x on an H200 at 4096 envs
    # (experiments/results/fast_defaults_nvidia_h200.md), the cells found within 0.1% of the
    # dense pass's (experiments/results/bench_geometry_cpu_blocks.md).
    ibs: IbsConfig = IbsConfig(n_points=1024, max_cells=2048, blocks=1536)
    actions: ActionConfig = ActionConfig()
    rewards: RewardConfig = RewardConfig()
    lift: LiftConfig = LiftConfig()
    raise_step: float = 0.005  # m, start poses in penetration rise in steps of this ...
    raise_max: float = 0.30  # ... up to this
    clearance: float = 0.002  # m, wanted gap between the start pose and the scene
    surface_samples: int = 512  # object surface points for the start-pose clearance test
    settle_seconds: float = 0.6  # the object drops onto the floor before any episode
    max_speed: float = 50.0  # m/s or rad/s: a joint or body faster than this has exploded
    max_drift: float = 1.5  # m: an object this far from its start has left the scene


def train_env_config(points: int = 1024, physics: PhysicsConfig | None = None) -> EnvConfig:
    """The env config of `xhand train` and `xhand evaluate`: the defaults with N = `points` IBS
    points (the cell capacity at least N), under the default physics (PhysicsConfig()) or the
    given `physics` (a run's record)."""
    cfg = EnvConfig() if physics is None else EnvConfig(physics=physics)
    return dataclasses.replace(
        cfg, ibs=dataclasses.replace(cfg.ibs, n_points=points, max_cells=max(points, cfg.ibs.max_cells))
    )


@flax.struct.dataclass
class Library:
    """Device arrays of the object library (leading axis B = objects)."""

    model: mjx.Model  # scene model with per-object leaves (env.scene)
    sdf: object  # SdfGrid library (objects.sdf.grid_library)
    settled_qpos: jax.Array  # (B, 7) object free-joint pose after settling, re-centred at x = y = 0
    surface: jax.Array  # (B, S, 3) object-frame surface samples (start-pose clearance)


@flax.struct.dataclass
class EnvState:
    """Per-env state between decision steps (leading axis = envs)."""

    data: object  # mjx.Data
    obj: jax.Array  # (E,) object index into the library
    steps: jax.Array  # (E,) decision steps taken this episode
    key: jax.Array  # (E, 2) per-env PRNG keys
    obj_start: jax.Array  # (E, 3) the object's position at the episode start
    raised: jax.Array  # (E,) the start pose was raised clear of the scene
    # the lift test (env.lift)
    phase: jax.Array  # (E,) int: lift.REACH .. lift.DONE
    phase_steps: jax.Array  # (E,) decision steps spent in the current phase
    stopped: jax.Array  # (E, nu) bool: flexion joints stopped by a contact while closing
    contact_joint: jax.Array  # (E, nu) bool: joints of links that touched the object
    q1: jax.Array  # (E,) Q1 of the hand pose at the stop (0 until computed)
    lift_z0: jax.Array  # (E,) the object's height when the lift began
    length: jax.Array  # (E,) decision steps of the policy's episode (set at the stop)
    success: jax.Array  # (E,) bool: the lift test succeeded (set when it ends)


@flax.struct.dataclass
class Obs:
    """What the policy sees (per env; palm frame, metres)."""

    ibs: object  # geometry.ibs.Ibs
    keypoints: jax.Array  # (2 + 2 * 5, 3) palm root, palm centre, (middle, tip) per finger slot
    keypoint_mask: jax.Array  # (12,) False for absent fingers
    joints: jax.Array  # (nu,) actuated joint angles, rad
    up: jax.Array  # (3,) world up in the palm frame
