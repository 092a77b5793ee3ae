"""The rest orientation (objects.rest) against hand-worked shapes and C MuJoCo.

Each shape is a point set whose convex hull is the body, its centre of mass set at the frame
origin. The reference: C MuJoCo drops the body 1 mm onto a floor in the chosen orientation and
steps it 1 s; an object at rest stays where it was put.
"""

import mujoco
import numpy as np
import pytest

from xhand_mjx.objects.rest import rest_facets, rest_rotation


def cuboid(hx, hy, hz, z0=0.0):
    return np.array([[sx * hx, sy * hy, z0 + sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])


def square(h, z):
    return np.array([[sx * h, sy * h, z] for sx in (-1, 1) for sy in (-1, 1)])


QUARTER_Y = np.array([[0.0, 0, 1], [0, 1, 0], [-1, 0, 0]])  # authored "lying on its side": z -> x
# a cup-like frustum (foot half-width 1 cm at z = -1 cm, rim 4 cm at z = +3 cm), authored lying
CUP_LYING = np.concatenate([square(0.01, -0.01), square(0.04, 0.03)]) @ QUARTER_Y.T


def drop_in_c_mujoco(points: np.ndarray, rot: np.ndarray, seconds: float = 1.0):
    """(turn in degrees, height change in m) of a body with hull `points` put at rest in
    orientation `rot` 1 mm above a floor, after `seconds` of C MuJoCo."""
    placed = points @ rot.T
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.reshape(-1))
    verts = " ".join(f"{v:.6f}" for v in points.reshape(-1))
    xml = f"""<mujoco><option timestep="0.002"/>
      <asset><mesh name="hull" vertex="{verts}"/></asset>
      <worldbody><geom type="plane" size="1 1 0.1"/>
        <body pos="0 0 {0.001 - placed[:, 2].min():.6f}" quat="{" ".join(map(str, quat))}"><freejoint/>
          <inertial pos="0 0 0" mass="0.1" diaginertia="2e-5 2e-5 2e-5"/>
          <geom type="mesh" mesh="hull"/></body></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    z0 = d.qpos[2] - 0.001
    for _ in range(int(seconds / m.opt.timestep)):
        mujoco.mj_step(m, d)
    q = np.zeros(4)
    mujoco.mju_negQuat(q, quat)
    rel = np.zeros(4)
    mujoco.mju_mulQuat(rel, d.qpos[3:7], q)
    return float(np.degrees(2 * np.arccos(min(1.0, abs(rel[0]))))), float(d.qpos[2] - z0)


def test_an_object_on_its_base_is_left_as_it_is():
    np.testing.assert_allclose(rest_rotation(cuboid(0.03, 0.02, 0.015)), np.eye(3), atol=1e-12)
    # the hull's facets: the six faces, each tipping where the centre passes its nearest edge
    tips = sorted(np.degrees(t) for _, t, _ in rest_facets(cuboid(0.03, 0.02, 0.015)))
    want = sorted(
        np.degrees(np.arctan2(min(a, b), h))
        for a, b, h in [(0.03, 0.02, 0.015)] * 2 + [(0.03, 0.015, 0.02)] * 2 + [(0.02, 0.015, 0.03)] * 2
    )
    np.testing.assert_allclose(tips, want, atol=1e-9)


def test_a_thin_plate_on_its_edge_is_laid_flat():
    plate = cuboid(0.05, 0.003, 0.04)  # 6 mm thick, standing 8 cm tall: tips at 4.3 degrees
    rot = rest_rotation(plate)
    assert np.isclose(np.linalg.det(rot), 1.0) and np.allclose(rot @ rot.T, np.eye(3), atol=1e-12)
    assert abs(rot[2, 1]) == pytest.approx(1.0)  # its thin axis (y) is now vertical
    assert -(plate @ rot.T)[:, 2].min() == pytest.approx(0.003)  # the centre 3 mm up
    turn, dz = drop_in_c_mujoco(plate, rot)
    assert turn < 0.5 and abs(dz) < 5e-4
    # as authored, tilted past its 4.3 degrees, it topples: C MuJoCo agrees the edge is no rest
    c, s = np.cos(0.1), np.sin(0.1)  # 5.7 degrees
    tilt = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    assert drop_in_c_mujoco(plate, tilt)[0] > 45.0


def test_a_lying_cup_stands_on_its_foot_not_its_rim():
    """Both ends are a quarter turn away; the foot holds the centre lower (1 cm, not 3 cm)."""
    rot = rest_rotation(CUP_LYING)
    placed = CUP_LYING @ rot.T
    foot = placed[:4]  # the foot's corners are the lowest points
    np.testing.assert_allclose(foot[:, 2], placed[:, 2].min(), atol=1e-9)
    assert -placed[:, 2].min() == pytest.approx(0.01)
    turn, dz = drop_in_c_mujoco(CUP_LYING, rot)
    assert turn < 0.5 and abs(dz) < 5e-4


def test_a_point_down_octahedron_is_set_on_a_face():
    octa = np.concatenate([np.eye(3), -np.eye(3)]) * 0.03
    rot = rest_rotation(octa)
    placed = octa @ rot.T
    assert np.sum(np.isclose(placed[:, 2], placed[:, 2].min(), atol=1e-9)) == 3  # a face, not a vertex
    turn, dz = drop_in_c_mujoco(octa, rot)
    assert turn < 0.5 and abs(dz) < 5e-4


def test_no_resting_facet_is_an_error():
    with pytest.raises(ValueError, match="centre of mass"):
        rest_rotation(cuboid(0.01, 0.01, 0.01, z0=0.05))  # the centre of mass outside the hull
