"""`xhand train` (joint training over several hands, with named presets) and `xhand transfer`
(a trained policy to a new hand): options checked, then learn.train's stages."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import typer

from xhand_mjx import compile_cache
from xhand_mjx.cli import loaders
from xhand_mjx.cli.checks import at_least, fail, out_folder
from xhand_mjx.cli.loaders import SET_OPT, TRAIN_OBJECTS_OPT


def train(
    ctx: typer.Context,
    preset: str | None = typer.Option(
        None,
        help="A named recipe (learn.presets): it sets the options left at "
        "their defaults here, and its --set items come before yours.",
    ),
    out: Path = typer.Option(
        Path("runs/train"), "--out", "-o", help="Run folder (continued when it has a checkpoint)."
    ),
    hand_names: str = typer.Option("shadow,allegro", "--hands", help="Comma-separated hands trained together."),
    objects: str = TRAIN_OBJECTS_OPT,
    steps: int = typer.Option(2000, help="Env steps per hand in all, warm-up included."),
    warmup: int = typer.Option(200, help="Env steps of the scripted expert at the start."),
    envs: int = typer.Option(256, help="Envs per hand."),
    batch: int = typer.Option(256, help="Rows per gradient update."),
    updates: int = typer.Option(1, help="Gradient updates per env step."),
    buffer: int = typer.Option(100_000, help="Agent replay rows."),
    points: int = typer.Option(1024, help="IBS points per observation."),
    learned_adapters: str = typer.Option("", help="Comma-separated hands that use the learned adapter (else IK)."),
    seed: int = typer.Option(0),
    save_every: int = typer.Option(500, help="Checkpoint every this many env steps."),
    imitation: float = typer.Option(
        0.0,
        help="Weight of the actor's pull toward the expert's actions on expert rows "
        "(learn.sac: TD3+BC-style; 0 = the paper's plain SAC).",
    ),
    minutes: float = typer.Option(
        0.0,
        help="Stop after this much wall-clock time, the train step's compile included (the env build "
        "before it and the final save after it are not); saved, run again to continue (each run takes one "
        "step at least); 0: no limit.",
    ),
    portable: bool = typer.Option(
        False,
        help="Checkpoints of the networks and counters only (a few MB, to move a "
        "run between machines; continuing restarts the envs and the replay, then "
        "--warmup expert steps refill it).",
    ),
    n_step: int = typer.Option(1, help="n-step returns of the grasp reward (1: one-step, the paper's)."),
    reward_scale: float = typer.Option(1.0, help="Scale of every reward inside the learner (their ratios kept)."),
    length_scale: float = typer.Option(1.0, help="m: the network's length inputs are divided by it (1: metres)."),
    critic_layer_norm: bool = typer.Option(False, help="LayerNorm in the critic's decoders."),
    validate_every: int = typer.Option(
        0,
        help="Every this many env steps, the greedy policy's success on the "
        "validation grid (train objects x 3 poses) into log.jsonl and the curve; "
        "0: none.",
    ),
    devices: int = typer.Option(
        0,
        help="Devices the envs and the replay are split over (0: all visible); the run's shards are "
        "this many unless --set train.shards=S (a run of S shards continues on any divisor of S).",
    ),
    sets: list[str] = SET_OPT,
):
    """Joint training of one policy over several hands (SAC, expert warm-up); resumable."""
    params = {k: v for k, v in locals().items() if k not in ("ctx", "preset")}  # as typer converted them
    train_from_options(**with_preset(ctx, preset, params))


def with_preset(ctx: typer.Context, name: str | None, params: dict) -> dict:
    """The command's parameters `params` (typer's converted values: ctx.params holds click's raw
    ones, e.g. str for a Path on some typer versions) with the preset `name` applied: its options
    where the command line left them at their defaults, its --set items before the command line's."""
    from xhand_mjx.learn.presets import preset

    params = dict(params)
    if name is None:
        return params
    try:
        chosen = preset(name)
    except KeyError as e:
        fail(f"--preset: {e.args[0]}")
    for key, value in chosen.options.items():
        if key not in params:
            fail(f"preset {name!r} sets {key!r}, which is no option of this command")  # a broken preset
        source = ctx.get_parameter_source(key)  # (typer's click or click's own enum: compared by name)
        if source is None or source.name in ("DEFAULT", "DEFAULT_MAP"):
            params[key] = value
    params["sets"] = [*chosen.sets, *params["sets"]]
    typer.echo(f"preset {name}: {chosen.about}")
    return params


