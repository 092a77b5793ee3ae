"""The `xhand` command line. Thin: it parses, calls library functions and prints.

Exit codes (README, Errors): 0 done; 1 partial (some of the work done: objects skipped, or
interrupted); 2 bad input (an option, file or field refused, one `error:` line naming it, or
nothing could be done with the input); 3 internal error (an unexpected exception: a bug).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import typer

from xhand_mjx import compile_cache

app = typer.Typer(no_args_is_help=True, add_completion=False, help="Cross-hand grasping with MuJoCo MJX.")
hands_app = typer.Typer(no_args_is_help=True, help="Built-in and external hands.")
app.add_typer(hands_app, name="hands")
objects_app = typer.Typer(no_args_is_help=True, help="Object sets: the built-in set and mesh folders.")
app.add_typer(objects_app, name="objects")
env_app = typer.Typer(no_args_is_help=True, help="The grasping environment.")
app.add_typer(env_app, name="env")


EXIT_DONE, EXIT_PARTIAL, EXIT_BAD_INPUT, EXIT_INTERNAL = 0, 1, 2, 3


def _fail(message: str) -> None:
    typer.secho(f"error: {message}", fg=typer.colors.RED, err=True)
    raise typer.Exit(code=EXIT_BAD_INPUT)


def _at_least(minimum: int, **options: int) -> None:
    """Fails on the first option below `minimum`, naming it (keyword `save_every` is the option
    `--save-every`): a bad number is refused before the slow work it would crash."""
    for name, value in options.items():
        if value < minimum:
            _fail(f"--{name.replace('_', '-')} must be >= {minimum}, got {value}")


def _out_folder(option: str, folder: Path) -> Path:
    """Creates an output folder now, before the work whose results go there; a regular file in
    the way (at the folder or above it) or a folder that cannot be written is a clear error."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:  # FileExistsError, NotADirectoryError, PermissionError
        _fail(f"{option} {folder}: cannot create this folder ({e.strerror or e})")
    return folder


def _out_image(option: str, path: Path, suffixes: tuple[str, ...]) -> Path:
    """Checks an image path before the work that draws it: a known extension and a parent folder
    that exists or can be made (it is made now)."""
    if path.suffix.lower() not in suffixes:
        _fail(f"{option} {path}: unknown image extension {path.suffix or '(none)'!r}; use one of {', '.join(suffixes)}")
    if path.is_dir():
        _fail(f"{option} {path}: is a folder, give a file name")
    _out_folder(f"{option}'s folder", path.parent)
    return path


# Extensions of the images the commands write: PIL's (hands and envs) and matplotlib's (objects).
PIL_IMAGES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
FIGURE_IMAGES = (".png", ".jpg", ".jpeg", ".pdf", ".svg", ".tif", ".tiff", ".webp")


def _load(name: str, mapping: Path | None):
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
                _fail(f"{name}: no such file")
            _fail(
                f"{name} has no sidecar {Path(name).with_suffix('.json').name} beside it (only hands saved by "
                f"`xhand hands build` have one): for any other MJCF or URDF hand give --mapping FILE.toml "
                f"(docs/hand_format.md)"
            )
        return hands.load(name)
    except hands.HandError as e:
        _fail(str(e))


MAPPING_OPT = typer.Option(None, "--mapping", "-m", help="Mapping TOML: NAME is then an MJCF/URDF file.")


@hands_app.command("list")
def hands_list(
    external: bool = typer.Option(False, help="Also list the mujoco-mjx Shadow hand (external path)."),
):
    """Name, fingers, DoF per finger (pinky -> thumb) and total DoF of every built-in hand."""
    from xhand_mjx import hands

    names = hands.builtin_names() + (["mjx_shadow"] if external else [])
    rows = [_load(n, None).summary() for n in names]
    header = f"{'hand':<11} {'fingers':<34} {'DoF per finger':<18} {'DoF':>4} {'joints':>6} {'mass kg':>8}"
    typer.echo(header)
    typer.echo("-" * len(header))
    for r in rows:
        fingers = ",".join(r["fingers"])
        dof = "(" + ",".join(str(x) for x in r["dof_per_finger"]) + ")"
        typer.echo(f"{r['name']:<11} {fingers:<34} {dof:<18} {r['total_dof']:>4} {r['joints']:>6} {r['mass_kg']:>8.3f}")


