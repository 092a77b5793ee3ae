"""`xhand evaluate`: a run's policy or a scripted expert over the grid of start poses, its
table and JSON record in a folder, and optionally one episode filmed."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from xhand_mjx import compile_cache
from xhand_mjx.cli import loaders
from xhand_mjx.cli.checks import at_least, fail, out_folder, out_image
from xhand_mjx.cli.loaders import OBJECTS_HELP, SET_OPT


def _run_or_expert(run: Path | None, expert: bool, hand_name: str, adapter: str, points: int):
    """(saved policy (a PolicyBundle) or None, N points, physics record or None) of a command that acts with a
    run's policy or (--expert) the scripted expert; bad choices fail here, before slow work."""
    if adapter not in ("auto", "learned", "ik"):
        fail(f"--adapter must be auto, learned or ik, got {adapter!r}")
    at_least(1, points=points)
    if run is None and not expert:
        fail("give --run (a training run's folder), --shipped NAME (a policy the package ships) or --expert")
    if expert and run is None:
        return None, points, None  # the default physics
    saved = loaders.load_run_policy(run)
    if not expert and adapter == "learned" and hand_name not in saved.adapters:
        fail(f"{run} has no learned adapter for {hand_name} (it has: {', '.join(sorted(saved.adapters)) or 'none'})")
    return saved, saved.points, saved.physics  # what the run trained under


def _acting(saved, expert: bool, hand_name: str, env, adapter: str, run: Path | None, shipped: str | None):
    """(policy, params, label, title) of the run's policy on `env` or of the hand's expert."""
    from xhand_mjx.env.expert import expert_for, expert_policy
    from xhand_mjx.learn.checkpoint import CheckpointError
    from xhand_mjx.learn.train import trained_policy

    if expert:
        title = f"{hand_name}, scripted expert (env.expert.expert_for), N = {env.config.ibs.n_points}"
        return expert_policy(expert_for(hand_name)), None, "expert", title
    try:
        policy, params = trained_policy(saved, hand_name, env, adapter)
    except CheckpointError as e:
        fail(str(e))
    label = "learned" if "adapter" in params else "ik"
    name = run.name if shipped is None else f"the shipped policy {shipped}"
    return policy, params, label, f"{hand_name}, {name} at {saved.env_steps} env steps ({label} adapter)"


# The options of `evaluate_run` that take more than a line to declare.
RUN_OPT = typer.Option(
    None,
    "--run",
    "-r",
    help="Run folder of xhand train (its policy.json / policy.msgpack); the table is written there.",
)
SHIPPED_OPT = typer.Option(
    None,
    "--shipped",
    help="A trained policy shipped in the package instead of --run's (shadow); the table goes to --out.",
)
EXPERT_OPT = typer.Option(
    False,
    "--expert",
    help="Evaluate the hand's scripted expert instead of a run's "
    "policy (the baseline; with --run, at that run's N and physics, table there).",
)
OUT_OPT = typer.Option(
    None,
    "--out",
    "-o",
    help="Folder of the table without --run (default runs/expert, or runs/shipped_NAME with --shipped).",
)
BATCH_OPT = typer.Option(
    0, help="Envs stepped at once (0: all on a GPU, 16 on a CPU, where jax 0.10.2 can hang at 24 or more)."
)
POSES_OPT = typer.Option(
    "all",
    help="Start poses: all 24 of the 8 x 3 grid, or comma-separated indices 0..23 into it (latitude-major), e.g. 0,9,20.",
)
FILM_OPT = typer.Option(
    None,
    help="Also film one episode (the first that lifted, else the first) "
    "as this GIF, with a filmstrip PNG beside it (NAME_strip.png).",
)


