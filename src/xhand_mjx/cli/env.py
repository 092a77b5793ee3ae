"""`xhand env show`: a picture of one grasping env after some scripted-expert steps."""

from __future__ import annotations

from pathlib import Path

import typer

from xhand_mjx import compile_cache
from xhand_mjx.cli.checks import PIL_IMAGES, at_least, fail, out_image
from xhand_mjx.cli.loaders import load_hand

app = typer.Typer(no_args_is_help=True, help="The grasping environment.")


@app.command("show")
def env_show(
    out: Path = typer.Option(..., "--out", "-o", help="PNG file to write."),
    hand: str = typer.Option("shadow", help="A built-in hand name or a saved hand."),
    obj: str = typer.Option("mug", "--object", help="A built-in object name."),
    latitude: float = typer.Option(45.0, help="Start pose latitude, degrees (0 side .. 90 top)."),
    longitude: float = typer.Option(0.0, help="Start pose longitude, degrees."),
    steps: int = typer.Option(0, help="Decision steps of the hand's scripted expert (expert_for) before the picture."),
    seed: int = typer.Option(0),
):
    """Picture of one env: hand, object and its IBS points coloured by component. Headless."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from xhand_mjx.env.core import EnvConfig, GraspEnv
    from xhand_mjx.env.expert import expert_for, scripted_expert
    from xhand_mjx.env.lift import PHASES
    from xhand_mjx.env.render import render_env
    from xhand_mjx.hands.render import save_png
    from xhand_mjx.objects.prepare import builtin_manifest, prepare_builtin

    if obj not in [e["name"] for e in builtin_manifest()]:
        fail(f"unknown object {obj!r} (see `xhand objects list`)")
    at_least(0, steps=steps)
    if not 0.0 <= latitude <= 90.0:
        fail(f"--latitude must be 0..90 degrees (0 side, 90 top), got {latitude}")
    out_image("--out", out, PIL_IMAGES)
    env = GraspEnv(load_hand(hand, None), prepare_builtin(names=(obj,), progress=False), EnvConfig())
    with compile_cache.reporting():
        state, obs = jax.jit(
            lambda lib, key: env.init(
                lib, key, jnp.array([0]), jnp.radians(latitude), jnp.radians(longitude), joint_noise=False
            )
        )(env.library, jax.random.PRNGKey(seed))
        step = jax.jit(env.step)
        expert = expert_for(env.hand.name)  # the hand's scripted expert, as training and evaluate use
        for _ in range(steps):
            state, obs, _, _ = step(env.library, state, scripted_expert(obs, expert, env.config.rewards))
    counts = np.asarray(obs.ibs.near_object[0]).tolist()
    typer.echo(
        f"{env.hand.name} on {obj}: phase {PHASES[int(state.phase[0])]}, step {int(state.steps[0])}, "
        f"{int(obs.ibs.valid[0].sum())} IBS points, near-object counts (palm, pinky..thumb) {counts}"
        + (", start pose raised" if bool(state.raised[0]) else "")
    )
    typer.echo(f"wrote {save_png(render_env(env, state, obs, 0), out)}")