@hands_app.command("show")
def hands_show(
    name: str = typer.Argument(..., help="Built-in hand, saved .xml, or (with --mapping) an MJCF/URDF."),
    mapping: Path | None = MAPPING_OPT,
    as_json: bool = typer.Option(False, "--json", help="Print the whole sidecar as JSON."),
):
    """Structure of one hand: fingers, joints, couplings, keypoints, contact points."""
    hand = _load(name, mapping)
    if as_json:
        typer.echo(json.dumps(hand.sidecar, indent=1))
        return
    s = hand.summary()
    typer.echo(f"{hand.title} ({hand.name})")
    typer.echo(f"  source: {hand.sidecar.get('source', '')}")
    typer.echo(f"  DoF per finger (pinky -> thumb): {tuple(s['dof_per_finger'])} = {s['total_dof']}")
    if s["missing"]:
        typer.echo(f"  missing fingers: {', '.join(s['missing'])}")
    m = hand.model
    for f in hand.fingers:
        typer.echo(f"  {f['type']}: {f['dof']} DoF")
        for j in f["joints"]:
            jid = m.joint(j).id
            lo, hi = m.jnt_range[jid]
            tag = "actuated" if j in f["actuated_joints"] else "coupled"
            typer.echo(f"    {j:<22} [{lo:+.3f}, {hi:+.3f}] rad  {tag}")
    for c in hand.sidecar["couplings"]:
        typer.echo(f"  coupling: {c['joint']} = {c['offset']:+.3f} + {c['ratio']:.3f} * {c['leader']}")
    typer.echo(f"  keypoint sites: {', '.join(hand.sidecar['keypoint_sites'])}")
    typer.echo(
        f"  collision geoms: {s['collision_geoms']} (capsule/sphere/box); "
        f"virtual contact points: {s['contact_points']}; mass {s['mass_kg']:.3f} kg"
    )
    if hand.sidecar["removed_joints"]:
        typer.echo(f"  removed on mounting (wrist): {', '.join(hand.sidecar['removed_joints'])}")


@hands_app.command("render")
def hands_render(
    name: str = typer.Argument(
        ..., help="Built-in hand, saved .xml, or (with --mapping) an MJCF/URDF; 'all' for the five."
    ),
    out: Path = typer.Option(..., "--out", "-o", help="PNG file to write."),
    mapping: Path | None = MAPPING_OPT,
    size: int = typer.Option(480, help="Image height (and width per hand) in pixels."),
):
    """A picture of the hand at rest: keypoints red, virtual contact points blue. Headless."""
    from xhand_mjx import hands
    from xhand_mjx.hands.render import render_hand, render_row, save_png

    _at_least(1, size=size)
    _out_image("--out", out, PIL_IMAGES)
    try:
        if name == "all":
            image = render_row([_load(n, None) for n in hands.builtin_names()], size)
        else:
            image = render_hand(_load(name, mapping), size, size)
    except Exception as e:  # GL context failures come from the platform, not from the hand
        if isinstance(e, typer.Exit):
            raise
        _fail(
            f"rendering failed ({type(e).__name__}: {e}); on a headless machine try MUJOCO_GL=egl or MUJOCO_GL=osmesa"
        )
    typer.echo(f"wrote {save_png(image, out)}")


@hands_app.command("build")
def hands_build(
    out: Path = typer.Option(None, "--out", "-o", help="Folder to write (default: the repo's hands_mjcf/)."),
):
    """Regenerate hands_mjcf/<hand>.xml and <hand>.json from the built-in specs."""
    from xhand_mjx import hands

    if out is not None:
        _out_folder("--out", out)
    try:
        written = hands.build_all(out) if out is not None else hands.build_all()
    except hands.HandError as e:
        _fail(str(e))
    for p in written:
        typer.echo(f"wrote {p}")


def _prepare_settings(max_hulls: int, max_vertices: int, sdf_resolution: int, units: str):
    """The object preparation settings of the options, each checked (a bad one would cache a
    broken grid or skip every file with an internal message)."""
    from xhand_mjx.objects.decompose import DecomposeSettings
    from xhand_mjx.objects.meshio import UNIT_SCALE
    from xhand_mjx.objects.prepare import PrepareSettings

    _at_least(1, max_hulls=max_hulls)
    _at_least(4, max_vertices=max_vertices)  # a hull of fewer has no volume
    _at_least(2, sdf_resolution=sdf_resolution)  # the grid's spacing divides by resolution - 1
    if units != "auto" and units not in UNIT_SCALE:
        _fail(f"--units must be auto, {', '.join(UNIT_SCALE)}, got {units!r}")
    return PrepareSettings(
        decompose=DecomposeSettings(max_hulls=max_hulls, max_vertices=max_vertices),
        sdf_resolution=sdf_resolution,
        units=units,
    )


@objects_app.command("list")
def objects_list(split: str | None = typer.Option(None, help="train or test (default: both).")):
    """The built-in object set: name, split, family, size, volume, mass, friction."""
    from xhand_mjx.objects.prepare import builtin_manifest

    rows = [e for e in builtin_manifest() if split is None or e["split"] == split]
    typer.echo(f"{'name':<22} {'split':<6} {'family':<16} {'extents (cm)':<20} {'cm^3':>7} {'kg':>5} {'mu':>4}")
    for e in rows:
        ext = "x".join(f"{x * 100:.1f}" for x in e["extents"])
        typer.echo(
            f"{e['name']:<22} {e['split']:<6} {e['family']:<16} {ext:<20} {e['volume'] * 1e6:>7.1f} "
            f"{e['mass']:>5.2f} {e['friction']:>4.1f}"
        )
    typer.echo(f"{len(rows)} objects")


