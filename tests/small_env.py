"""The small env that test_env_lift.py and test_env_step.py share (conftest's `small_env`).

The test-written URDF hand (tests/urdf_hand.py: three fingers, 7 actuators, fast to compile), a
2 cm cube and the box of test_env_core, E = 3 envs, 128 IBS points; its step limit is 4, its Q1
capacity 1 and its lift test phases short (3 + 3 + 6 + 3 decision steps), so truncation, the Q1
deferral and a whole lift test show within a few steps. One config and one call form (`init`,
`step` below) for both files: their env init and step are one program each, which the second
file reuses (on the same worker) or loads from the persistent compilation cache.
"""

import dataclasses

import jax
import jax.numpy as jnp
import trimesh
from test_env_core import made_object

from xhand_mjx.env import lift
from xhand_mjx.env.core import GraspEnv
from xhand_mjx.env.rewards import RewardConfig
from xhand_mjx.env.scene import PhysicsConfig
from xhand_mjx.env.state import EnvConfig
from xhand_mjx.geometry.ibs import IbsConfig

E = 3  # envs in every batch: one compile of init and step serves all tests
CFG = EnvConfig(
    ibs=IbsConfig(n_points=128, max_cells=1024),
    rewards=RewardConfig(max_steps=4),
    lift=lift.LiftConfig(
        q1_capacity=1, close_seconds=0.125, squeeze_seconds=0.125, lift_seconds=0.25, hold_seconds=0.125
    ),
)


def make_env(hand, physics: PhysicsConfig | None = None) -> GraspEnv:
    """The small env; `physics` replaces CFG's (test_env_warp: the same env on MJX's Warp backend)."""
    objects = [
        made_object("cube2", trimesh.creation.box((0.02, 0.02, 0.02))),
        made_object("box", trimesh.creation.box((0.06, 0.04, 0.05))),
    ]
    return GraspEnv(hand, objects, CFG if physics is None else dataclasses.replace(CFG, physics=physics))


def step(env: GraspEnv):
    """The env's compiled step, its state and actions committed to the device as jit outputs
    (and evaluate's) are: JAX compiles anew for uncommitted arrays made outside jit, so one
    compile serves every call."""
    device = jax.devices()[0]
    return lambda lib, state, action: env.jit_step(lib, *jax.device_put((state, action), device))


def init(env: GraspEnv):
    """The env's compiled init, always called with (E,) latitudes and longitudes (one compile)."""
    return lambda lib, key, obj, lat, lon, joint_noise: env.jit_init(
        lib,
        key,
        obj,
        jnp.broadcast_to(jnp.asarray(lat, jnp.float32), (E,)),
        jnp.broadcast_to(jnp.asarray(lon, jnp.float32), (E,)),
        joint_noise=joint_noise,
    )
