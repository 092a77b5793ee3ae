"""Save and restore a training state with orbax, so that one run continues across processes.

A run folder holds `checkpoints/<env steps>/` (the TrainState pytree, or with learn.fitting.fit's
`portable` only its portable part, in orbax's standard format; `checkpoints/<env steps>.json`
says which) and `run.json` (what the run is: format version, hands, objects, configs as text). A restore
checks run.json against the run asking for it, so a checkpoint of another run or another
version of this code fails with a message instead of a shape error deep in orbax.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import jax
import numpy as np
import orbax.checkpoint as ocp

if TYPE_CHECKING:
    from xhand_mjx.learn.adapter import AdapterConfig
    from xhand_mjx.learn.networks import NetConfig

FORMAT = 1  # bump when TrainState's layout changes


class CheckpointError(ValueError):
    pass


def _steps_dirs(folder: Path) -> list[Path]:
    root = Path(folder) / "checkpoints"
    if not root.is_dir():
        return []
    return sorted((p for p in root.iterdir() if p.name.isdigit()), key=lambda p: int(p.name))


def latest(folder: Path) -> Path | None:
    """The newest checkpoint of a run folder, or None."""
    dirs = _steps_dirs(folder)
    return dirs[-1] if dirs else None


def write_run(folder: Path, run: dict) -> None:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "run.json").write_text(json.dumps({"format": FORMAT} | run, indent=1, sort_keys=True) + "\n")


def check_run(folder: Path, run: dict) -> None:
    """Raises CheckpointError unless the folder's run.json describes this run (format included)."""
    path = Path(folder) / "run.json"
    if not path.is_file():
        raise CheckpointError(f"{path} is missing: {folder} is not a run folder of xhand train")
    have = json.loads(path.read_text())
    if have.get("format") != FORMAT:
        raise CheckpointError(
            f"{folder} was written by checkpoint format {have.get('format')!r}, this code "
            f"reads {FORMAT}: start a new run folder (or use the version that wrote it)"
        )
    want = {"format": FORMAT} | json.loads(json.dumps(run))
    diff = sorted(k for k in set(have) | set(want) if have.get(k) != want.get(k))
    if diff:
        raise CheckpointError(
            f"{folder} holds another run: {', '.join(diff)} differ "
            f"(saved {[have.get(k) for k in diff]}, asked {[want.get(k) for k in diff]})"
        )


def _leaves(state) -> dict:
    """The state's leaves by index, without the empty ones (orbax cannot write zero-size arrays;
    mjx.Data has some, e.g. `act` of a model without activations)."""
    return {str(i): x for i, x in enumerate(jax.tree.leaves(state)) if np.size(x) > 0}


def save(folder: Path, state, steps: int, keep: int = 2, portable: bool = False) -> Path:
    """Writes the state as checkpoints/<steps>/ and keeps the newest `keep` checkpoints.
    `portable`: the state is a part of the training state (learn.fitting.portable_part); marked so."""
    path = (Path(folder) / "checkpoints" / str(int(steps))).absolute()
    leaves = _leaves(jax.device_get(state))
    # what it holds, written first: a save cut short leaves no checkpoints/<steps>/ (orbax
    # renames its temporary folder last), so a folder never lacks its marker
    _contents(path).parent.mkdir(parents=True, exist_ok=True)
    _contents(path).write_text(json.dumps({"portable": portable}) + "\n")
    with ocp.StandardCheckpointer() as ckpt:
        ckpt.save(path, {"leaves": leaves, "count": np.int64(len(jax.tree.leaves(state)))}, force=True)
    # then the size of every file it wrote, so that a damaged copy (a truncated file, one
    # missing) is refused by `verify` before orbax reads it (orbax's own failure there ends in
    # tracebacks from its worker threads)
    _contents(path).write_text(json.dumps({"portable": portable, "files": _file_sizes(path)}) + "\n")
    for old in _steps_dirs(folder)[:-keep]:
        _remove(old)
        _contents(old).unlink(missing_ok=True)
    return path


