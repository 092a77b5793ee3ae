"""Headless pictures of hands: the rest pose, keypoints (red) and virtual contact points (blue).

Rendering uses MuJoCo's own renderer through an offscreen GL context. On a machine without a
display, MUJOCO_GL selects the backend: `egl` (GPU or Mesa) or `osmesa` (software; Debian package
libosmesa6). `xhand_mjx/__init__.py` picks one that works before mujoco is imported.
"""

from __future__ import annotations

import copy
from pathlib import Path

import mujoco
import numpy as np

from xhand_mjx.hands.hand import Hand

KEYPOINT_RGBA = np.array([0.95, 0.05, 0.05, 1.0], np.float32)
CONTACT_RGBA = np.array([0.1, 0.3, 0.95, 1.0], np.float32)


def add_sphere(scene: mujoco.MjvScene, pos, radius: float, rgba) -> None:
    """A marker sphere (world position `pos`, m; RGBA) added to a renderer's scene, while it has room."""
    if scene.ngeom >= scene.maxgeom:
        return
    mujoco.mjv_initGeom(
        scene.geoms[scene.ngeom],
        mujoco.mjtGeom.mjGEOM_SPHERE,
        np.array([radius, 0, 0]),
        np.asarray(pos, float),
        np.eye(3).reshape(9),
        np.asarray(rgba, np.float32),
    )
    scene.ngeom += 1


def render_hand(
    hand: Hand,
    width: int = 480,
    height: int = 480,
    azimuth: float = 160.0,
    elevation: float = -25.0,
    markers: bool = True,
) -> np.ndarray:
    """An RGB image (height, width, 3) of the hand at rest, seen from the palm side."""
    model, data = copy.copy(hand.model), hand.rest_data()  # a copy: the picture's settings stay here
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    camera = mujoco.MjvCamera()
    hand_geoms = [model.geom(name).id for name in hand.sidecar["geom_component"]]
    lo = np.min([data.geom_xpos[g] - model.geom_rbound[g] for g in hand_geoms], axis=0)
    hi = np.max([data.geom_xpos[g] + model.geom_rbound[g] for g in hand_geoms], axis=0)
    camera.lookat[:] = (lo + hi) / 2
    camera.distance = 1.2 * float(np.linalg.norm(hi - lo))
    camera.azimuth, camera.elevation = azimuth, elevation
    if markers:  # see-through hand, so that keypoints inside the phalanges show
        model.geom_rgba[hand_geoms, 3] = 0.45
    model.vis.headlight.ambient[:] = 0.45
    model.vis.headlight.diffuse[:] = 0.6
    with mujoco.Renderer(model, height=height, width=width) as renderer:
        renderer.enable_segmentation_rendering()
        renderer.update_scene(data, camera)
        background = renderer.render()[..., 0] < 0  # object id -1: nothing drawn there
        renderer.disable_segmentation_rendering()
        renderer.update_scene(data, camera)
        if markers:
            for sid in hand.keypoint_site_ids:
                add_sphere(renderer.scene, data.site_xpos[sid], 0.005, KEYPOINT_RGBA)
            for cp in hand.sidecar["contact_points"]:
                bid = model.body(cp["body"]).id
                pos = data.xpos[bid] + data.xmat[bid].reshape(3, 3) @ np.asarray(cp["pos"])
                add_sphere(renderer.scene, pos, 0.0025, CONTACT_RGBA)
        image = renderer.render().copy()
    image[background] = 255  # white background reads better in docs than MuJoCo's black
    return image


def save_png(image: np.ndarray, path: Path) -> Path:
    from PIL import Image

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(image).save(path)
    return path


def render_row(hands: list[Hand], size: int = 360) -> np.ndarray:
    """The hands side by side, each labelled with its name and DoF per finger."""
    from PIL import Image, ImageDraw

    tiles = []
    for hand in hands:
        tile = Image.fromarray(render_hand(hand, size, size))
        draw = ImageDraw.Draw(tile)
        draw.text((10, 8), hand.title, fill=(0, 0, 0))
        draw.text((10, 22), f"DoF {hand.finger_dof} = {hand.total_dof}", fill=(0, 0, 0))
        tiles.append(np.asarray(tile))
    return np.concatenate(tiles, axis=1)
