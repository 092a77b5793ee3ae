"""`xhand hands`: list, show, render and build the built-in and external hands."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from xhand_mjx.cli.checks import PIL_IMAGES, at_least, fail, out_folder, out_image
from xhand_mjx.cli.loaders import MAPPING_OPT, load_hand

app = typer.Typer(no_args_is_help=True, help="Built-in and external hands.")


@app.command("list")
def hands_list(
    external: bool = typer.Option(False, help="Also list the mujoco-mjx Shadow hand (external path)."),
):
    """Name, fingers, DoF per finger (pinky -> thumb) and total DoF of every built-in hand."""
    from xhand_mjx import hands

    names = hands.builtin_names() + (["mjx_shadow"] if external else [])
    rows = [load_hand(n, None).summary() for n in names]
    header = f"{'hand':<11} {'fingers':<34} {'DoF per finger':<18} {'DoF':>4} {'joints':>6} {'mass kg':>8}"
    typer.echo(header)
    typer.echo("-" * len(header))
    for r in rows:
        fingers = ",".join(r["fingers"])
        dof = "(" + ",".join(str(x) for x in r["dof_per_finger"]) + ")"
        typer.echo(f"{r['name']:<11} {fingers:<34} {dof:<18} {r['total_dof']:>4} {r['joints']:>6} {r['mass_kg']:>8.3f}")


@app.command("show")
def hands_show(
    name: str = typer.Argument(..., help="Built-in hand, saved .xml, or (with --mapping) an MJCF/URDF."),
    mapping: Path | None = MAPPING_OPT,
    as_json: bool = typer.Option(False, "--json", help="Print the whole sidecar as JSON."),
):
    """Structure of one hand: fingers, joints, couplings, keypoints, contact points."""
    hand = load_hand(name, mapping)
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


@app.command("render")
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

    at_least(1, size=size)
    out_image("--out", out, PIL_IMAGES)
    try:
        if name == "all":
            image = render_row([load_hand(n, None) for n in hands.builtin_names()], size)
        else:
            image = render_hand(load_hand(name, mapping), size, size)
    except Exception as e:  # GL context failures come from the platform, not from the hand
        if isinstance(e, typer.Exit):
            raise
        fail(f"rendering failed ({type(e).__name__}: {e}); on a headless machine try MUJOCO_GL=egl or MUJOCO_GL=osmesa")
    typer.echo(f"wrote {save_png(image, out)}")


@app.command("build")
def hands_build(
    out: Path = typer.Option(None, "--out", "-o", help="Folder to write (default: the package's data/hands_mjcf/)."),
):
    """Regenerate data/hands_mjcf/<hand>.xml and <hand>.json from the built-in specs."""
    from xhand_mjx import hands

    if out is not None:
        out_folder("--out", out)
    try:
        written = hands.build_all(out) if out is not None else hands.build_all()
    except hands.HandError as e:
        fail(str(e))
    for p in written:
        typer.echo(f"wrote {p}")
