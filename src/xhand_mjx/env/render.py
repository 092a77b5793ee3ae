"""Headless pictures of one env: hand, object, floor and the IBS points coloured by component.

The env's state lives on the device as batched MJX arrays; a picture copies one env's qpos and
mocap into the C MuJoCo model of that env's object (env.scene.compile_scene) and draws it with
MuJoCo's offscreen renderer (MUJOCO_GL: see hands/render.py). Two views side by side, along the
thumb axis and along the fingers, looking at the midpoint of the palm centre and the object.
"""

from __future__ import annotations

import mujoco
import numpy as np

from xhand_mjx.env.scene import compile_scene
from xhand_mjx.hands.render import add_sphere

# one colour per component slot: palm, pinky, ring, middle, index, thumb
SLOT_RGBA = np.array(
    [
        [0.35, 0.35, 0.35, 1.0],
        [0.6, 0.2, 0.8, 1.0],
        [0.1, 0.6, 0.9, 1.0],
        [0.1, 0.75, 0.3, 1.0],
        [0.95, 0.7, 0.1, 1.0],
        [0.9, 0.15, 0.15, 1.0],
    ],
    np.float32,
)


def env_arrays(state, obs, index: int) -> dict:
    """One env's arrays, on the host: qpos, mocap, object index, IBS points, valid, slot."""
    pick = lambda x: np.asarray(x[index])
    return {
        "qpos": pick(state.data.qpos),
        "mocap_pos": pick(state.data.mocap_pos),
        "mocap_quat": pick(state.data.mocap_quat),
        "obj": int(pick(state.obj)),
        "points": pick(obs.ibs.points),
        "valid": pick(obs.ibs.valid),
        "slot": pick(obs.ibs.slot),
        "phase": int(pick(state.phase)),
    }


def scene_model(env, obj: int, size: int = 400, points: bool = True) -> mujoco.MjModel:
    """The C MuJoCo model that pictures of object `obj` of `env` are drawn with (its hand
    see-through where the IBS points are drawn); made once for the frames of an episode."""
    model = compile_scene(env.hand, env.bodies[obj], env.config.physics)
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, size)
    model.vis.global_.offheight = max(model.vis.global_.offheight, size)
    model.vis.headlight.ambient[:] = 0.45
    model.vis.headlight.diffuse[:] = 0.6
    hand_geoms = [model.geom(name).id for name in env.hand.sidecar["geom_component"]]
    model.geom_rgba[hand_geoms, 3] = 0.55 if points else 1.0  # see-through: the IBS shows
    return model


def render_env(
    env, state, obs, index: int = 0, size: int = 400, points: bool = True, distance: float = 0.55
) -> np.ndarray:
    """An RGB image (size, 2 size, 3) of env `index` of a batch (GraspEnv, EnvState, Obs)."""
    a = env_arrays(state, obs, index)
    return draw_arrays(env, scene_model(env, a["obj"], size, points), a, size, points, distance)


def draw_arrays(
    env, model: mujoco.MjModel, a: dict, size: int = 400, points: bool = True, distance: float = 0.55
) -> np.ndarray:
    """The picture of one env's arrays `a` (env_arrays' dict) with its object's `scene_model`."""
    data = mujoco.MjData(model)
    data.qpos[:] = a["qpos"]
    data.mocap_pos[:], data.mocap_quat[:] = a["mocap_pos"], a["mocap_quat"]
    mujoco.mj_forward(model, data)
    palm = data.site_xpos[model.site("kp_palm_centre").id]
    axes = data.xmat[env.palm_body].reshape(3, 3)  # columns: palm normal, thumb, fingers
    obj = data.xpos[env.obj_body]
    camera = mujoco.MjvCamera()
    camera.lookat[:] = (palm + obj) / 2
    camera.distance = distance
    # look along the thumb axis (the fingers' curl in profile) and along the fingers, each
    # projected on the floor (the palm normal when the other is vertical)
    views = []
    for k in (1, 2):
        a_xy = axes[:2, k] if np.linalg.norm(axes[:2, k]) > 0.3 else axes[:2, 0]
        views.append((np.degrees(np.arctan2(a_xy[1], a_xy[0])), -20.0))
    tiles = []
    with mujoco.Renderer(model, height=size, width=size) as renderer:
        for azimuth, elevation in views:
            camera.azimuth, camera.elevation = azimuth, elevation
            renderer.update_scene(data, camera)
            if points:
                for p, s in zip(a["points"][a["valid"]], a["slot"][a["valid"]]):
                    add_sphere(renderer.scene, p, 0.0015, SLOT_RGBA[s])
            tiles.append(renderer.render().copy())
    return np.concatenate(tiles, axis=1)