def evaluate_run(
    run: Path | None = RUN_OPT,
    shipped: str | None = SHIPPED_OPT,
    hand_name: str = typer.Option(..., "--hand", help="Hand to evaluate (one the run trained, or a new one)."),
    objects: str = typer.Option("test", help=OBJECTS_HELP),
    adapter: str = typer.Option("auto", help="learned, ik (zero-shot), or auto (learned if the run has one)."),
    expert: bool = EXPERT_OPT,
    points: int = typer.Option(1024, help="IBS points with --expert and no --run (a run's policy uses its own)."),
    out: Path | None = OUT_OPT,
    seed: int = typer.Option(0),
    batch: int = BATCH_OPT,
    poses: str = POSES_OPT,
    film: Path | None = FILM_OPT,
    film_every: int = typer.Option(2, help="With --film: a frame every this many decision steps."),
    sets: list[str] = SET_OPT,
):
    """A policy over the 8 x 3 grid of start poses: lift success per object (greedy)."""
    import jax

    from xhand_mjx.config import RunConfig
    from xhand_mjx.env import film as filming
    from xhand_mjx.env.core import GraspEnv
    from xhand_mjx.env.evaluate import default_batch, evaluate

    at_least(0, batch=batch)
    at_least(1, film_every=film_every)
    picked, latitude, longitude = _start_poses(poses)
    if film is not None:
        out_image("--film", film, (".gif",))
    folder = run if run is not None else out or Path("runs/expert" if shipped is None else f"runs/shipped_{shipped}")
    folder_option = "--run" if run is not None else "--out"
    run = loaders.shipped_run(run, shipped, expert)
    saved, points, physics = _run_or_expert(run, expert, hand_name, adapter, points)
    hand = loaders.load_hand(hand_name, None)
    env_config = loaders.run_env_config(points, physics)  # a bad physics record fails here, before the slow work
    env_config = loaders.overridden(sets, RunConfig(env=env_config), roots=("env",)).env  # e.g. other physics
    out_folder(folder_option, folder)  # the table goes there
    prepared = loaders.prepared_objects(objects)
    n = len(prepared) * len(latitude)
    batch = batch or default_batch()
    if film is not None:
        _check_film_batch(batch, n)  # before the env build
    env = GraspEnv(hand, prepared, env_config)
    policy, params, label, title = _acting(saved, expert, hand_name, env, adapter, run, shipped)
    typer.echo(f"{len(prepared)} objects x {len(latitude)} poses: {title}; compiling ...")
    recorder = filming.Recorder(film_every) if film is not None else None
    with compile_cache.reporting():
        key = jax.random.PRNGKey(seed)
        result = evaluate(
            env, policy, params, key, latitude=latitude, longitude=longitude, progress=True, batch=batch, watch=recorder
        )
    table = result.table(title)
    tag = loaders.objects_tag(objects)
    record = {"hand": hand_name, "label": label, "object_set": objects, "object_set_tag": tag, "poses": picked}
    record |= {"seed": seed, "title": title, "points": env.config.ibs.n_points, **result.record()}
    path = _write_results(folder, table, record, every_pose=poses == "all")
    typer.echo(table)
    typer.echo(f"written to {path} and {path.with_suffix('.json').name} beside it")
    if recorder is not None:
        _film_episode(env, result, recorder, film, len(latitude))


def _check_film_batch(batch: int | None, n: int) -> None:
    """--film watches every episode in one batch: fails when `batch` (None: all) is below `n`."""
    if batch is not None and batch < n:
        fail(
            f"--film watches all {n} episodes in one batch: give --batch {n} or fewer objects or --poses "
            f"(on a CPU at most 16 envs run safely)"
        )


def _start_poses(poses: str):
    """(indices into the 8 x 3 grid, their latitudes, their longitudes) of a --poses value."""
    from xhand_mjx.env.poses import grid_angles

    latitude, longitude = grid_angles()
    picked = list(range(len(latitude)))
    if poses != "all":
        try:
            picked = [int(p) for p in poses.split(",") if p.strip()]
        except ValueError:
            fail(f"--poses must be all or comma-separated indices 0..23, got {poses!r}")
        if not picked or not all(0 <= p < len(latitude) for p in picked):
            fail(f"--poses must be all or comma-separated indices 0..{len(latitude) - 1}, got {poses!r}")
        latitude, longitude = latitude[picked], longitude[picked]
    return picked, latitude, longitude


def _write_results(folder: Path, table: str, record: dict, every_pose: bool) -> Path:
    """Writes the evaluation's table (eval_<hand>_<label>_<object set tag>[_poses].md) to
    `folder` and its JSON `record` beside it (what xhand report reads); returns the table's path."""
    name = f"eval_{record['hand']}_{record['label']}_{record['object_set_tag']}{'' if every_pose else '_poses'}.md"
    path = folder / name
    path.write_text(table + "\n")  # written first: the result of minutes of work is never lost
    path.with_suffix(".json").write_text(json.dumps(record, indent=1) + "\n")
    return path


def _film_episode(env, result, recorder, film: Path, poses: int) -> None:
    """Renders one recorded episode, the first that lifted (else the first), as the GIF `film`
    and a filmstrip PNG beside it (NAME_strip.png); `poses` start poses per object."""
    from xhand_mjx.env import film as filming
    from xhand_mjx.hands.render import save_png

    lifted = result.success.ravel()
    index = int(lifted.argmax()) if lifted.any() else 0  # env i: object i // P, pose i % P
    images = filming.render_frames(env, *recorder.episode(index))
    strip = film.with_name(f"{film.stem}_strip.png")
    filming.save_gif(images, film)
    save_png(filming.filmstrip(images), strip)
    o, p = divmod(index, poses)
    outcome = "lifted" if lifted[index] else "not lifted"
    typer.echo(f"filmed {result.names[o]} from pose {p} of these ({outcome}): {film} and {strip}")