def _contents(path: Path) -> Path:
    """checkpoints/<steps>.json beside checkpoints/<steps>/: which part of the state it holds."""
    return Path(path).with_name(f"{Path(path).name}.json")


def _file_sizes(path: Path) -> dict:
    """{file path relative to the checkpoint folder: bytes} of every file under it."""
    return {str(f.relative_to(path)): f.stat().st_size for f in sorted(Path(path).rglob("*")) if f.is_file()}


def verify(path: Path) -> None:
    """Raises CheckpointError if a file the checkpoint at `path` was saved with is missing or
    has another size now (a checkpoint written before sizes were recorded is not checked)."""
    marker = _contents(path)
    saved = json.loads(marker.read_text()).get("files") if marker.is_file() else None
    if not saved:
        return
    have = _file_sizes(path)
    for name, size in saved.items():
        if have.get(name) != size:
            now = "is missing" if name not in have else f"is {have[name]} bytes, {size} when saved"
            older = [p.name for p in _steps_dirs(Path(path).parent.parent) if p.name != Path(path).name]
            hint = (
                f"; delete {path} and {marker.name} beside it to continue from checkpoint {older[-1]}"
                if older
                else "; delete it (and run.json) to start the run afresh"
            )
            raise CheckpointError(f"checkpoint {path} is damaged: its file {name} {now}{hint}")


def is_portable(path: Path) -> bool:
    """Whether the checkpoint at `path` holds the portable part of a state only (a checkpoint
    without the marker, as written before portable ones existed, holds the whole state)."""
    marker = _contents(path)
    return marker.is_file() and bool(json.loads(marker.read_text()).get("portable"))


def restore(path: Path, like):
    """The state saved at `path`, with the structure, shapes and dtypes of `like` (a freshly
    initialised state of the same run)."""
    verify(path)
    flat, treedef = jax.tree.flatten(like)
    wanted = {
        "leaves": {k: jax.ShapeDtypeStruct(np.shape(x), x.dtype) for k, x in _leaves(like).items()},
        "count": jax.ShapeDtypeStruct((), np.int64),
    }
    try:
        with ocp.StandardCheckpointer() as ckpt:
            restored = ckpt.restore(Path(path).absolute(), wanted)
    except (ValueError, KeyError, FileNotFoundError, TypeError) as e:
        raise CheckpointError(f"cannot restore {path} into this run's state: {e}") from None
    if int(restored["count"]) != len(flat):
        raise CheckpointError(f"{path} holds a state of {int(restored['count'])} arrays, this run's has {len(flat)}")
    leaves = [
        jax.numpy.asarray(restored["leaves"][str(i)], x.dtype) if str(i) in restored["leaves"] else x
        for i, x in enumerate(flat)
    ]
    # committed to the device like a jitted step's outputs (else the next step compiles again)
    return jax.device_put(jax.tree.unflatten(treedef, leaves), jax.devices()[0])


# --- the trained policy alone: what evaluation and export read ----------------------------------

POLICY_FORMAT = 1  # bump when the policy networks' parameters change layout
# Largest |parameter| a loaded policy may hold: trained weights stay far below it, while random
# bytes in policy.msgpack decode to values up to 1e38.
MAX_PARAMETER = 1e6


def save_policy(folder: Path, net, actor, adapters: dict, meta: dict) -> Path:
    """Writes `policy.msgpack` (the actor's parameters and each learned adapter's, by hand) and
    `policy.json` (formats, the network config, the sha256 of policy.msgpack, `meta`) to the run
    folder; small, and readable without the training state (no replay, no envs). The checksum
    lets load_policy refuse weights damaged after the save."""
    from flax import serialization

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    params = jax.device_get({"actor": actor, "adapters": adapters})
    body = serialization.msgpack_serialize(serialization.to_state_dict(params))
    (folder / "policy.msgpack").write_bytes(body)
    head = {
        "format": POLICY_FORMAT,
        "net": dataclasses.asdict(net),
        "learned_adapters": sorted(adapters),
        "weights_sha256": hashlib.sha256(body).hexdigest(),
    } | meta
    (folder / "policy.json").write_text(json.dumps(head, indent=1, sort_keys=True) + "\n")
    return folder / "policy.msgpack"