def train_from_options(
    out,
    hand_names,
    objects,
    steps,
    warmup,
    envs,
    batch,
    updates,
    buffer,
    points,
    learned_adapters,
    seed,
    save_every,
    imitation,
    minutes,
    portable,
    n_step,
    reward_scale,
    length_scale,
    critic_layer_norm,
    validate_every,
    devices,
    sets,
):
    """`xhand train` of its options (after the preset): every option, hand and object set
    checked before the env build, then learn.train.train_joint in the run folder `out`."""
    from xhand_mjx.env.core import GraspEnv
    from xhand_mjx.learn.checkpoint import CheckpointError
    from xhand_mjx.learn.train import TrainConfig, check_resume, run_identity, train_joint

    at_least(1, steps=steps, envs=envs, batch=batch, updates=updates, buffer=buffer, points=points)
    at_least(1, save_every=save_every, n_step=n_step)
    at_least(0, warmup=warmup, imitation=imitation, minutes=minutes, validate_every=validate_every, devices=devices)
    if reward_scale <= 0 or length_scale <= 0:
        fail(f"--reward-scale and --length-scale must be > 0, got {reward_scale} and {length_scale}")
    if buffer < envs:
        fail(f"--buffer must be >= --envs: one env step writes a row per env, got {buffer} < {envs}")
    loaders.warn_cpu_envs(envs)
    hands, adapters = _trained_hands(hand_names, learned_adapters)
    loaders.objects_known(objects)
    devices = _device_count(devices)
    config = TrainConfig(envs=envs, batch=batch, updates=updates, buffer=buffer, adapters=adapters, n_step=n_step)
    config = dataclasses.replace(
        config,
        sac=dataclasses.replace(config.sac, bc_weight=imitation, reward_scale=reward_scale),
        net=dataclasses.replace(config.net, length_scale=length_scale, critic_layer_norm=critic_layer_norm),
        shards=devices,
    )
    config, env_config = _overridden_configs(config, points, sets, devices)
    out_folder("--out", out)
    prepared = loaders.prepared_objects(objects)
    try:  # a run folder of another run, or a damaged checkpoint, is refused before the env build
        check_resume(out, run_identity("joint", list(hands), [o.name for o in prepared], env_config, config, seed))
    except CheckpointError as e:
        fail(str(e))
    typer.echo(f"{len(prepared)} objects; building the envs of {', '.join(hands)} ...")
    environments = {n: GraspEnv(hand, prepared, env_config) for n, hand in hands.items()}
    typer.echo("compiling the train step (minutes on a CPU) ...")
    try:
        with compile_cache.reporting():
            _, state = train_joint(
                environments,
                config,
                out,
                steps,
                warmup,
                seed,
                save_every=save_every,
                seconds=loaders.budget_seconds(minutes),
                portable=portable,
                validate_every=validate_every,
                devices=devices,
            )
    except CheckpointError as e:
        fail(str(e))
    _print_training(list(hands), state, out, steps, warmup)


def _overridden_configs(config, points: int, sets: list[str], devices: int = 1):
    """(TrainConfig, EnvConfig) of the options with the `--set` items applied (cli.loaders.
    overridden); a buffer the overrides leave below the envs, or sizes that do not split into
    the shards over `devices`, fail here."""
    from xhand_mjx.config import RunConfig
    from xhand_mjx.learn import sharding

    run = loaders.overridden(sets, RunConfig(env=loaders.run_env_config(points), train=config))
    config, env_config = run.train, run.env
    if config.buffer < config.envs:
        fail(
            f"train.buffer must be >= train.envs: one env step writes a row per env, got "
            f"{config.buffer} < {config.envs}"
        )
    try:
        sharding.check_config(config, devices)
    except ValueError as e:
        fail(f"--devices {devices}: {e}")
    return config, env_config


def _device_count(devices: int) -> int:
    """--devices as a count: 0 is all visible devices; more than are visible fails."""
    import jax

    visible = len(jax.devices())
    if devices > visible:
        fail(f"--devices {devices}: only {visible} visible ({jax.devices()[0].platform})")
    return devices or visible


