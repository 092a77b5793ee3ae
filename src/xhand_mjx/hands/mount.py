"""Any kinematic tree + its HandMapping -> the simulated hand (final MjSpec + sidecar).

Built-in and external hands both pass through `mount`, so they come out alike:

* the palm subtree is kept; bodies above the palm (forearm, wrist links) lose their joints and
  geoms, so a fixed forearm and wrist joints of an external model become one rigid root;
* that root gets a free joint, welded to a mocap body `wrist_target`: the 6-DoF actuated wrist. The
  weld holds the body `palm_frame` (the canonical palm frame, see mapping.py) on the mocap pose, so
  a policy moves the palm frame directly. At the rest pose the palm frame is the world frame;
* gravity compensation on every hand body (the wrist carries the hand, as the paper's 1e4 N mount);
* collision geometry is capsules, spheres and boxes only (meshes, cylinders and ellipsoids become
  fitted stand-ins, see `primitives.py`), all in one collision class that also collides with
  itself, so fingers collide with each other; parent-child pairs are excluded by MuJoCo, and any
  pair of bodies already touching at the rest pose is excluded too (recorded in the sidecar);
* a position actuator on every independent finger joint, couplings as joint equalities;
* keypoint sites (palm root, palm centre, middle phalanx and tip of every finger);
* the sidecar: fingers, components, geom -> component, palmar axes, virtual contact points.
"""

from __future__ import annotations

import mujoco
import numpy as np

from xhand_mjx.hands.errors import HandError
from xhand_mjx.hands.mapping import FINGER_TYPES, HandMapping
from xhand_mjx.hands.primitives import contact_points, replace_with_primitive

SIDECAR_VERSION = 1
TIMESTEP = 0.005  # s; the scene of the environment may override it
HAND_CONTYPE = 1  # collision bits of every hand geom (also collides with itself)
HAND_FRICTION = (1.0, 0.005, 0.0001)  # sliding, torsional, rolling (docs/method.md §13.3)
FINGER_RGBA = {
    "palm": (0.55, 0.55, 0.6, 1.0),
    "pinky": (0.85, 0.45, 0.35, 1.0),
    "ring": (0.85, 0.75, 0.3, 1.0),
    "middle": (0.4, 0.75, 0.4, 1.0),
    "index": (0.35, 0.6, 0.85, 1.0),
    "thumb": (0.65, 0.45, 0.8, 1.0),
}


def _subtree(body) -> list:
    out = [body]
    for child in body.bodies:
        out.extend(_subtree(child))
    return out


def _ancestors(body, world) -> list:
    out = []
    b = body.parent
    while b is not None and b.name != world.name:
        out.append(b)
        b = b.parent
    return out


def _body_names(spec) -> list[str]:
    return [b.name for b in spec.bodies if b.name and b.name != "world"]


def _require_body(spec, name: str, what: str, hand: str):
    body = spec.body(name) if name else None
    if body is None:
        names = _body_names(spec)
        shown = ", ".join(names[:40]) + (" ..." if len(names) > 40 else "")
        raise HandError(f"hand {hand!r}: {what} names body {name!r}, which does not exist; bodies: {shown}")
    return body


def _compile(spec, hand: str) -> mujoco.MjModel:
    try:
        return spec.compile()
    except ValueError as e:
        raise HandError(f"hand {hand!r}: MuJoCo could not compile the mounted model: {e}") from None


def _quat_from_mat(rot: np.ndarray) -> np.ndarray:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot, float).reshape(9))
    return q


