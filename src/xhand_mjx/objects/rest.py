"""Where an object rests on the floor: the stable face of its convex hull nearest its own "down".

An object is placed on the floor in its own frame (z up) when that is a stable rest, and
otherwise turned onto the nearest face it can rest on. Dropping it as it comes instead lets a
plate authored on its edge, a torus on its rim or a bowl on its side topple or roll for
seconds, in a direction that C MuJoCo and MJX do not agree on: every episode would start from
an object still moving, and the settled pose would say more about the engine than the object.

Quasi-static rule (a rigid body on a plane under gravity): the object rests on a facet of its
convex hull when the centre of mass (the object frame's origin) projects along the facet's
normal inside the facet. How well: the tipping angle, atan(margin / height), the tilt about the
nearest facet edge (the margin from the projection to it) that brings the centre of mass
(height above the facet) over that edge. A facet holds the object when it tips only past
`min_tip` (10 degrees: a 6 mm plate on its edge, 4 degrees, does not; a 14 x 5 x 3 cm bar on
its end, 12 degrees, does). Among those facets the one whose outward normal is nearest the
object's -z is chosen; facets within `TIE` (5 degrees) of the nearest are ties, and the one that
holds the centre of mass lowest wins (a bowl on its foot, not its rim). When no facet holds the
object, the facet of the largest angle. The object is turned by the smallest rotation that
brings that normal to world -z, so an object that already rests on its own base is left as it is
(the identity).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull, QhullError

PLANE_TOL = 5e-4  # m: hull vertices this near a facet plane bear load on it (decomposed hulls
# are not exactly flat where the mesh is)
MIN_TIP = np.radians(10.0)
TIE = np.radians(5.0)


def rest_facets(points: np.ndarray) -> list[tuple[np.ndarray, float, float]]:
    """The facets of the convex hull of `points` (P, 3) (object frame, centre of mass at the
    origin) the object can rest on at all: a list of (outward unit normal (3,), tipping angle in
    radians, height of the centre of mass above the facet in m), see the module docstring."""
    hull = ConvexHull(np.asarray(points, float))
    if np.any(hull.equations[:, 3] >= 0):
        raise ValueError("the centre of mass (the frame's origin) is not inside the object's convex hull")
    out = []
    seen_normal, seen_offset = np.zeros((len(hull.equations), 3)), np.zeros(len(hull.equations))
    n_seen = 0
    for normal, offset in zip(hull.equations[:, :3], hull.equations[:, 3]):
        n, o = seen_normal[:n_seen], seen_offset[:n_seen]
        same = np.all(np.abs(normal - n) <= 1e-3 + 1e-5 * np.abs(n), axis=1) & (np.abs(offset - o) < PLANE_TOL)
        if same.any():  # (np.allclose(normal, n, atol=1e-3) for each plane seen, at once)
            continue  # a facet split into several triangles: one plane
        seen_normal[n_seen], seen_offset[n_seen] = normal, offset
        n_seen += 1
        on_plane = hull.points[np.abs(hull.points @ normal + offset) < PLANE_TOL]
        # 2-D coordinates in the plane, origin at the centre of mass's projection (-offset n)
        u = _perpendicular(normal)
        v = np.cross(normal, u)
        flat = (on_plane + offset * normal) @ np.stack([u, v], axis=1)
        inside = _inside_margin(flat)
        if inside > 0:
            out.append((normal.copy(), float(np.arctan2(inside, -offset)), float(-offset)))
    return out


def _inside_margin(polygon: np.ndarray) -> float:
    """Signed distance (m) from the origin to the boundary of the 2-D convex hull of `polygon`
    (K, 2): positive inside. Fewer than three points (an edge, a vertex) give -inf."""
    if len(polygon) < 3:
        return -np.inf
    try:
        hull = ConvexHull(polygon)
    except QhullError:  # collinear points: no area to rest on
        return -np.inf
    # equations: n . x + c <= 0 inside, |n| = 1, so -c is the origin's distance to each edge line
    return float(np.min(-hull.equations[:, 2]))


def rest_rotation(points: np.ndarray, min_tip: float = MIN_TIP) -> np.ndarray:
    """(3, 3) rotation (object frame -> world) that sets the object on its rest facet (module
    docstring): the identity when the object rests on its own base."""
    facets = rest_facets(points)
    if not facets:
        raise ValueError(
            "no facet of the object's convex hull can hold it at rest: is the centre of mass "
            "at the origin of its frame?"
        )
    down = np.array([0.0, 0.0, -1.0])
    holding = [f for f in facets if f[1] >= min_tip]
    if holding:
        turn = [float(np.arccos(np.clip(f[0] @ down, -1.0, 1.0))) for f in holding]
        near = [f for f, t in zip(holding, turn) if t <= min(turn) + TIE]
        normal = min(near, key=lambda f: f[2])[0]
    else:
        normal = max(facets, key=lambda f: f[1])[0]
    return _rotation_between(normal, down)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) taking unit vector a onto unit vector b."""
    axis = np.cross(a, b)
    s, c = np.linalg.norm(axis), float(a @ b)
    if s < 1e-9:
        if c > 0:
            return np.eye(3)
        p = _perpendicular(a)  # opposite: a half turn about any axis perpendicular to a
        return 2.0 * np.outer(p, p) - np.eye(3)
    k = axis / s
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def _perpendicular(a: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to unit vector a."""
    p = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
    return p / np.linalg.norm(p)
