"""Episodes of an evaluation as pictures: an animated GIF and a filmstrip PNG.

A `Recorder` watches an evaluation (env.evaluate.evaluate's `watch`): every few decision steps
it copies to the host what a picture needs of every env (env.render.env_arrays: qpos, mocap,
IBS points, phase). Filming costs the evaluation no other program: the episodes are the
evaluation's own. `render_frames` then draws one env's frames with env.render (both views, the
IBS points by component, a caption with the step and the phase); `save_gif` and `filmstrip`
write the two files.
"""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np

from xhand_mjx.env.lift import DONE, PHASES


class Recorder:
    """Keeps every `every`-th decision step of every env of a watched evaluation (and the step
    where the last episode ends): `frames[k]` is a dict of host arrays with a leading env axis,
    `steps[k]` its decision step."""

    def __init__(self, every: int = 2):
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        self.every, self.frames, self.steps = every, [], []

    def __call__(self, step: int, state, obs) -> None:
        if step % self.every and not bool(jax.numpy.all(state.phase == DONE)):
            return
        self.frames.append(
            jax.device_get(
                {
                    "qpos": state.data.qpos,
                    "mocap_pos": state.data.mocap_pos,
                    "mocap_quat": state.data.mocap_quat,
                    "obj": state.obj,
                    "points": obs.ibs.points,
                    "valid": obs.ibs.valid,
                    "slot": obs.ibs.slot,
                    "phase": state.phase,
                }
            )
        )
        self.steps.append(step)

    def episode(self, index: int) -> tuple[list[dict], list[int]]:
        """Env `index`'s frames (one env's arrays each, env.render.env_arrays' form) up to and
        including the first where its episode is over, and their steps."""
        frames, steps = [], []
        for frame, step in zip(self.frames, self.steps, strict=True):
            one = {k: (int(v[index]) if k in ("obj", "phase") else v[index]) for k, v in frame.items()}
            frames.append(one)
            steps.append(step)
            if one["phase"] == DONE:
                break
        return frames, steps


def render_frames(env, frames: list[dict], steps: list[int], size: int = 240, points: bool = True) -> list[np.ndarray]:
    """RGB images (size, 2 size, 3) of one env's frames (Recorder.episode), each captioned with
    its decision step and lift phase; one scene model for all of them."""
    from PIL import Image, ImageDraw

    from xhand_mjx.env.render import draw_arrays, scene_model

    model = scene_model(env, frames[0]["obj"], size, points)
    images = []
    for arrays, step in zip(frames, steps, strict=True):
        picture = Image.fromarray(draw_arrays(env, model, arrays, size, points))
        ImageDraw.Draw(picture).text((6, 4), f"step {step}  {PHASES[arrays['phase']]}", fill=(255, 255, 255))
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
    rows = [np.concatenate(tiles[r : r + columns], axis=1) for r in range(0, len(tiles), columns)]
    return np.concatenate(rows, axis=0)