def mount(spec: mujoco.MjSpec, mapping: HandMapping) -> tuple[mujoco.MjSpec, dict]:
    """Edits `spec` in place into the simulated hand and returns it with its sidecar dict."""
    mapping.validate()
    hand = mapping.name
    spec.compiler.degree = False
    palm = _require_body(spec, mapping.palm_body, "palm_body", hand)
    palm_tree, joint_body = _check_joints(spec, mapping, palm)
    finger_joints = [j for f in mapping.fingers for j in f.joints]
    root, removed_joints = _strip_to_palm_root(spec, palm)
    components, component_of = _components(mapping, palm_tree, joint_body)
    _collision_geoms(spec, palm_tree, components, component_of, hand)
    _add_palm_frame_and_sites(spec, mapping, palm)
    _add_wrist(spec, root)
    _add_drives(spec, mapping, finger_joints)
    _reset_solver_options(spec)
    _place_at_rest(spec, root, finger_joints, hand)
    excluded = _exclude_rest_contacts(spec, finger_joints, hand)
    model = _compile(spec, hand)
    sidecar = _sidecar(model, mapping, components, component_of, removed_joints, excluded)
    return spec, sidecar


def _check_joints(spec, mapping: HandMapping, palm) -> tuple[list, dict]:
    """(the palm subtree's bodies, joint name -> its body), after checking the mapping against
    the tree: every finger joint exists and lies below the palm, every keypoint body exists and
    lies in the palm subtree, and no joint below the palm is left out of the fingers (it would
    move without an actuator or a coupling)."""
    hand = mapping.name
    palm_tree = _subtree(palm)
    palm_tree_names = {b.name for b in palm_tree}
    joint_body = {}
    for b in palm_tree:
        for j in b.joints:
            joint_body[j.name] = b
    for f in mapping.fingers:
        for j in f.joints:
            if spec.joint(j) is None:
                raise HandError(f"hand {hand!r}: finger {f.type!r} names joint {j!r}, which does not exist")
            if j not in joint_body or joint_body[j] is palm:
                raise HandError(
                    f"hand {hand!r}: finger {f.type!r} joint {j!r} is not below palm body {mapping.palm_body!r}"
                )
        for kp_name, ref in (("middle", f.middle), ("tip", f.tip)):
            body = _require_body(spec, ref.body, f"finger {f.type!r} {kp_name} keypoint", hand)
            if body.name not in palm_tree_names:
                raise HandError(f"hand {hand!r}: finger {f.type!r} {kp_name} body {ref.body!r} is not below the palm")
    finger_joints = [j for f in mapping.fingers for j in f.joints]
    stray = [name for name, b in joint_body.items() if name not in finger_joints and b is not palm]
    if stray:
        raise HandError(f"hand {hand!r}: joints {stray} are below the palm but in no finger; add them to a finger")
    return palm_tree, joint_body


def _strip_to_palm_root(spec, palm) -> tuple:
    """(the root body, the names of the joints removed): strips everything above and beside the
    palm subtree, so that the palm and its ancestors (forearm, wrist links) become one rigid,
    weightless root with the palm's frame chain intact, and drops every actuator, equality,
    sensor, keyframe, contact pair and tendon of the source model (mount makes its own)."""
    world = spec.worldbody
    ancestors = _ancestors(palm, world)
    removed_joints = [j.name for b in [palm] + ancestors for j in b.joints]
    for b in [palm] + ancestors:
        for j in list(b.joints):
            spec.delete(j)
    for b in ancestors:
        for g in list(b.geoms):
            spec.delete(g)
        # A forearm is not part of a floating hand: keep its frame, drop its weight and inertia.
        b.explicitinertial = True
        b.mass, b.inertia, b.ipos = 1e-4, [1e-9, 1e-9, 1e-9], [0.0, 0.0, 0.0]
    root = ancestors[-1] if ancestors else palm
    for b in list(world.bodies):
        if b.name != root.name:
            spec.delete(b)
    for g in list(world.geoms):
        spec.delete(g)
    for seq in (spec.actuators, spec.equalities, spec.sensors, spec.keys, spec.pairs, spec.tendons):
        for el in list(seq):
            spec.delete(el)
    return root, removed_joints


