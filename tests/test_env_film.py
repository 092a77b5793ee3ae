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