@dataclasses.dataclass(frozen=True)
class PolicyBundle:
    """A run's trained policy as load_policy reads it from policy.json and policy.msgpack."""

    net: NetConfig  # the policy (and critic) network's config
    actor: dict  # the actor's parameters
    adapters: dict  # {hand name: its learned adapter's parameters}; hands without one use IK
    adapter_config: AdapterConfig  # the config every learned adapter of the run was made with
    env_steps: int  # decision steps per hand the run had trained when the policy was saved
    points: int  # N, the IBS points per observation the policy was trained with
    physics: dict | None  # env.scene.PhysicsConfig's fields it trained under (None: written before they were saved)
    hands: tuple[str, ...]  # the hands the run trained, in its order
    folder: Path  # the run folder it came from
    meta: dict  # all of policy.json as written (formats, checksum, the fields above in JSON form)


def load_policy(folder: Path) -> PolicyBundle:
    """The PolicyBundle of a run folder;
    CheckpointError when it holds none, another format, a field of the wrong type or range,
    weights that do not match policy.json's checksum, parameters that are not finite or absurdly
    large, or parameters that do not fit the network its policy.json describes. A policy.json
    written before checksums loads with a warning."""
    from flax import serialization

    from xhand_mjx.env.scene import PhysicsConfig
    from xhand_mjx.learn.adapter import AdapterConfig
    from xhand_mjx.learn.networks import NetConfig, Policy, Tokens

    folder = Path(folder)
    head_path, body_path = folder / "policy.json", folder / "policy.msgpack"
    if not head_path.is_file() or not body_path.is_file():
        raise CheckpointError(
            f"{folder} holds no trained policy (policy.json and policy.msgpack; "
            "xhand train writes them with every checkpoint)"
        )
    try:
        head = json.loads(head_path.read_text())
    except json.JSONDecodeError as e:
        raise CheckpointError(f"cannot read {head_path}: {e}") from None
    if not isinstance(head, dict) or head.get("format") != POLICY_FORMAT:
        raise CheckpointError(f"{head_path} is not policy format {POLICY_FORMAT}, which this code reads")
    missing = {"net", "adapter", "points", "env_steps", "learned_adapters"} - set(head)
    try:
        if missing:
            raise KeyError(sorted(missing))
        net = _config(NetConfig, head["net"])
        adapter_config = _config(AdapterConfig, head["adapter"])
    except (KeyError, TypeError, AttributeError) as e:
        raise CheckpointError(f"{head_path} lacks what this code reads ({e!r})") from None
    _check_fields(head, head_path, PhysicsConfig)
    body = body_path.read_bytes()
    try:
        params = serialization.msgpack_restore(body)
    except Exception as e:  # noqa: BLE001  (msgpack raises several types on a damaged file)
        raise CheckpointError(f"cannot read {body_path}: {e}") from None
    dummy = Tokens(
        points=np.zeros((1, 4, 13), np.float32),
        point_slot=np.zeros((1, 4), np.int32),
        keypoints=np.zeros((1, 6, 2, 3), np.float32),
        present=np.ones((1, 6), bool),
        up=np.zeros((1, 3), np.float32),
    )
    try:
        want = jax.eval_shape(Policy(net).init, jax.random.PRNGKey(0), dummy)
    except Exception as e:  # noqa: BLE001  (flax and jax raise many types on impossible sizes)
        raise CheckpointError(f"{head_path}: net {head['net']} makes no network ({type(e).__name__}: {e})") from None
    if not isinstance(params, dict) or param_shapes(params.get("actor", {})) != param_shapes(want):
        raise CheckpointError(f"{body_path} does not hold the policy network that {head_path} describes")
    # after decoding, so that a file of another kind is "cannot read", not "damaged"
    if "weights_sha256" not in head:
        warnings.warn(
            f"{head_path} has no weights checksum (written before checksums): {body_path} is loaded unchecked",
            stacklevel=2,
        )
    elif hashlib.sha256(body).hexdigest() != head["weights_sha256"]:
        raise CheckpointError(
            f"{body_path} is damaged: its sha256 differs from the weights_sha256 that "
            f"{head_path} recorded when it was saved"
        )
    _check_finite(params, body_path)
    return PolicyBundle(
        net=net,
        actor=params["actor"],
        adapters=params.get("adapters", {}),
        adapter_config=adapter_config,
        env_steps=head["env_steps"],
        points=head["points"],
        physics=head.get("physics"),
        hands=tuple(head.get("hands", ())),
        folder=folder,
        meta=head,
    )