@objects_app.command("generate")
def objects_generate(out: Path = typer.Option(None, "--out", "-o", help="Folder (default: the repo's objects/).")):
    """Regenerate the built-in object meshes and manifest from the project's own code."""
    from xhand_mjx.objects.prepare import BUILTIN_DIR
    from xhand_mjx.objects.procedural import generate

    entries = generate(_out_folder("--out", out) if out is not None else BUILTIN_DIR)
    typer.echo(f"wrote {len(entries)} objects to {out or BUILTIN_DIR}")


# The library's defaults (the CLI must hit the same cache entries as the Python API).
_DEFAULT_HULLS, _DEFAULT_VERTICES = 64, 64
HULLS_OPT = typer.Option(
    _DEFAULT_HULLS, help="Most convex hulls per object (only objects that CoACD's 8 parts do not fit get more than 8)."
)
VERTS_OPT = typer.Option(_DEFAULT_VERTICES, help="Most vertices per hull.")
RES_OPT = typer.Option(64, help="SDF grid samples along the longest side.")


@objects_app.command("prepare")
def objects_prepare(
    folder: Path | None = typer.Argument(None, help="A folder of meshes (default: the built-in set)."),
    units: str = typer.Option("auto", help="auto (metres unless > 10 units: mm), m, cm or mm."),
    keep: list[str] = typer.Option([], help="Keep this object even if over the volume filter (repeatable)."),
    max_hulls: int = HULLS_OPT,
    max_vertices: int = VERTS_OPT,
    sdf_resolution: int = RES_OPT,
    glob: str | None = typer.Option(
        None,
        help="Only the mesh files this pattern matches under FOLDER (e.g. "
        "'*/mesh.obj'), instead of the rule: one object per subfolder, its main mesh "
        "(named after the folder, or mesh/textured/model), collision parts ignored.",
    ),
):
    """Decompose into hulls and build SDF grids (cached: a second run is instant)."""
    from xhand_mjx.objects.meshio import MESH_SUFFIXES, MeshError, find_mesh_files
    from xhand_mjx.objects.prepare import prepare_builtin, prepare_folder

    settings = _prepare_settings(max_hulls, max_vertices, sdf_resolution, units)
    try:
        if folder is None:
            objs, skipped = prepare_builtin(settings=settings), []
        else:
            if not folder.is_dir():
                _fail(f"{folder} is not a folder")
            found = find_mesh_files(folder, glob)
            typer.echo(
                f"{len(found)} objects under {folder}"
                + (f" matching {glob!r}" if glob else "")
                + (
                    f" ({len(found)} x about a minute to prepare when not cached; --glob picks fewer)"
                    if len(found) > 50
                    else ""
                )
            )
            objs, skipped = prepare_folder(folder, settings, keep=tuple(keep), glob=glob)
    except MeshError as e:
        _fail(str(e))
    typer.echo(f"{'name':<26} {'hulls':>5} {'verts':>5} {'cm^3':>8} {'union/mesh':>10} {'<=2mm':>7} {'s':>6}")
    for o in objs:
        valid = o.hulls.valid
        typer.echo(
            f"{o.name:<26} {int(valid.sum()):>5} {int(o.hulls.counts[valid].max()):>5} {o.volume * 1e6:>8.1f} "
            f"{o.fit['volume_ratio']:>10.3f} {o.fit['coverage_2mm']:>7.1%} "
            f"{'cached' if o.from_cache else f'{o.seconds:.1f}':>6}"
        )
    typer.echo(f"prepared {len(objs)}, skipped {len(skipped)}")
    for s in skipped:
        typer.echo(f"  skipped {s.path}: {s.reason}")
    if not objs:
        _fail(
            f"nothing prepared: {folder} holds no usable mesh file"
            + (" (the reasons above)" if skipped else f" (none of {', '.join(MESH_SUFFIXES)})")
        )
    if skipped:
        raise typer.Exit(code=EXIT_PARTIAL)


