"""Primitive collision geometry for hands: stand-ins for meshes, virtual contact points.

MJX collides capsules, spheres and boxes cheaply and refuses box-cylinder and box-ellipsoid pairs
(docs/method.md §2.3), and the IBS needs an analytic hand distance, so every hand geom must be one of
those three. `replace_with_primitive` fits a stand-in to anything else:

* mesh: principal axes of its vertices; a box when the mesh is flat (smallest extent < half the
  middle one, e.g. a palm plate), else a capsule along the longest axis whose radius is the 95th
  percentile of the vertices' distances to that axis (a bounding capsule is too fat for the
  square-ish cross-sections of real phalanx meshes);
* cylinder: the capsule of the same radius and overall length;
* ellipsoid: a capsule along its longest semi-axis with the middle semi-axis as radius.
"""

from __future__ import annotations

import mujoco
import numpy as np

from xhand_mjx.hands.errors import HandError

GT = mujoco.mjtGeom
PRIMITIVES = (GT.mjGEOM_CAPSULE, GT.mjGEOM_SPHERE, GT.mjGEOM_BOX)
MIN_HALF_LENGTH = 1e-4  # m; a capsule this short is a sphere to every consumer


def _mat(quat) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, np.asarray(quat, float))
    return m.reshape(3, 3)


def _quat(rot) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, float).reshape(9))
    return q


def _set_capsule(g, a, b, radius) -> None:
    g.type = GT.mjGEOM_CAPSULE
    g.meshname = ""
    g.pos, g.quat = [0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]  # fromto alone places the capsule
    g.fromto = np.concatenate([a, b])
    g.size = [radius, 0, 0]


def fit_mesh_primitive(verts_body: np.ndarray) -> dict:
    """Fits a box (flat meshes) or a capsule to mesh vertices given in the body frame.

    Returns {"type": "box", "pos", "rot", "half"} or {"type": "capsule", "a", "b", "radius"}.
    """
    c = verts_body.mean(axis=0)
    x = verts_body - c
    _, evecs = np.linalg.eigh(x.T @ x)
    axes = evecs[:, ::-1]  # longest first
    if np.linalg.det(axes) < 0:
        axes[:, 2] *= -1
    local = x @ axes
    lo, hi = local.min(axis=0), local.max(axis=0)
    extent = hi - lo
    if extent[2] < 0.5 * extent[1]:
        lo, hi = np.percentile(local, 1, axis=0), np.percentile(local, 99, axis=0)
        centre = c + axes @ ((lo + hi) / 2)
        return {"type": "box", "pos": centre, "rot": axes, "half": (hi - lo) / 2}
    t = local[:, 0]
    radius = float(np.percentile(np.linalg.norm(local[:, 1:], axis=1), 95))
    t0, t1 = t.min() + radius, t.max() - radius
    if t1 - t0 < 2 * MIN_HALF_LENGTH:
        mid = (t.min() + t.max()) / 2
        t0, t1 = mid - MIN_HALF_LENGTH, mid + MIN_HALF_LENGTH
        radius = max(radius, (t.max() - t.min()) / 2)
    axis = axes[:, 0]
    return {"type": "capsule", "a": c + axis * t0, "b": c + axis * t1, "radius": radius}


def replace_with_primitive(g, model: mujoco.MjModel, hand: str) -> None:
    """Turns spec geom `g` into a capsule/sphere/box stand-in, using compiled `model` for its data."""
    gtype = g.type
    if gtype in PRIMITIVES:
        return
    try:
        gid = model.geom(g.name).id
    except KeyError:
        raise HandError(f"hand {hand!r}: geom {g.name!r} vanished on compile") from None
    pos, rot = model.geom_pos[gid], _mat(model.geom_quat[gid])
    size = model.geom_size[gid]
    if gtype == GT.mjGEOM_MESH:
        mid = model.geom_dataid[gid]
        adr, num = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
        verts = model.mesh_vert[adr : adr + num] @ rot.T + pos
        fit = fit_mesh_primitive(verts)
        if fit["type"] == "box":
            g.type, g.meshname = GT.mjGEOM_BOX, ""
            g.fromto = np.full(6, np.nan)
            g.pos, g.quat, g.size = fit["pos"], _quat(fit["rot"]), fit["half"]
        else:
            _set_capsule(g, fit["a"], fit["b"], fit["radius"])
    elif gtype == GT.mjGEOM_CYLINDER:
        r, h = size[0], size[1]
        half = max(h - r, MIN_HALF_LENGTH)
        _set_capsule(g, pos - rot[:, 2] * half, pos + rot[:, 2] * half, r)
    elif gtype == GT.mjGEOM_ELLIPSOID:
        order = np.argsort(size)[::-1]
        r = size[order[1]]
        half = max(size[order[0]] - r, MIN_HALF_LENGTH)
        axis = rot[:, order[0]]
        _set_capsule(g, pos - axis * half, pos + axis * half, r)
    else:
        raise HandError(
            f"hand {hand!r}: geom {g.name!r} has type {mujoco.mjtGeom(gtype).name}, which a hand cannot use"
        )


