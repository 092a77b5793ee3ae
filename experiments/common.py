"""The helpers that several experiment scripts share, in one place.

A script of a room (experiments/bench/, probes/, ...) puts experiments/ on sys.path with one
line at its top and imports what it needs from here (`from common import timed`), so it runs
as `python experiments/<room>/<script>.py` from the repo root and from its own folder alike; no
script imports another script.

- `timed`: compile + first call, then seconds per call of a jitted function;
- `overridden`, `expert_config`: "key=value,..." settings of a config dataclass (through
  xhand_mjx.overrides), and the scripted expert's config from them;
- `synthetic_tokens`, `net_variant`, `update_setup`: the networks' inputs, a NetConfig variant
  and an SAC update's setup at given sizes, for the learning benchmarks and probes;
- `xla_flops`, `point_passes`: an update's flops as XLA counts them, and its per-point passes;
- `YCB`, `ycb_folder`, `ycb_meshes`, `ycb_settings`: the 25 YCB test objects (meshes outside the
  repo, XHAND_YCB_DIR, for the experiments only) and the preparation settings each gets.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from xhand_mjx import overrides
from xhand_mjx.env.actions import ACTION_DIM
from xhand_mjx.env.expert import ALLEGRO_EXPERT, CLAW_EXPERT, ExpertConfig, expert_for
from xhand_mjx.learn.networks import (
    N_COMPONENTS,
    POINT_CHANNELS,
    CriticEnsemble,
    NetConfig,
    Policy,
    Tokens,
    action_mask,
    sac_networks,
)
from xhand_mjx.learn.sac import Batch, Sac, SacConfig, SacState

# The YCB test objects' meshes: a folder outside the repo that the experiments' `--set ycb` reads,
# named by XHAND_YCB_DIR (the YCB models, one folder per object); nothing in the package or its
# tests reads them, and the scripts also take any folder of meshes instead.
YCB = Path(os.environ["XHAND_YCB_DIR"]) if os.environ.get("XHAND_YCB_DIR") else None


def ycb_folder() -> Path:
    """The YCB folder (XHAND_YCB_DIR); SystemExit naming the variable where it is unset."""
    if YCB is None:
        raise SystemExit("error: --set ycb reads the YCB meshes from XHAND_YCB_DIR; set it to their folder")
    return YCB


# The paper's YCB test table keeps the colored wood blocks although its box exceeds 1.5 dm^3.
YCB_KEEP = ("070-a_colored_wood_blocks",)
# Objects allowed more hulls than the settings' max_hulls. 073-g (a 30 cm assembly of duplo
# bricks, studs, wheels and a figure, 247 cm^3 in a 2.4 dm^3 box) does not fit in 64: its union is
# 1.27 x the mesh at 64 hulls, 1.22 at 80, 1.17 at 96, 1.14 at 112, and fits at 120 (4.6 min to
# prepare). A set that holds it pads every object to its hull count (env/core.py), so this is a
# setting of the reports, not of the library.
YCB_MAX_HULLS = {"073-g_lego_duplo": 128}


def ycb_meshes(folder: Path):
    """(meshes, skipped) of a mesh folder (objects.meshio.load_folder), YCB_KEEP kept in the YCB one."""
    from xhand_mjx.objects.meshio import load_folder

    return load_folder(folder, keep=YCB_KEEP if folder == YCB or folder.name == "ycb" else ())


def ycb_settings(settings, name: str, ceilings: dict | None = None):
    """The PrepareSettings of one object: `settings` with its hull ceiling (YCB_MAX_HULLS, or
    `ceilings`) where it has one."""
    ceilings = YCB_MAX_HULLS if ceilings is None else ceilings
    if name not in ceilings:
        return settings
    return dataclasses.replace(settings, decompose=dataclasses.replace(settings.decompose, max_hulls=ceilings[name]))


def train_step_arguments(parser) -> None:
    """The sizes of a small Shadow train step that the train-step benchmarks share: --hand,
    --objects, --envs, --points, --batch."""
    parser.add_argument("--hand", default="shadow")
    parser.add_argument("--objects", default="cube_5,box_6x4x2")
    parser.add_argument("--envs", type=int, default=16)
    parser.add_argument("--points", type=int, default=256)
    parser.add_argument("--batch", type=int, default=64)


def timed(fn, *args, repeats):
    """(compile + first run s, s per call over `repeats` calls, output) of jitted `fn`."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(repeats):
        out = fn(*args)
    jax.block_until_ready(out)
    return compile_s, (time.perf_counter() - t0) / repeats, out


def overridden(config, text: str):
    """`config` with the "key=value,..." overrides of `text` (xhand_mjx.overrides reads each value
    as the field's type; here a tuple's entries are separated by "-": point_mlp=64-128)."""
    for key, _, value in (kv.partition("=") for kv in text.split(",") if kv):
        tuple_field = isinstance(getattr(config, key, None), tuple)
        config = overrides.apply({"c": config}, f"c.{key}={value.replace('-', ',') if tuple_field else value}")["c"]
    return config