@objects_app.command("show")
def objects_show(
    name: str = typer.Argument(..., help="A built-in object name, or a mesh file."),
    out: Path = typer.Option(..., "--out", "-o", help="PNG file to write."),
    max_hulls: int = HULLS_OPT,
    max_vertices: int = VERTS_OPT,
    sdf_resolution: int = RES_OPT,
):
    """Picture of one object: mesh, hulls, an SDF slice. Headless."""
    from xhand_mjx.objects.figure import object_figure
    from xhand_mjx.objects.meshio import MeshError, load_mesh
    from xhand_mjx.objects.prepare import builtin_manifest, prepare_builtin, prepare_mesh

    settings = _prepare_settings(max_hulls, max_vertices, sdf_resolution, "auto")
    _out_image("--out", out, FIGURE_IMAGES)
    try:
        if Path(name).is_file():
            obj = prepare_mesh(load_mesh(Path(name)), settings)
        else:
            known = [e["name"] for e in builtin_manifest()]
            if name not in known:
                _fail(f"unknown object {name!r}: not a file and not a built-in object (see `xhand objects list`)")
            obj = prepare_builtin(settings=settings, names=(name,), progress=False)[0]
    except MeshError as e:
        _fail(f"{name}: {e}")
    typer.echo(f"wrote {object_figure(obj, out)}")


@env_app.command("show")
def env_show(
    out: Path = typer.Option(..., "--out", "-o", help="PNG file to write."),
    hand: str = typer.Option("shadow", help="A built-in hand name or a saved hand."),
    obj: str = typer.Option("mug", "--object", help="A built-in object name."),
    latitude: float = typer.Option(45.0, help="Start pose latitude, degrees (0 side .. 90 top)."),
    longitude: float = typer.Option(0.0, help="Start pose longitude, degrees."),
    steps: int = typer.Option(0, help="Decision steps of the scripted expert before the picture."),
    seed: int = typer.Option(0),
):
    """Picture of one env: hand, object and its IBS points coloured by component. Headless."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from xhand_mjx.env.core import EnvConfig, GraspEnv
    from xhand_mjx.env.expert import scripted_expert
    from xhand_mjx.env.lift import PHASES
    from xhand_mjx.env.render import render_env
    from xhand_mjx.hands.render import save_png
    from xhand_mjx.objects.prepare import builtin_manifest, prepare_builtin

    if obj not in [e["name"] for e in builtin_manifest()]:
        _fail(f"unknown object {obj!r} (see `xhand objects list`)")
    _at_least(0, steps=steps)
    if not 0.0 <= latitude <= 90.0:
        _fail(f"--latitude must be 0..90 degrees (0 side, 90 top), got {latitude}")
    _out_image("--out", out, PIL_IMAGES)
    env = GraspEnv(_load(hand, None), prepare_builtin(names=(obj,), progress=False), EnvConfig())
    with compile_cache.reporting():
        state, obs = jax.jit(
            lambda lib, key: env.init(
                lib, key, jnp.array([0]), jnp.radians(latitude), jnp.radians(longitude), joint_noise=False
            )
        )(env.library, jax.random.PRNGKey(seed))
        step = jax.jit(env.step)
        for _ in range(steps):
            state, obs, _, _ = step(env.library, state, scripted_expert(obs))
    counts = np.asarray(obs.ibs.near_object[0]).tolist()
    typer.echo(
        f"{env.hand.name} on {obj}: phase {PHASES[int(state.phase[0])]}, step {int(state.steps[0])}, "
        f"{int(obs.ibs.valid[0].sum())} IBS points, near-object counts (palm, pinky..thumb) {counts}"
        + (", start pose raised" if bool(state.raised[0]) else "")
    )
    typer.echo(f"wrote {save_png(render_env(env, state, obs, 0), out)}")


def objects_known(objects: str) -> tuple:
    """(split, names, folder) of an --objects value: a built-in split, known object names, or
    a folder of meshes (a path that exists); else a clear error, before any slow work."""
    from xhand_mjx.objects.prepare import builtin_manifest

    if objects in ("train", "test", "all"):
        return (None if objects == "all" else objects), (), None
    if ("/" in objects or Path(objects).is_dir()) and "," not in objects:
        if not Path(objects).is_dir():
            _fail(f"--objects {objects}: no such folder")
        return None, (), Path(objects)
    picked = tuple(o for o in objects.split(",") if o)
    unknown = sorted(set(picked) - {e["name"] for e in builtin_manifest()})
    if unknown or not picked:
        _fail(f"unknown objects {unknown or objects!r} (see `xhand objects list`; a folder of meshes is a path)")
    return None, picked, None


def _objects(objects: str) -> list:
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
        _fail(f"--objects {folder}: {e}")
    for s in skipped:
        typer.echo(f"warning: {s.path}: {s.reason} (left out)", err=True)
    if not prepared:
        _fail(f"--objects {folder}: no usable mesh (see `xhand objects prepare {folder}`)")
    return prepared


def _objects_tag(objects: str) -> str:
    """The --objects value as it names a results file: a split, a folder's name, or "objects"."""
    if objects in ("train", "test", "all"):
        return objects
    return Path(objects).name if objects_known(objects)[2] is not None else "objects"