def signed_distance_local(gtype: int, size: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Signed distance (m, negative inside) from points p (..., 3) in a geom's frame to the geom."""
    if gtype == GT.mjGEOM_SPHERE:
        return np.linalg.norm(p, axis=-1) - size[0]
    if gtype == GT.mjGEOM_CAPSULE:
        z = np.clip(p[..., 2], -size[1], size[1])
        q = p.copy()
        q[..., 2] -= z
        return np.linalg.norm(q, axis=-1) - size[0]
    if gtype == GT.mjGEOM_BOX:
        q = np.abs(p) - size[:3]
        outside = np.linalg.norm(np.maximum(q, 0), axis=-1)
        return outside + np.minimum(q.max(axis=-1), 0)
    raise ValueError(f"not a hand primitive: {gtype}")


def _candidates(gtype: int, size: np.ndarray, n: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Surface points (geom frame) with outward normals on the side of direction n."""
    if gtype == GT.mjGEOM_SPHERE:
        return [(size[0] * n, n)]
    if gtype == GT.mjGEOM_CAPSULE:
        perp = n - n[2] * np.array([0, 0, 1.0])
        if np.linalg.norm(perp) < 0.3:  # palmar side is along the axis: only the end cap faces it
            cap = np.array([0, 0, np.sign(n[2]) * size[1]])
            return [(cap + size[0] * n, n)]
        perp /= np.linalg.norm(perp)
        h = size[1]
        ts = [0.0] if h < size[0] else [-h / 2, h / 2]
        return [(np.array([0, 0, t]) + size[0] * perp, perp) for t in ts]
    # box: the face whose outward normal is closest to n, a grid on it
    k = int(np.argmax(np.abs(n)))
    sign = np.sign(n[k])
    if abs(n[k]) < 0.5:
        return []
    normal = np.zeros(3)
    normal[k] = sign
    u, v = [i for i in range(3) if i != k]
    out = []
    grid_u = (-2 / 3, 0, 2 / 3) if size[u] > 0.01 else (0,)
    grid_v = (-2 / 3, 0, 2 / 3) if size[v] > 0.01 else (0,)
    for a in grid_u:
        for b in grid_v:
            p = np.zeros(3)
            p[k] = sign * size[k]
            p[u], p[v] = a * size[u], b * size[v]
            out.append((p, normal))
    return out


def contact_points(model, data, component_of: dict, palmar_axis: dict) -> list[dict]:
    """Virtual contact points for Q1: on the palmar side of every collision geom of the hand.

    Each point lies on its geom's surface where the outward normal faces the body's palmar axis;
    points buried inside another geom of the same body are dropped. Returned in body frames.
    """
    out = []
    for body, comp in component_of.items():
        bid = model.body(body).id
        gids = [g for g in range(model.ngeom) if model.geom_bodyid[g] == bid]
        n_body = np.asarray(palmar_axis[body], float)
        for g in gids:
            rot, pos = _mat(model.geom_quat[g]), model.geom_pos[g]
            for p_geom, n_geom in _candidates(model.geom_type[g], model.geom_size[g], rot.T @ n_body):
                p_body = pos + rot @ p_geom
                buried = False
                for h in gids:
                    if h == g:
                        continue
                    rh, ph = _mat(model.geom_quat[h]), model.geom_pos[h]
                    if signed_distance_local(model.geom_type[h], model.geom_size[h], rh.T @ (p_body - ph)) < -1e-4:
                        buried = True
                        break
                if not buried:
                    out.append(
                        {
                            "body": body,
                            "component": comp,
                            "pos": [round(float(v), 9) for v in p_body],
                            "normal": [round(float(v), 9) for v in rot @ n_geom],
                        }
                    )
    return out
