"""Export a trained policy for use outside JAX: safetensors files plus one config.json.

An export folder holds

- `actor.safetensors`: the actor's parameters (learn.networks.Policy), one tensor per Flax
  leaf, named by its path in the parameter tree joined with "/" (e.g.
  `params/TokenEncoder_0/Dense_0/kernel`), in Flax's layout (a Dense kernel is (in, out));
- `adapter_<hand>.safetensors` for each hand with a learned adapter (learn.adapter.Adapter),
  named the same way;
- `config.json`: what rebuilds the networks: the format version, the NetConfig fields, the
  token and action layouts, the run's hands, its IBS points N, and per learned adapter its file,
  actuator count, joint range and AdapterConfig (the range is the hand's, not a parameter, so
  it is written here).

Only numpy and safetensors are needed to write one (the `[torch]` extra installs both);
`xhand_mjx.torch_policy` reads it back as a PyTorch module.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import jax
import numpy as np
from safetensors.numpy import save_file

from xhand_mjx.env.actions import ACTION_DIM, FINGER_SLOTS
from xhand_mjx.geometry.hand_distance import SLOTS
from xhand_mjx.learn import adapter as adapter_module
from xhand_mjx.learn import networks
from xhand_mjx.learn.checkpoint import CheckpointError, load_policy, param_shapes

EXPORT_FORMAT = 1  # bump when the files or config.json change meaning
ACTOR_FILE = "actor.safetensors"


def flatten_params(tree) -> dict[str, np.ndarray]:
    """{"a/b/c": array} of a Flax parameter tree (nested dicts), float32 arrays made contiguous
    for safetensors."""
    flat = {}
    for path, leaf in jax.tree_util.tree_flatten_with_path(jax.device_get(tree))[0]:
        name = "/".join(str(getattr(k, "key", k)) for k in path)
        flat[name] = np.ascontiguousarray(np.asarray(leaf, np.float32))
    return flat


def action_layout() -> dict:
    """Where each part of the action (and of mean / log_std) lies: [start, stop) of the wrist,
    each finger's six keypoint entries and the stop value."""
    fingers = {
        slot: [
            networks.WRIST + i * networks.KEYPOINT_ACTIONS,
            networks.WRIST + (i + 1) * networks.KEYPOINT_ACTIONS,
        ]
        for i, slot in enumerate(FINGER_SLOTS)
    }
    return {
        "dim": ACTION_DIM,
        "wrist": [0, networks.WRIST],
        "fingers": fingers,
        "finger_entries": ["middle dx", "middle dy", "middle dz", "tip dx", "tip dy", "tip dz"],
        "stop": [networks.STOP, ACTION_DIM],
        "log_std_range": [networks.LOG_STD_MIN, networks.LOG_STD_MAX],
    }


def joint_range(hand) -> tuple[list[float], list[float]]:
    """(lo, hi) of a hand's actuators as the learned adapter reads them (float32 values, as
    learn.adapter.HandKinematics has them)."""
    lo, hi = np.asarray(hand.model.actuator_ctrlrange, np.float32).T
    return lo.tolist(), hi.tolist()


def _file_name(hand: str, taken: set) -> str:
    """adapter_<hand>.safetensors, the name made file-safe (a saved hand's name is a path) and
    unique in the folder."""
    base = "adapter_" + re.sub(r"[^A-Za-z0-9_-]+", "_", Path(hand).stem or hand)
    name, i = base, 1
    while name in taken:
        name, i = f"{base}_{i}", i + 1
    taken.add(name)
    return name + ".safetensors"


def export_policy(
    out_folder: Path,
    net: networks.NetConfig,
    actor,
    adapters: dict | None = None,
    adapter_config: adapter_module.AdapterConfig | None = None,
    joint_ranges: dict | None = None,
    meta: dict | None = None,
) -> list[Path]:
    """Writes an export folder (module docstring) from parameter trees: `actor` (Policy(net)'s),
    `adapters` {hand: Adapter parameters} with `joint_ranges` {hand: (lo, hi)} for each, and
    `meta` (hands, points, env_steps, ...) copied into config.json. Returns the files written,
    config.json last."""
    adapters = adapters or {}
    adapter_config = adapter_config or adapter_module.AdapterConfig()
    joint_ranges = joint_ranges or {}
    if set(adapters) - set(joint_ranges):
        raise ValueError(f"no joint range given for the adapters of {sorted(set(adapters) - set(joint_ranges))}")
    out = Path(out_folder)
    out.mkdir(parents=True, exist_ok=True)
    save_file(flatten_params(actor), str(out / ACTOR_FILE), metadata={"format": str(EXPORT_FORMAT)})
    written = [out / ACTOR_FILE]
    taken: set = set()
    learned = {}
    for hand in sorted(adapters):
        lo, hi = joint_ranges[hand]
        file = _file_name(hand, taken)
        save_file(flatten_params(adapters[hand]), str(out / file), metadata={"format": str(EXPORT_FORMAT)})
        written.append(out / file)
        learned[hand] = {
            "file": file,
            "nu": len(lo),
            "lo": list(lo),
            "hi": list(hi),
            "config": dataclasses.asdict(adapter_config),
            "length": adapter_module.LENGTH,
        }
    config = (meta or {}) | {
        "format": EXPORT_FORMAT,
        "net": dataclasses.asdict(net),
        "actor": ACTOR_FILE,
        "tokens": {
            "components": list(SLOTS),
            "point_channels": networks.POINT_CHANNELS,
            "length_channels": list(networks.LENGTH_CHANNELS),
        },
        "action": action_layout(),
        "learned_adapters": learned,
    }
    path = out / "config.json"
    path.write_text(json.dumps(config, indent=1, sort_keys=True) + "\n")
    return written + [path]


def export_run(run_folder: Path, out_folder: Path, load_hand=None) -> list[Path]:
    """Exports the trained policy of an `xhand train` / `xhand transfer` run folder (its
    policy.json and policy.msgpack) to `out_folder`; returns the files written (export_policy).
    CheckpointError (learn.checkpoint) for a folder without a readable policy, or a learned
    adapter whose hand cannot be loaded or does not fit it. `load_hand(name)` gives a hand by
    the name the run used (default: xhand_mjx.hands.load); the adapters need their joint range."""
    from xhand_mjx import hands

    load_hand = load_hand or hands.load
    saved = load_policy(run_folder)
    ranges = {}
    for name, params in saved.adapters.items():
        try:
            hand = load_hand(name)
        except (hands.HandError, OSError) as e:
            raise CheckpointError(
                f"{run_folder} has a learned adapter for hand {name!r}, which cannot be "
                f"loaded to read its joint range: {e}"
            ) from None
        ranges[name] = joint_range(hand)
        shaped = adapter_module.Adapter(
            nu=hand.model.nu,
            lo=tuple(ranges[name][0]),
            hi=tuple(ranges[name][1]),
            config=saved.adapter_config,
        )
        want = jax.eval_shape(lambda a=shaped: adapter_module.init_adapter(a, jax.random.PRNGKey(0)))
        if param_shapes(params) != param_shapes(want):
            raise CheckpointError(
                f"the learned adapter of {name} in {run_folder} does not fit that hand ({hand.model.nu} actuators)"
            )
    meta = {
        "hands": list(saved.hands),
        "points": saved.points,
        "env_steps": saved.env_steps,
        "source": str(Path(run_folder).resolve()),
    }
    return export_policy(out_folder, saved.net, saved.actor, saved.adapters, saved.adapter_config, ranges, meta)