def _load_policy(run: Path):
    """learn.checkpoint.load_policy of a run folder, a bad or missing one a clear error; its
    warnings (an old policy.json without a weights checksum) one `warning:` line each."""
    import warnings

    from xhand_mjx.learn.checkpoint import CheckpointError, load_policy

    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            loaded = load_policy(run)
    except CheckpointError as e:
        _fail(str(e))
    for w in caught:
        typer.echo(f"warning: {w.message}", err=True)
    return loaded


def _seconds(minutes: float):
    """fit's wall-clock budget of a --minutes option (0: none)."""
    return minutes * 60 if minutes > 0 else None


def _env_config(points: int, physics: dict | None = None):
    """The env config of training and evaluation: the defaults with N IBS points and the lift
    physics the scripted experts were measured with (env.scene.LIFT_PHYSICS: impratio 10), or
    the `physics` a run's policy.json says it trained under."""
    from xhand_mjx.env.core import train_env_config
    from xhand_mjx.env.scene import PhysicsConfig

    try:
        return train_env_config(points, None if physics is None else PhysicsConfig(**physics))
    except (TypeError, ValueError) as e:
        _fail(f"the env settings (the run's physics or --points) do not make an env config: {e}")


SET_OPT = typer.Option(
    [],
    "--set",
    help="A setting by its path, e.g. train.sac.tau=0.01, train.net.point_mlp=64,128 "
    "or env.physics.iterations=4 (repeatable; applied after the other options). Of env, only "
    "env.physics.* (recorded in policy.json, so evaluate and transfer follow it).",
)


def _overridden(sets: list[str], train_default=None, **roots):
    """The configs `roots` (train=TrainConfig, env=EnvConfig) with the `--set` overrides applied
    (xhand_mjx.overrides), in the order given back; a bad one fails naming it. Of the env only
    the physics may change: it is what policy.json records, so that evaluate and transfer run
    the physics the policy trained under. Prints the settings that differ from the defaults
    (`train_default`: the TrainConfig the CLI's defaults make)."""
    from xhand_mjx import overrides

    try:
        out = overrides.apply_all(roots, sets)
    except overrides.OverrideError as e:
        _fail(f"--set {e}")
    if "env" in roots and dataclasses.replace(out["env"], physics=roots["env"].physics) != roots["env"]:
        _fail("--set env.*: only env.physics.* can be set (policy.json records the physics, nothing else of the env)")
    changed = [f"env.{c}" for c in overrides.changed(out["env"], roots["env"])] if "env" in roots else []
    if train_default is not None:
        changed = [f"train.{c}" for c in overrides.changed(out["train"], train_default)] + changed
    if changed:
        typer.echo("settings that differ from the defaults: " + " ".join(changed))
    return tuple(out.values())


def _warn_cpu_envs(envs: int) -> None:
    """A warning where a CPU run asks for env batches that jax 0.10.2 can hang on (README, Tests)."""
    import jax

    from xhand_mjx.env.evaluate import CPU_BATCH

    if jax.default_backend() == "cpu" and envs > CPU_BATCH:
        typer.echo(
            f"warning: --envs {envs} on a CPU: jax 0.10.2 can hang for good stepping 32 or more envs "
            f"at once (README, Tests); {CPU_BATCH} or fewer run safely",
            err=True,
        )


@app.command("train")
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
    objects: str = typer.Option(
        "train",
        help="Built-in split (train, test, all), comma-separated object names, or a folder of "
        "meshes (objects prepare's rules).",
    ),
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
        0.0, help="Stop after this much wall-clock time (saved; run again to continue); 0: no limit."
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
    sets: list[str] = SET_OPT,
):
    """Joint training of one policy over several hands (SAC, expert warm-up); resumable."""
    params = {k: v for k, v in locals().items() if k not in ("ctx", "preset")}  # as typer converted them
    _train(**_with_preset(ctx, preset, params))


def _with_preset(ctx: typer.Context, name: str | None, params: dict) -> dict:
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
        _fail(f"--preset: {e.args[0]}")
    for key, value in chosen.options.items():
        if key not in params:
            _fail(f"preset {name!r} sets {key!r}, which is no option of this command")  # a broken preset
        source = ctx.get_parameter_source(key)  # (typer's click or click's own enum: compared by name)
        if source is None or source.name in ("DEFAULT", "DEFAULT_MAP"):
            params[key] = value
    params["sets"] = [*chosen.sets, *params["sets"]]
    typer.echo(f"preset {name}: {chosen.about}")
    return params