def _trained_hands(hand_names: str, learned_adapters: str) -> tuple[dict, tuple[str, ...]]:
    """({name: loaded hand} of --hands, in order; the --learned-adapters hands): unknown or
    repeated hands, and learned adapters of hands not trained, fail here, before any slow work."""
    names = [n for n in hand_names.split(",") if n]
    if not names or len(set(names)) != len(names):
        fail(f"--hands needs distinct hand names, got {hand_names!r}")
    hands = {n: loaders.load_hand(n, None) for n in names}
    adapters = tuple(a for a in learned_adapters.split(",") if a)
    if set(adapters) - set(names):
        fail(f"--learned-adapters names hands not in --hands: {sorted(set(adapters) - set(names))}")
    return hands, adapters


def _print_training(names: list[str], state, out: Path, steps: int, warmup: int) -> None:
    """Each hand's episodes, the updates, where the run's files and learning curve are, and
    whether the run stopped early (--minutes)."""
    from xhand_mjx.learn.curve import plot_curve

    for name, h in zip(names, state.hands, strict=True):
        typer.echo(f"{name}: {int(h.episodes)} episodes, {int(h.successes)} lifted, {int(h.unstable)} unstable")
    try:
        curve = f"the learning curve {plot_curve(out / 'log.jsonl', out / 'curve.png', warmup=warmup)}"
    except ValueError as e:  # stopped (--minutes) before the first log line
        curve = f"no learning curve yet ({e})"
    typer.echo(f"{int(state.sac.updates)} updates; checkpoints, log.jsonl and {curve} in {out}")
    if int(state.env_steps) < steps:
        typer.echo(f"stopped at {int(state.env_steps)} of {steps} env steps (--minutes); the same command continues")


def transfer(
    run: Path = typer.Option(..., "--run", "-r", help="Run folder of xhand train whose policy is transferred."),
    hand_name: str = typer.Option(..., "--hand", help="The new hand: only its learned adapter trains."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder of the transfer run (continued when it has one)."),
    objects: str = TRAIN_OBJECTS_OPT,
    steps: int = typer.Option(300, help="Env steps under the frozen policy."),
    envs: int = typer.Option(256, help="Envs of the new hand."),
    updates: int = typer.Option(1, help="Adapter updates per env step."),
    seed: int = typer.Option(0),
    minutes: float = typer.Option(0.0, help="Stop after this much wall-clock time (saved); 0: no limit."),
):
    """Transfer a trained policy to a new hand: the policy stays frozen, the hand's learned adapter
    trains on the keypoint moves it asks (docs/method.md §10.6). Evaluate with xhand evaluate --run OUT."""
    from xhand_mjx.env.core import GraspEnv
    from xhand_mjx.learn.checkpoint import CheckpointError
    from xhand_mjx.learn.train import TrainConfig, train_transfer

    at_least(1, steps=steps, envs=envs, updates=updates)
    at_least(0, minutes=minutes)
    loaders.warn_cpu_envs(envs)
    saved = loaders.load_run_policy(run)
    hand = loaders.load_hand(hand_name, None)
    loaders.objects_known(objects)
    env_config = loaders.run_env_config(saved.points, saved.physics)
    out_folder("--out", out)
    prepared = loaders.prepared_objects(objects)
    env = GraspEnv(hand, prepared, env_config)
    config = TrainConfig(envs=envs, updates=updates, net=saved.net, adapter=saved.adapter_config)
    typer.echo(f"transferring the policy of {run} ({saved.env_steps} env steps) to {hand_name}; compiling ...")
    try:
        with compile_cache.reporting():
            _, state = train_transfer(
                saved.actor,
                hand_name,
                env,
                config,
                out,
                steps,
                seed,
                source={"run": str(run.resolve()), "env_steps": saved.env_steps},
                seconds=loaders.budget_seconds(minutes),
            )
    except CheckpointError as e:
        fail(str(e))
    h = state.hands[0]
    typer.echo(
        f"{hand_name}: {int(h.episodes)} episodes, {int(h.successes)} lifted, {int(h.unstable)} unstable; "
        f"policy and adapter in {out} (xhand evaluate --run {out} --hand {hand_name})"
    )