def _components(mapping: HandMapping, palm_tree: list, joint_body: dict) -> tuple[list[str], dict]:
    """(component names, body name -> component index): palm (0) or finger k (k = 1..K, mapping
    order pinky -> thumb). A body belongs to the first finger whose joints move it."""
    component_of = {b.name: 0 for b in palm_tree}
    for k, f in enumerate(mapping.fingers, start=1):
        for j in f.joints:
            for b in _subtree(joint_body[j]):
                if component_of[b.name] in (0, k):
                    component_of[b.name] = k
    components = ["palm"] + [f.type for f in mapping.fingers]
    return components, component_of


def _collision_geoms(spec, palm_tree: list, components: list[str], component_of: dict, hand: str) -> None:
    """Drops the visual geoms, names the unnamed ones, makes each collision geom a primitive in
    the one hand collision class, coloured by its component, then deletes the meshes, textures
    and other assets nothing refers to any more, so the MJCF needs no files."""
    geom_count: dict[str, int] = {}
    for b in palm_tree:
        for g in list(b.geoms):
            if g.contype == 0 and g.conaffinity == 0:
                spec.delete(g)
                continue
            if not g.name:
                k = geom_count.get(b.name, 0)
                geom_count[b.name] = k + 1
                g.name = f"{b.name}_geom{k}"
    first = _compile(spec, hand)
    for b in palm_tree:
        for g in b.geoms:
            replace_with_primitive(g, first, hand)
            g.contype, g.conaffinity = HAND_CONTYPE, HAND_CONTYPE
            g.condim = 3
            g.friction = HAND_FRICTION
            g.margin, g.gap = 0.0, 0.0
            g.group = 0
            g.material = ""
            g.rgba = FINGER_RGBA[components[component_of[b.name]]]
    for seq in (spec.meshes, spec.textures, spec.materials, spec.hfields, spec.skins):
        for el in list(seq):
            spec.delete(el)


def _add_palm_frame_and_sites(spec, mapping: HandMapping, palm) -> None:
    """Adds the canonical palm frame body `palm_frame` (what the wrist weld holds) and the
    keypoint sites: palm root, palm centre, and the middle and tip of every finger."""
    rot = mapping.palm_frame_matrix()
    frame_body = palm.add_body(name="palm_frame", pos=mapping.palm_centre, quat=_quat_from_mat(rot))
    frame_body.add_site(name="palm_frame", size=[0.004, 0, 0], group=4)
    root_pt = mapping.palm_root if mapping.palm_root is not None else (0.0, 0.0, 0.0)
    palm.add_site(name="kp_palm_root", pos=root_pt, size=[0.004, 0, 0], group=4)
    palm.add_site(name="kp_palm_centre", pos=mapping.palm_centre, size=[0.004, 0, 0], group=4)
    for f in mapping.fingers:
        for kp_name, ref in (("middle", f.middle), ("tip", f.tip)):
            spec.body(ref.body).add_site(name=f"kp_{f.type}_{kp_name}", pos=ref.pos, size=[0.003, 0, 0], group=4)


def _add_wrist(spec, root) -> None:
    """The 6-DoF actuated wrist: gravity compensation on every hand body, a free joint on the
    root, a mocap body `wrist_target` and a weld that holds `palm_frame` on its pose."""
    for b in _subtree(root):
        b.gravcomp = 1.0
    if not any(j.type == mujoco.mjtJoint.mjJNT_FREE for j in root.joints):
        root.add_freejoint(name="hand_free")
    target = spec.worldbody.add_body(name="wrist_target", mocap=True)
    target.add_site(name="wrist_target", size=[0.005, 0, 0], group=4)
    weld = spec.add_equality(name="wrist_weld", type=mujoco.mjtEq.mjEQ_WELD)
    weld.name1, weld.name2 = "wrist_target", "palm_frame"
    weld.objtype = mujoco.mjtObj.mjOBJ_BODY
    weld.data = np.array([0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0], float)  # anchor, relpose = identity
    weld.solref = [0.01, 1.0]