def _train(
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
    sets,
):
    from xhand_mjx.env.core import GraspEnv
    from xhand_mjx.learn.checkpoint import CheckpointError
    from xhand_mjx.learn.train import TrainConfig, check_resume, run_identity, train_joint

    _at_least(
        1,
        steps=steps,
        envs=envs,
        batch=batch,
        updates=updates,
        buffer=buffer,
        points=points,
        save_every=save_every,
        n_step=n_step,
    )
    _at_least(0, warmup=warmup, imitation=imitation, minutes=minutes, validate_every=validate_every)
    if reward_scale <= 0 or length_scale <= 0:
        _fail(f"--reward-scale and --length-scale must be > 0, got {reward_scale} and {length_scale}")
    if buffer < envs:
        _fail(f"--buffer must be >= --envs: one env step writes a row per env, got {buffer} < {envs}")
    _warn_cpu_envs(envs)
    names = [n for n in hand_names.split(",") if n]
    if not names or len(set(names)) != len(names):
        _fail(f"--hands needs distinct hand names, got {hand_names!r}")
    loaded = {n: _load(n, None) for n in names}  # unknown hands fail here, before any slow work
    objects_known(objects)
    adapters = tuple(a for a in learned_adapters.split(",") if a)
    if set(adapters) - set(names):
        _fail(f"--learned-adapters names hands not in --hands: {sorted(set(adapters) - set(names))}")
    config = TrainConfig(envs=envs, batch=batch, updates=updates, buffer=buffer, adapters=adapters, n_step=n_step)
    config = dataclasses.replace(
        config,
        sac=dataclasses.replace(config.sac, bc_weight=imitation, reward_scale=reward_scale),
        net=dataclasses.replace(config.net, length_scale=length_scale, critic_layer_norm=critic_layer_norm),
    )
    config, env_config = _overridden(sets, TrainConfig(), train=config, env=_env_config(points))
    if config.buffer < config.envs:
        _fail(
            f"train.buffer must be >= train.envs: one env step writes a row per env, got "
            f"{config.buffer} < {config.envs}"
        )
    _out_folder("--out", out)
    prepared = _objects(objects)
    try:  # a run folder of another run, or a damaged checkpoint, is refused before the env build
        check_resume(out, run_identity("joint", names, [o.name for o in prepared], env_config, config, seed))
    except CheckpointError as e:
        _fail(str(e))
    typer.echo(f"{len(prepared)} objects; building the envs of {', '.join(names)} ...")
    environments = {n: GraspEnv(loaded[n], prepared, env_config) for n in names}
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
                seconds=_seconds(minutes),
                portable=portable,
                validate_every=validate_every,
            )
    except CheckpointError as e:
        _fail(str(e))
    for name, h in zip(names, state.hands, strict=True):
        typer.echo(f"{name}: {int(h.episodes)} episodes, {int(h.successes)} lifted, {int(h.unstable)} unstable")
    from xhand_mjx.learn.curve import plot_curve

    try:
        curve = f"the learning curve {plot_curve(out / 'log.jsonl', out / 'curve.png', warmup=warmup)}"
    except ValueError as e:  # stopped (--minutes) before the first log line
        curve = f"no learning curve yet ({e})"
    typer.echo(f"{int(state.sac.updates)} updates; checkpoints, log.jsonl and {curve} in {out}")
    if int(state.env_steps) < steps:
        typer.echo(f"stopped at {int(state.env_steps)} of {steps} env steps (--minutes); the same command continues")


