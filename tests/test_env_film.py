"""The episode film's pictures (env.film): the filmstrip picks frames evenly, first and last
included, in a grid; the GIF holds every frame."""

import numpy as np
from PIL import Image

from xhand_mjx.env.film import filmstrip, save_gif


def frames(n, h=4, w=6):
    return [np.full((h, w, 3), i, np.uint8) for i in range(n)]


def test_filmstrip_spreads_frames_evenly_in_a_grid():
    strip = filmstrip(frames(11), count=6, columns=2)
    assert strip.shape == (3 * 4, 2 * 6, 3)
    tiles = [strip[r * 4, c * 6, 0] for r in range(3) for c in range(2)]
    assert tiles == [0, 2, 4, 6, 8, 10]  # row by row, first and last frame included
    short = filmstrip(frames(3), count=6, columns=2)  # fewer frames than asked: each once, padded white
    assert short.shape == (2 * 4, 2 * 6, 3) and short[4, 6, 0] == 255 and short[4, 0, 0] == 2


def test_the_gif_holds_every_frame(tmp_path):
    path = save_gif(frames(5, 8, 8), tmp_path / "e.gif")
    with Image.open(path) as gif:
        assert gif.n_frames == 5


def test_the_recorder_keeps_every_kth_step_and_the_end_and_cuts_each_episode_at_its_end():
    from types import SimpleNamespace

    import jax.numpy as jnp

    from xhand_mjx.env.film import Recorder
    from xhand_mjx.env.lift import DONE, REACH

    def batch(step, phases):
        e = len(phases)
        data = SimpleNamespace(
            qpos=jnp.full((e, 3), float(step)), mocap_pos=jnp.zeros((e, 1, 3)), mocap_quat=jnp.zeros((e, 1, 4))
        )
        obs = SimpleNamespace(
            ibs=SimpleNamespace(
                points=jnp.zeros((e, 5, 3)), valid=jnp.ones((e, 5), bool), slot=jnp.zeros((e, 5), jnp.int32)
            )
        )
        return SimpleNamespace(data=data, obj=jnp.arange(e), phase=jnp.asarray(phases)), obs

    recorder = Recorder(every=3)
    for step in range(8):  # env 0 ends at step 4, env 1 at step 7 (the last: kept although 7 % 3 != 0)
        phases = [DONE if step >= 4 else REACH, DONE if step >= 7 else REACH]
        recorder(step, *batch(step, phases))
    assert recorder.steps == [0, 3, 6, 7]
    frames, steps = recorder.episode(0)
    assert steps == [0, 3, 6] and frames[-1]["phase"] == DONE and frames[0]["obj"] == 0
    frames, steps = recorder.episode(1)
    assert steps == [0, 3, 6, 7] and float(frames[2]["qpos"][0]) == 6.0 and frames[0]["obj"] == 1