def expert_config(text: str, hand_name: str) -> ExpertConfig:
    """ExpertConfig from "key=value,..." overrides; a leading "claw" starts from CLAW_EXPERT,
    "allegro" from ALLEGRO_EXPERT; none at all: the hand's own (expert_for, what training and
    `xhand evaluate --expert` use)."""
    if not text:
        return expert_for(hand_name)
    head, _, rest = text.partition(",")
    starts = {"claw": CLAW_EXPERT, "allegro": ALLEGRO_EXPERT}
    return overridden(starts[head], rest) if head in starts else overridden(ExpertConfig(), text)


def synthetic_tokens(key, batch: int, n_points: int) -> Tokens:
    """A batch as the networks read it: random features, each point on a random component or
    invalid, every other row without its pinky (a 4-finger hand)."""
    k1, k2, k3, k4 = jax.random.split(key, 4)
    present = jnp.ones((batch, N_COMPONENTS), bool).at[1::2, 1].set(False)
    slot = jax.random.randint(k2, (batch, n_points), -1, N_COMPONENTS)
    slot = jnp.where(present[jnp.arange(batch)[:, None], jnp.maximum(slot, 0)], slot, -1)
    return Tokens(
        points=jax.random.normal(k1, (batch, n_points, POINT_CHANNELS)),
        point_slot=slot.astype(jnp.int32),
        keypoints=0.05 * jax.random.normal(k3, (batch, N_COMPONENTS, 2, 3)),
        present=present,
        up=jax.random.normal(k4, (batch, 3)),
    )


def net_variant(text: str) -> NetConfig:
    """NetConfig of "default" or "field=value+field=value" (`overridden` reads them)."""
    return NetConfig() if text == "default" else overridden(NetConfig(), text.replace("+", ","))


def update_setup(net: NetConfig, batch: int, n_points: int) -> tuple[Sac, SacState, Batch]:
    """The Sac of these networks (networks.sac_networks: point_sharing applies), its initial
    state and a synthetic batch of B rows with N points."""
    policy, critic = Policy(net), CriticEnsemble(net)
    sac = Sac(config=SacConfig(), **sac_networks(policy, critic))
    k = jax.random.split(jax.random.PRNGKey(0), 6)
    obs, next_obs = synthetic_tokens(k[0], batch, n_points), synthetic_tokens(k[1], batch, n_points)
    action = jax.random.uniform(k[2], (batch, ACTION_DIM), minval=-1, maxval=1) * action_mask(obs.present)
    rows = Batch(
        obs=obs,
        action=action,
        reward_g=jax.random.normal(k[3], (batch,)),
        reward_c=jax.random.normal(k[4], (batch, N_COMPONENTS)),
        done=jnp.zeros(batch),
        next_obs=next_obs,
    )
    return sac, sac.init(policy.init(k[5], obs), critic.init(k[5], obs, action)), rows


def xla_flops(fn, *args) -> float:
    """Floating-point operations of one call of jitted `fn`, as XLA counts the compiled program."""
    cost = fn.lower(*args).compile().cost_analysis()
    if isinstance(cost, list | tuple):  # older jax: one dict per program
        cost = cost[0] if cost else None
    return float(cost.get("flops", float("nan"))) if cost else float("nan")


def point_passes(fn, args, batch: int, n_points: int, net: NetConfig) -> tuple[int, int]:
    """(forward, backward) passes of a per-point MLP over the B x N points in the jaxpr of
    fn(*args): matmuls whose output is (..., B, N, last width), and matmuls of the last layer's
    weight gradient (its kernel, either way round, over no point axes) that read a (..., B, N, .)
    array; a vmapped
    ensemble's matmul counts once per member. Counted before XLA's optimisation, which could
    merge identical passes (the networks here have none)."""
    last, kernel = net.point_mlp[-1], sorted(net.point_mlp[-2:])
    forward = backward = 0

    def walk(jaxpr):
        nonlocal forward, backward
        for eqn in jaxpr.eqns:
            if eqn.primitive.name == "dot_general":
                shape = tuple(eqn.outvars[0].aval.shape)
                if shape[-3:] == (batch, n_points, last):
                    forward += math.prod(shape[:-3])
                elif (
                    sorted(shape[-2:]) == kernel
                    and shape[-3:-1] != (batch, n_points)
                    and any(tuple(v.aval.shape[-3:-1]) == (batch, n_points) for v in eqn.invars)
                ):
                    backward += math.prod(shape[:-2])
            for value in eqn.params.values():
                for sub in value if isinstance(value, list | tuple) else (value,):
                    inner = getattr(sub, "jaxpr", sub)  # a ClosedJaxpr's Jaxpr, or a Jaxpr
                    if hasattr(inner, "eqns"):
                        walk(inner)

    walk(jax.make_jaxpr(fn)(*args).jaxpr)
    return forward, backward