def _add_drives(spec, mapping: HandMapping, finger_joints: list[str]) -> None:
    """The mapping's drive on every finger joint (damping, armature, limits), a position
    actuator on every independent one, and each coupling as a joint equality."""
    followers = {c.joint for c in mapping.couplings}
    drive = mapping.drive
    for j in finger_joints:
        js = spec.joint(j)
        js.damping = [drive.damping, 0.0, 0.0]
        js.armature = drive.armature
        js.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        if j in followers:
            continue
        act = spec.add_actuator(name=f"act_{j}", target=j, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_position(kp=drive.kp)
        act.ctrlrange = js.range
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.forcerange = [-drive.force_limit, drive.force_limit]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    for c in mapping.couplings:
        eq = spec.add_equality(name=f"couple_{c.joint}", type=mujoco.mjtEq.mjEQ_JOINT)
        eq.name1, eq.name2 = c.joint, c.leader
        eq.objtype = mujoco.mjtObj.mjOBJ_JOINT
        eq.data = np.array([c.offset, c.ratio] + [0.0] * 10, float)
        eq.solref = [0.01, 1.0]


# Solver options reset to MuJoCo's defaults on every hand (`_reset_solver_options`).
_SOLVER_FIELDS = (
    "iterations",
    "ls_iterations",
    "impratio",
    "tolerance",
    "ls_tolerance",
    "solver",
    "cone",
    "jacobian",
    "noslip_iterations",
    "ccd_iterations",
    "disableflags",
    "enableflags",
    "gravity",
    "o_margin",
)


def _reset_solver_options(spec) -> None:
    """Every hand gets the same solver settings, whatever its source file said (the mjx test
    Shadow hand, e.g., ships iterations=1 and a cap of 15 geom pairs for its own benchmark):
    MuJoCo's defaults, the project's timestep and the implicit-fast integrator, and no custom
    numerics, texts or tuples."""
    default = mujoco.MjSpec().option
    for field in _SOLVER_FIELDS:
        setattr(spec.option, field, getattr(default, field))
    for seq in (spec.numerics, spec.texts, spec.tuples):
        for el in list(seq):
            spec.delete(el)
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def _place_at_rest(spec, root, finger_joints: list[str], hand: str) -> None:
    """Poses the root so that at the rest pose the palm frame is the world frame."""
    model = _compile(spec, hand)
    data = mujoco.MjData(model)
    rest = _rest_qpos(model, finger_joints)
    data.qpos[:] = rest
    mujoco.mj_kinematics(model, data)
    fid, rid = model.body("palm_frame").id, model.body(root.name).id
    r_root, r_frame = data.xmat[rid].reshape(3, 3), data.xmat[fid].reshape(3, 3)
    frame_in_root_rot = r_root.T @ r_frame
    frame_in_root_pos = r_root.T @ (data.xpos[fid] - data.xpos[rid])
    root.quat = _quat_from_mat(frame_in_root_rot.T)
    root.pos = -frame_in_root_rot.T @ frame_in_root_pos


def _exclude_rest_contacts(spec, finger_joints: list[str], hand: str) -> list[tuple[str, str]]:
    """Excludes the body pairs that already touch at rest (e.g. a metacarpal inside the palm)
    and adds the `rest` keyframe (the wrist at the origin, actuators at their joints' rest
    values); returns the excluded pairs, sorted."""
    model = _compile(spec, hand)
    data = mujoco.MjData(model)
    data.qpos[:] = _rest_qpos(model, finger_joints)
    mujoco.mj_forward(model, data)
    excluded = set()
    for con in data.contact[: data.ncon]:
        b1 = model.body(model.geom_bodyid[con.geom1]).name
        b2 = model.body(model.geom_bodyid[con.geom2]).name
        excluded.add(tuple(sorted((b1, b2))))
    for b1, b2 in sorted(excluded):
        ex = spec.add_exclude(name=f"rest_{b1}_{b2}")
        ex.bodyname1, ex.bodyname2 = b1, b2
    key = spec.add_key(name="rest")
    key.qpos = _rest_qpos(model, finger_joints)
    key.mpos = np.zeros(3)
    key.mquat = np.array([1.0, 0, 0, 0])
    key.ctrl = np.array([key.qpos[model.jnt_qposadr[model.actuator_trnid[a, 0]]] for a in range(model.nu)])
    return sorted(excluded)


def _rest_qpos(model: mujoco.MjModel, finger_joints: list[str]) -> np.ndarray:
    """qpos0 with every finger joint clipped into its range (0 when 0 is allowed)."""
    q = model.qpos0.copy()
    for j in finger_joints:
        jid = model.joint(j).id
        lo, hi = model.jnt_range[jid]
        adr = model.jnt_qposadr[jid]
        q[adr] = np.clip(0.0, lo, hi)
    return q


def _sidecar(model, mapping: HandMapping, components, component_of, removed_joints, excluded) -> dict:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("rest").id)
    mujoco.mj_kinematics(model, data)
    palm_rot = data.xmat[model.body(mapping.palm_body).id].reshape(3, 3)
    finger_of = {f.type: f for f in mapping.fingers}

    palmar_axis = {}
    for body, comp in component_of.items():
        axis_palm = finger_of[components[comp]].palmar_axis if comp > 0 else None
        if axis_palm is None:
            axis_palm = mapping.palm_normal
        rot = data.xmat[model.body(body).id].reshape(3, 3)
        axis = rot.T @ palm_rot @ np.asarray(axis_palm, float)
        palmar_axis[body] = [round(float(v), 9) for v in axis / np.linalg.norm(axis)]

    geom_component = {}
    for g in range(model.ngeom):
        body = model.body(model.geom_bodyid[g]).name
        if body in component_of:
            geom_component[model.geom(g).name] = component_of[body]

    couplings = {c.joint: c for c in mapping.couplings}
    fingers = []
    for f in mapping.fingers:
        actuated = [j for j in f.joints if j not in couplings]
        bodies = [b for b, c in component_of.items() if c == components.index(f.type)]
        fingers.append(
            {
                "type": f.type,
                "joints": list(f.joints),
                "actuated_joints": actuated,
                "dof": len(actuated),
                "bodies": bodies,
                "middle_site": f"kp_{f.type}_middle",
                "tip_site": f"kp_{f.type}_tip",
            }
        )
    return {
        "version": SIDECAR_VERSION,
        "name": mapping.name,
        "title": mapping.title,
        "palm_body": mapping.palm_body,
        "root_body": model.body(model.body_rootid[model.body(mapping.palm_body).id]).name,
        "mocap_body": "wrist_target",
        "palm_frame_body": "palm_frame",
        "palm_frame_axes": "x = palm normal (out of the palm), y = toward the thumb, z = x cross y",
        "finger_slots": list(FINGER_TYPES),
        "fingers": fingers,
        "missing_fingers": list(mapping.missing_fingers),
        "components": components,
        "keypoint_sites": ["kp_palm_root", "kp_palm_centre"]
        + [s for f in fingers for s in (f["middle_site"], f["tip_site"])],
        "geom_component": geom_component,
        "palmar_axis": palmar_axis,
        "contact_points": contact_points(model, data, component_of, palmar_axis),
        "couplings": [
            {"joint": c.joint, "leader": c.leader, "ratio": c.ratio, "offset": c.offset} for c in mapping.couplings
        ],
        "actuators": {model.joint(model.actuator_trnid[a, 0]).name: model.actuator(a).name for a in range(model.nu)},
        "removed_joints": removed_joints,
        "rest_excluded_pairs": [list(p) for p in excluded],
        "drive": {
            "kp": mapping.drive.kp,
            "damping": mapping.drive.damping,
            "armature": mapping.drive.armature,
            "force_limit": mapping.drive.force_limit,
        },
    }
