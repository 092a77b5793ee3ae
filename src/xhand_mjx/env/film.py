"""One episode of a policy as pictures: an animated GIF and a filmstrip PNG.

`record` runs a single env (one object, one start pose) with the policy the way env.evaluate
does (the same compiled env step, greedy policy, the lift test after a stop) and keeps env 0's
state every few decision steps; `render_frames` draws them with env.render (both views, the
IBS points by component, a caption with the step and the phase), `save_gif` and `filmstrip`
write the two files. The policy has env.evaluate's form: `policy(params, obs, key) -> actions`
or `(actions, joint changes)`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from xhand_mjx.env.evaluate import jit_policy, step_budget
from xhand_mjx.env.lift import DONE, PHASES


@dataclasses.dataclass
class Episode:
    frames: list  # (EnvState, Obs) of the one env, on the host, every `every` steps and the last
    steps: list  # the decision step of each frame
    success: bool  # the lift test succeeded
    stopped: bool  # the policy stopped (a lift test ran)
    q1: float  # Q1 at the stop (0 without one)
    length: int  # decision steps of the policy phase


def record(env, policy, params, obj: int, latitude: float, longitude: float, key=None, every: int = 2) -> Episode:
    """Runs one episode of `policy` on object index `obj` of `env` from the start pose
    (latitude, longitude) in radians, keeping a frame every `every` decision steps."""
    key = jax.random.PRNGKey(0) if key is None else key
    k_init, key = jax.random.split(key)
    state, obs = env.jit_init(env.library, k_init, jnp.array([obj], jnp.int32), jnp.array([latitude], jnp.float32),
                              jnp.array([longitude], jnp.float32), joint_noise=False)
    act = jit_policy(policy)
    frames, steps, stopped = [jax.device_get((state, obs))], [0], False
    for t in range(step_budget(env, 1)):
        key, k_act = jax.random.split(key)
        out = act(params, obs, k_act)
        action, joint_change = out if isinstance(out, tuple) else (out, None)
        state, obs, _, flags = env.jit_step(env.library, state, action, joint_change)
        stopped |= bool(flags["terminate"][0])
        done = bool(state.phase[0] == DONE)
        if (t + 1) % every == 0 or done:
            frames.append(jax.device_get((state, obs)))
            steps.append(t + 1)
        if done:
            break
    length = int(state.length[0]) if int(state.length[0]) > 0 else int(state.steps[0])
    return Episode(frames=frames, steps=steps, success=bool(state.success[0]), stopped=stopped,
                   q1=float(state.q1[0]) if stopped else 0.0, length=length)


def render_frames(env, episode: Episode, size: int = 240, points: bool = True) -> list[np.ndarray]:
    """RGB images (size, 2 size, 3) of the episode's frames, each captioned with its decision
    step and lift phase (one scene model for all of them)."""
    from PIL import Image, ImageDraw

    from xhand_mjx.env.render import render_env, scene_model

    state0 = episode.frames[0][0]
    model = scene_model(env, int(np.asarray(state0.obj)[0]), size, points)
    images = []
    for (state, obs), step in zip(episode.frames, episode.steps, strict=True):
        picture = Image.fromarray(render_env(env, state, obs, 0, size, points, model=model))
        phase = PHASES[int(np.asarray(state.phase)[0])]
        ImageDraw.Draw(picture).text((6, 4), f"step {step}  {phase}", fill=(255, 255, 255))
        images.append(np.asarray(picture))
    return images


def save_gif(images: list[np.ndarray], path: Path, fps: float = 8.0) -> Path:
    """An animated GIF of the images (looping, the last frame held a second)."""
    from PIL import Image

    path = Path(path)
    frames = [Image.fromarray(a) for a in images]
    durations = [int(1000 / fps)] * (len(frames) - 1) + [1000]
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=durations, loop=0)
    return path


def filmstrip(images: list[np.ndarray], count: int = 6, columns: int = 2) -> np.ndarray:
    """`count` frames spread evenly over the episode (first and last included) in a grid of
    `columns` columns, read row by row."""
    pick = np.unique(np.linspace(0, len(images) - 1, min(count, len(images))).round().astype(int))
    tiles = [images[i] for i in pick]
    tiles += [np.full_like(tiles[0], 255)] * (-len(tiles) % columns)
    rows = [np.concatenate(tiles[r:r + columns], axis=1) for r in range(0, len(tiles), columns)]
    return np.concatenate(rows, axis=0)
