"""What the commands load from their options: hands, object sets, a run's saved policy, the
env config of training and evaluation, and the `--set` overrides; each bad value a clear error
(checks.fail) before the slow work.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import typer

from xhand_mjx.cli.checks import fail


def load_hand(name: str, mapping: Path | None):
    """A built-in hand by name, a saved hand (.xml + .json), or an external MJCF/URDF + mapping."""
    from xhand_mjx import hands

    try:
        if mapping is not None:
            return hands.load_external(Path(name), mapping)
        if name == "mjx_shadow":
            from xhand_mjx.hands.external import load_mjx_shadow

            return load_mjx_shadow()
        if name.endswith((".xml", ".urdf")) and not Path(name).with_suffix(".json").is_file():
            if not Path(name).is_file():
                fail(f"{name}: no such file")
            fail(
                f"{name} has no sidecar {Path(name).with_suffix('.json').name} beside it (only hands saved by "
                f"`xhand hands build` have one): for any other MJCF or URDF hand give --mapping FILE.toml "
                f"(docs/hand_format.md)"
            )
        return hands.load(name)
    except hands.HandError as e:
        fail(str(e))


MAPPING_OPT = typer.Option(None, "--mapping", "-m", help="Mapping TOML: NAME is then an MJCF/URDF file.")


# the --objects help of the commands that take an object set (objects_known reads the value)
OBJECTS_HELP = (
    "Built-in split (train, test, all), comma-separated object names, or a folder of meshes (objects prepare's rules)."
)
TRAIN_OBJECTS_OPT = typer.Option("train", help=OBJECTS_HELP)  # --objects of train and transfer


def objects_known(objects: str) -> tuple:
    """(split, names, folder) of an --objects value: a built-in split, known object names, or
    a folder of meshes (a path that exists); else a clear error, before any slow work."""
    from xhand_mjx.objects.prepare import builtin_manifest

    if objects in ("train", "test", "all"):
        return (None if objects == "all" else objects), (), None
    if ("/" in objects or Path(objects).is_dir()) and "," not in objects:
        if not Path(objects).is_dir():
            fail(f"--objects {objects}: no such folder")
        return None, (), Path(objects)
    picked = tuple(o for o in objects.split(",") if o)
    unknown = sorted(set(picked) - {e["name"] for e in builtin_manifest()})
    if unknown or not picked:
        fail(f"unknown objects {unknown or objects!r} (see `xhand objects list`; a folder of meshes is a path)")
    return None, picked, None


def prepared_objects(objects: str) -> list:
    """The prepared objects of an --objects value (objects_known); a folder's unusable meshes are
    listed and left out, a folder with none usable is an error."""
    from xhand_mjx.objects.meshio import MeshError
    from xhand_mjx.objects.prepare import prepare_builtin, prepare_folder

    split, picked, folder = objects_known(objects)
    if folder is None:
        return prepare_builtin(split=split, names=picked, progress=True)
    try:
        prepared, skipped = prepare_folder(folder)
    except MeshError as e:
        fail(f"--objects {folder}: {e}")
    for s in skipped:
        typer.echo(f"warning: {s.path}: {s.reason} (left out)", err=True)
    if not prepared:
        fail(f"--objects {folder}: no usable mesh (see `xhand objects prepare {folder}`)")
    return prepared


def objects_tag(objects: str) -> str:
    """The --objects value as it names a results file: a split, a folder's name, or "objects"."""
    if objects in ("train", "test", "all"):
        return objects
    return Path(objects).name if objects_known(objects)[2] is not None else "objects"


def shipped_run(run: Path | None, shipped: str | None, expert: bool = False) -> Path | None:
    """The run folder a command acts with: --run's, or the package's shipped policy --shipped
    names (learn.shipped); one of the two at most, and --shipped not with --expert."""
    if shipped is None:
        return run
    from xhand_mjx.learn.checkpoint import CheckpointError
    from xhand_mjx.learn.shipped import shipped_folder

    if run is not None or expert:
        fail("--shipped names a policy the package ships: give it without --run and --expert")
    try:
        return shipped_folder(shipped)
    except CheckpointError as e:
        fail(str(e))


def load_run_policy(run: Path):
    """learn.checkpoint.load_policy of a run folder (its PolicyBundle), a bad or missing one a clear error; its
    warnings (an old policy.json without a weights checksum) one `warning:` line each."""
    import warnings

    from xhand_mjx.learn.checkpoint import CheckpointError, load_policy

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            loaded = load_policy(run)
    except CheckpointError as e:
        fail(str(e))
    for w in caught:
        typer.echo(f"warning: {w.message}", err=True)
    return loaded


def budget_seconds(minutes: float):
    """fit's wall-clock budget of a --minutes option (0: none)."""
    return minutes * 60 if minutes > 0 else None


def run_env_config(points: int, physics: dict | None = None):
    """The env config of training and evaluation: the defaults with N IBS points, under the default
    physics (env.scene.PhysicsConfig) or the `physics` a run's policy.json says it trained under."""
    from xhand_mjx.env.core import train_env_config
    from xhand_mjx.env.scene import PhysicsConfig

    if physics is not None:  # a record without impl predates the field: the JAX backend, then the only one
        physics = {"impl": "jax", **physics}
    try:
        return train_env_config(points, None if physics is None else PhysicsConfig(**physics))
    except (TypeError, ValueError) as e:
        fail(f"the env settings (the run's physics or --points) do not make an env config: {e}")


SET_OPT = typer.Option(
    [],
    "--set",
    help="A setting by its path, e.g. train.sac.tau=0.01, train.net.point_mlp=64,128 "
    "or env.physics.iterations=4 (repeatable; applied after the other options). Of env, only "
    "env.physics.* (recorded in policy.json, so evaluate and transfer follow it).",
)


def overridden(sets: list[str], run, roots=("train", "env")):
    """`run` (a config.RunConfig) with the `--set` overrides applied (xhand_mjx.overrides); a bad
    one fails naming it, and so does one outside `roots` (the parts the command reads). Of the env
    only the physics may change: it is what policy.json records, so that evaluate and transfer
    run the physics the policy trained under. Prints the settings that differ from the defaults
    (train's from TrainConfig(), env's from `run.env`)."""
    from xhand_mjx import overrides
    from xhand_mjx.config import RunConfig

    try:
        out = run.set(*sets)
    except overrides.OverrideError as e:
        fail(f"--set {e}")
    for f in dataclasses.fields(run):
        if f.name not in roots and getattr(out, f.name) != getattr(run, f.name):
            fail(f"--set {f.name}.*: this command reads only {', '.join(r + '.*' for r in roots)}")
    if dataclasses.replace(out.env, physics=run.env.physics) != run.env:
        fail("--set env.*: only env.physics.* can be set (policy.json records the physics, nothing else of the env)")
    changed = out.changed(RunConfig(env=run.env))
    if changed:
        typer.echo("settings that differ from the defaults: " + " ".join(changed))
    return out


def warn_cpu_envs(envs: int) -> None:
    """A warning where a CPU run asks for env batches that jax 0.10.2 can hang on (README, Tests)."""
    import jax

    from xhand_mjx.env.evaluate import CPU_BATCH

    if jax.default_backend() == "cpu" and envs > CPU_BATCH:
        typer.echo(
            f"warning: --envs {envs} on a CPU: jax 0.10.2 can hang for good stepping 24 or more envs "
            f"at once (README, Tests); {CPU_BATCH} or fewer run safely",
            err=True,
        )