@app.command("transfer")
def transfer(
    run: Path = typer.Option(..., "--run", "-r", help="Run folder of xhand train whose policy is transferred."),
    hand_name: str = typer.Option(..., "--hand", help="The new hand: only its learned adapter trains."),
    out: Path = typer.Option(..., "--out", "-o", help="Folder of the transfer run (continued when it has one)."),
    objects: str = typer.Option(
        "train",
        help="Built-in split (train, test, all), comma-separated object names, or a folder of "
        "meshes (objects prepare's rules).",
    ),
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

    _at_least(1, steps=steps, envs=envs, updates=updates)
    _at_least(0, minutes=minutes)
    _warn_cpu_envs(envs)
    net, actor, _, head = _load_policy(run)
    hand = _load(hand_name, None)
    objects_known(objects)
    env_config = _env_config(head["points"], head.get("physics"))
    _out_folder("--out", out)
    prepared = _objects(objects)
    env = GraspEnv(hand, prepared, env_config)
    config = TrainConfig(envs=envs, updates=updates, net=net, adapter=head["adapter"])
    typer.echo(f"transferring the policy of {run} ({head['env_steps']} env steps) to {hand_name}; compiling ...")
    try:
        with compile_cache.reporting():
            _, state = train_transfer(
                actor,
                hand_name,
                env,
                config,
                out,
                steps,
                seed,
                source={"run": str(run.resolve()), "env_steps": head["env_steps"]},
                seconds=_seconds(minutes),
            )
    except CheckpointError as e:
        _fail(str(e))
    h = state.hands[0]
    typer.echo(
        f"{hand_name}: {int(h.episodes)} episodes, {int(h.successes)} lifted, {int(h.unstable)} unstable; "
        f"policy and adapter in {out} (xhand evaluate --run {out} --hand {hand_name})"
    )


def _run_or_expert(run: Path | None, expert: bool, hand_name: str, adapter: str, points: int):
    """(saved policy or None, N points, physics record or None) of a command that acts with a
    run's policy or (--expert) the scripted expert; bad choices fail here, before slow work."""
    if adapter not in ("auto", "learned", "ik"):
        _fail(f"--adapter must be auto, learned or ik, got {adapter!r}")
    _at_least(1, points=points)
    if run is None and not expert:
        _fail("give --run (a training run's folder) or --expert (the scripted expert)")
    if expert and run is None:
        return None, points, None  # the CLI's LIFT_PHYSICS
    saved = _load_policy(run)
    head = saved[3]
    if not expert and adapter == "learned" and hand_name not in head["learned_adapters"]:
        _fail(f"{run} has no learned adapter for {hand_name} (it has: {', '.join(head['learned_adapters']) or 'none'})")
    return saved, head["points"], head.get("physics")  # what the run trained under


def _acting(saved, expert: bool, hand_name: str, env, adapter: str, run: Path | None):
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
        _fail(str(e))
    label = "learned" if "adapter" in params else "ik"
    return policy, params, label, f"{hand_name}, {run.name} at {saved[3]['env_steps']} env steps ({label} adapter)"


@app.command("evaluate")
def evaluate_run(
    run: Path | None = typer.Option(
        None,
        "--run",
        "-r",
        help="Run folder of xhand train (its policy.json / policy.msgpack); the table is written there.",
    ),
    hand_name: str = typer.Option(..., "--hand", help="Hand to evaluate (one the run trained, or a new one)."),
    objects: str = typer.Option(
        "test",
        help="Built-in split (train, test, all), comma-separated object names, or a folder of "
        "meshes (objects prepare's rules).",
    ),
    adapter: str = typer.Option("auto", help="learned, ik (zero-shot), or auto (learned if the run has one)."),
    expert: bool = typer.Option(
        False,
        "--expert",
        help="Evaluate the hand's scripted expert instead of a run's "
        "policy (the baseline; with --run, at that run's N and physics, table there).",
    ),
    points: int = typer.Option(1024, help="IBS points with --expert and no --run (a run's policy uses its own)."),
    out: Path = typer.Option(
        Path("runs/expert"), "--out", "-o", help="Folder of the table with --expert and no --run."
    ),
    seed: int = typer.Option(0),
    batch: int = typer.Option(
        0, help="Envs stepped at once (0: all on a GPU, 16 on a CPU, where jax 0.10.2 can hang at 32 or more)."
    ),
    poses: str = typer.Option(
        "all",
        help="Start poses: all 24 of the 8 x 3 grid, or comma-separated indices "
        "0..23 into it (latitude-major), e.g. 0,9,20.",
    ),
    film: Path | None = typer.Option(
        None,
        help="Also film one episode (the first that lifted, else the first) "
        "as this GIF, with a filmstrip PNG beside it (NAME_strip.png).",
    ),
    film_every: int = typer.Option(2, help="With --film: a frame every this many decision steps."),
    sets: list[str] = SET_OPT,
):
    """A policy over the 8 x 3 grid of start poses: lift success per object (greedy)."""
    import jax

    from xhand_mjx.env import film as filming
    from xhand_mjx.env.core import GraspEnv
    from xhand_mjx.env.evaluate import default_batch, evaluate
    from xhand_mjx.env.poses import grid_angles
    from xhand_mjx.hands.render import save_png

    _at_least(0, batch=batch)
    _at_least(1, film_every=film_every)
    latitude, longitude = grid_angles()
    picked = list(range(len(latitude)))
    if poses != "all":
        try:
            picked = [int(p) for p in poses.split(",") if p.strip()]
        except ValueError:
            _fail(f"--poses must be all or comma-separated indices 0..23, got {poses!r}")
        if not picked or not all(0 <= p < len(latitude) for p in picked):
            _fail(f"--poses must be all or comma-separated indices 0..{len(latitude) - 1}, got {poses!r}")
        latitude, longitude = latitude[picked], longitude[picked]
    if film is not None:
        _out_image("--film", film, (".gif",))
    saved, points, physics = _run_or_expert(run, expert, hand_name, adapter, points)
    folder = out if run is None else run
    hand = _load(hand_name, None)
    env_config = _env_config(points, physics)  # a bad physics record fails here, before the slow work
    (env_config,) = _overridden(sets, env=env_config)  # --set env.physics.*: e.g. the experts under other physics
    _out_folder("--run" if run is not None else "--out", folder)  # the table goes there
    prepared = _objects(objects)
    n = len(prepared) * len(latitude)
    batch = batch or default_batch()
    if film is not None and batch is not None and batch < n:  # before the env build
        _fail(
            f"--film watches all {n} episodes in one batch: give --batch {n} or fewer objects or --poses "
            f"(on a CPU at most 16 envs run safely)"
        )
    env = GraspEnv(hand, prepared, env_config)
    policy, params, label, title = _acting(saved, expert, hand_name, env, adapter, run)
    typer.echo(f"{len(prepared)} objects x {len(latitude)} poses: {title}; compiling ...")
    recorder = filming.Recorder(film_every) if film is not None else None
    with compile_cache.reporting():
        result = evaluate(
            env,
            policy,
            params,
            key=jax.random.PRNGKey(seed),
            latitude=latitude,
            longitude=longitude,
            progress=True,
            batch=batch,
            watch=recorder,
        )
    table = result.table(title)
    tag = _objects_tag(objects)
    path = folder / f"eval_{hand_name}_{label}_{tag}{'' if poses == 'all' else '_poses'}.md"
    path.write_text(table + "\n")  # written first: the result of minutes of work is never lost
    record = {"hand": hand_name, "label": label, "object_set": objects, "object_set_tag": tag, "poses": picked}
    record |= {"seed": seed, "title": title, "points": env.config.ibs.n_points, **result.record()}
    path.with_suffix(".json").write_text(json.dumps(record, indent=1) + "\n")  # what xhand report reads
    typer.echo(table)
    typer.echo(f"written to {path} and {path.with_suffix('.json').name} beside it")
    if recorder is not None:
        lifted = result.success.ravel()
        index = int(lifted.argmax()) if lifted.any() else 0  # env i: object i // P, pose i % P
        images = filming.render_frames(env, *recorder.episode(index))
        strip = film.with_name(f"{film.stem}_strip.png")
        filming.save_gif(images, film)
        save_png(filming.filmstrip(images), strip)
        o, p = divmod(index, len(latitude))
        outcome = "lifted" if lifted[index] else "not lifted"
        typer.echo(f"filmed {result.names[o]} from pose {p} of these ({outcome}): {film} and {strip}")


@app.command("report")
def report(
    run: Path = typer.Option(..., "--run", "-r", help="Run folder holding the eval_*.json of xhand evaluate."),
    out: Path | None = typer.Option(
        None, "--out", "-o", help="Markdown page to write (default: RUN/report.md); the PNG chart beside it (.png)."
    ),
):
    """A run's evaluations on one markdown page and a PNG bar chart beside the paper's numbers:
    per-object and mean success per hand, Q1, episode length, failure modes. No simulation."""
    from xhand_mjx.report import ReportError, load_evaluations, write_report

    if out is not None:
        if out.suffix.lower() != ".md":
            _fail(f"--out {out}: the page is markdown, give a .md file (the chart goes beside it as .png)")
        if out.is_dir():
            _fail(f"--out {out}: is a folder, give a file name")
    try:
        evaluations = load_evaluations(run)  # a bad folder or file is refused before anything is made
    except ReportError as e:
        _fail(str(e))
    if out is not None:
        _out_folder("--out's folder", out.parent)
    page, chart = write_report(run, evaluations, out)
    typer.echo(f"wrote {page} and {chart}")


@app.command("export")
def export(
    run: Path = typer.Option(
        ..., "--run", "-r", help="Run folder of xhand train or transfer (its policy.json / policy.msgpack)."
    ),
    out: Path | None = typer.Option(None, "--out", "-o", help="Export folder (default: RUN/export)."),
):
    """The trained actor and learned adapters as safetensors plus config.json, for PyTorch
    (xhand_mjx.torch_policy.load, from the optional torch extra)."""
    from xhand_mjx.learn.checkpoint import CheckpointError

    try:
        from xhand_mjx.learn.export import export_run
    except ImportError as e:  # safetensors comes with the [torch] extra
        _fail(f"export needs safetensors ({e}): pip install 'xhand_mjx[torch]'")
    try:
        written = export_run(run, _out_folder("--out", out or run / "export"), load_hand=lambda name: _load(name, None))
    except CheckpointError as e:
        _fail(str(e))
    typer.echo(
        f"wrote {', '.join(p.name for p in written)} to {written[-1].parent} (xhand_mjx.torch_policy.load reads it)"
    )


def main() -> None:
    """The `xhand` entry point: an unexpected exception prints its traceback and exits with
    EXIT_INTERNAL, so that a script can tell a bug from bad input (2) or partial work (1)."""
    import sys
    import traceback

    compile_cache.enable()  # before anything compiles, for every command
    try:
        app()
    except Exception:  # noqa: BLE001  (typer re-raises what is not its own or click's)
        traceback.print_exc()
        typer.secho(
            "internal error: the traceback above is a bug of xhand_mjx, please report it", fg=typer.colors.RED, err=True
        )
        sys.exit(EXIT_INTERNAL)


if __name__ == "__main__":
    main()