def _config(cls, fields: dict):
    """A config dataclass from its JSON form (lists back to tuples); a field whose JSON type
    differs from its default's (a string for a width, a float for a layer count) is a TypeError
    naming it, so that a hand-edited policy.json fails here and not inside the network."""
    if not isinstance(fields, dict):
        raise TypeError(f"{cls.__name__}: expected a mapping, got {fields!r}")
    defaults = {f.name: f.default for f in dataclasses.fields(cls)}
    for k, v in fields.items():
        if k in defaults and not _same_kind(v, defaults[k]):
            raise TypeError(f"{cls.__name__}.{k} = {v!r} has the wrong type (like {defaults[k]!r} expected)")
    return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in fields.items()})


def _same_kind(value, default) -> bool:
    """Whether a JSON value fits a config field of this default (an int is a float; a list of
    the default tuple's element type is a tuple)."""
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(value, bool) and isinstance(default, bool)
    if isinstance(default, float):
        return isinstance(value, int | float)
    if isinstance(default, tuple):
        element = default[0] if default else None
        return isinstance(value, list | tuple) and all(_same_kind(x, element) for x in value)
    return default is None or isinstance(value, type(default))


def _check_fields(head: dict, path: Path, physics_config) -> None:
    """policy.json's own fields: N points >= 1, env steps >= 0, the learned adapters' hand
    names, the physics record (absent or None: the CLI's default physics) field by field."""
    points, steps, adapters = head["points"], head["env_steps"], head["learned_adapters"]
    if isinstance(points, bool) or not isinstance(points, int) or points < 1:
        raise CheckpointError(f"{path}: points must be a whole number >= 1, got {points!r}")
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 0:
        raise CheckpointError(f"{path}: env_steps must be a whole number >= 0, got {steps!r}")
    if not isinstance(adapters, list) or not all(isinstance(a, str) for a in adapters):
        raise CheckpointError(f"{path}: learned_adapters must be a list of hand names, got {adapters!r}")
    if head.get("physics") is not None:
        try:
            _config(physics_config, head["physics"])
        except (TypeError, ValueError) as e:  # a wrong type, or a value PhysicsConfig refuses (substeps 0)
            raise CheckpointError(f"{path}: physics: {e}") from None


def _check_finite(params, path: Path) -> None:
    """Refuses parameters that are not finite or larger than MAX_PARAMETER in magnitude (a
    damaged file that still decodes), naming the file and the first bad parameter."""
    for key, x in jax.tree_util.tree_flatten_with_path(params)[0]:
        x = np.asarray(x)
        if not np.issubdtype(x.dtype, np.floating):
            continue
        if not np.isfinite(x).all():
            raise CheckpointError(f"{path} is damaged: parameter {jax.tree_util.keystr(key)} holds NaN or inf")
        if x.size and np.abs(x).max() > MAX_PARAMETER:
            raise CheckpointError(
                f"{path} is damaged: parameter {jax.tree_util.keystr(key)} holds "
                f"|{np.abs(x).max():.3g}| > {MAX_PARAMETER:g}"
            )


def param_shapes(tree) -> list:
    """(key path, shape) of every leaf: two parameter trees of one network agree on these."""
    return sorted(
        (jax.tree_util.keystr(path), tuple(np.shape(x))) for path, x in jax.tree_util.tree_flatten_with_path(tree)[0]
    )


def _remove(path: Path) -> None:
    for p in sorted(path.rglob("*"), key=lambda p: len(p.parts), reverse=True):
        p.unlink() if p.is_file() or p.is_symlink() else p.rmdir()
    path.rmdir()
