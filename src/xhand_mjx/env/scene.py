"""One MJX model per hand that serves every object of a set (docs/method.md §3.5).

The scene of a grasping env is the mounted hand, a floor plane at z = 0 and one free object
body with a fixed number H of convex-mesh geoms ("hull slots"), the object resting on the floor
in its rest orientation (objects.rest: its own frame where that is stable). A jitted MJX step
bakes the geom types, mesh ids and every `mesh_*` array into the compiled graph, so one compiled
model per object is not an option. What MJX (impl="jax") does read at run time for a mesh geom is the
convex data in `Model._impl.mesh_convex[slot]` (vertices, faces, normals, edges) and the
geom/body fields that follow the geometry (geom_pos/quat/size/aabb/rbound, body mass, inertia,
...), all array leaves. So:

1. one MjModel per object with the same structure: hull j of the object in slot j (an object
   with fewer hulls fills its spare slots with a tiny tetrahedron buried at its deepest point);
2. `mjx.put_model` on each; every slot's convex data padded to the largest sizes of the set by
   repeating an element (duplicate vertices, faces and edges change neither support functions
   nor separating axes), with `PhysicsConfig.merge_slots` to the largest of all slots, so that
   one collision function serves every slot (env.merged_collision);
3. the leaves that differ between objects stacked into an object library (leading axis B);
   the rest shared. `env_model(scene, index)` gathers one object's leaves, and under `vmap` over
   envs each env steps its own object (`in_axes` from `scene.model_axes`).

The private field `_impl.mesh_convex` is touched here only; `tests/test_env_scene.py` checks the
batched model against each object's own unbatched MJX model, so a MuJoCo upgrade that changes
this breaks that test, not the environment.

Collision bits. Hand geoms (contype 1, conaffinity 1) collide with each other; the object
(contype 2, conaffinity 1) collides with the hand; the floor (contype 1, conaffinity 2) with both.
"""

from __future__ import annotations

import dataclasses
import importlib.util

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import trimesh

from xhand_mjx.env import merged_collision
from xhand_mjx.hands.hand import Hand
from xhand_mjx.mjx_import import mjx
from xhand_mjx.objects.body_cache import physics_body
from xhand_mjx.objects.decompose import pad_hulls
from xhand_mjx.objects.physics_hulls import HullBudget
from xhand_mjx.objects.prepare import PreparedObject, deepest_grid_point
from xhand_mjx.objects.rest import rest_rotation

merged_collision.install()  # scenes built with merge_slots group their hull slots (env.merged_collision)

OBJECT_BODY = "object"
FLOOR_GEOM = "floor"
OBJECT_CONTYPE, OBJECT_CONAFFINITY = 2, 1
FLOOR_CONTYPE, FLOOR_CONAFFINITY = 1, 2
DECISION_DT = 5.0 / 120.0  # s of simulated time per decision step (docs/method.md §13.1; fixed)


@dataclasses.dataclass(frozen=True)
class PhysicsConfig:
    """Physics knobs of the scene (static: a change means another compile). The defaults are the
    physics of training and evaluation, the library's and the CLI's alike: impratio 10 (a held
    object creeps less in the lift test), at most 32 contacts per condim group (the geom-pair cap
    stays off: it breaks grasps) and 5 substeps; docs/method.md §13 gives the measurements behind
    each choice.

    substeps: physics steps per decision step; timestep = DECISION_DT / substeps (5: 8.33 ms; 9,
      4.63 ms, is the largest timestep <= 5 ms that divides the decision step).
    iterations, ls_iterations: constraint solver (Newton) and line-search iteration caps; MJX
      runs the whole batch until its slowest env converges or hits the cap.
    max_geom_pairs: per collision group (one group per pair of geom types and mesh), keep only
      the nearest pairs by bounding spheres (MJX's broad phase); -1 keeps all.
    max_contact_points: cap on contacts per condim group (the most penetrating kept); -1 off.
      MJX's option: C MuJoCo keeps every contact.
    target_margin: rad; the finger actuators accept position targets this far past their
      joint's range, so that a joint blocked by the object (or at its limit) presses with kp x
      the overshoot when the lift test squeezes (env.lift); the policy's targets stay within
      the joint range (env.control clips them there).
    impratio: frictional-to-normal constraint impedance ratio (MuJoCo's option); above 1 a
      held object creeps less under its weight in the soft contacts; MuJoCo's default is 1. At
      10 the float32 batched object rollout of tests/test_env_scene.py strays 1.5e-5 m from the
      object's own model (within 1e-5 at 1): stiffer friction rows amplify round-off.
    object_condim: contact dimensionality of the object's contacts (with the hand and the
      floor): 3 (MuJoCo's default) sliding friction only; 4 adds torsional friction, which a
      pinch needs to stop the object turning about the line between two fingertips (docs/method.md
      §13.3: the original's hand links have spinning friction); 6 adds rolling friction. More
      rows per contact in the constraint solver.
    cone: "pyramidal" (MuJoCo's default) or "elliptic" friction cones.
    merge_slots: collide every hull slot with one traced function per hand-geom type instead of one
      per slot (env.merged_collision), so the compile does not grow with the slots; the same contacts.
    impl: MJX's backend: "jax" (the object library of `build_scene`), "warp" (MuJoCo Warp, which
      needs the optional warp-lang package; the library of env.parked_scene) or "auto" ("warp"
      where warp-lang is installed and JAX's default backend is a GPU, else "jax"; GraspEnv
      resolves it, so a run's policy.json records the backend it ran). On Warp the JAX-only
      options (max_geom_pairs, max_contact_points, merge_slots) do nothing.
    contacts_per_env, constraints_per_env: Warp's buffers: contact rows per env (one buffer for
      all envs of a batch) and constraint rows per env; a step with more drops the rest (Warp
      warns). The JAX backend sizes its own.
    max_hulls, max_hull_vertices: the physics budget of an object's body (objects.physics_hulls):
      its prepared hulls merged to at most this many, each of at most this many vertices. The
      step's work grows with the hull slots (and without merge_slots its compile too: one
      collision function per hand geom type and slot), so this bounds both whatever the object
      set; the SDF grid (IBS, rewards, clearance) stays the mesh's own.
    """

    substeps: int = 5
    iterations: int = 8
    ls_iterations: int = 8
    max_geom_pairs: int = -1
    max_contact_points: int = 32
    target_margin: float = 0.5
    impratio: float = 10.0
    object_condim: int = 3
    cone: str = "pyramidal"
    max_hulls: int = 8
    max_hull_vertices: int = 32
    merge_slots: bool = True
    impl: str = "jax"
    contacts_per_env: int = 64
    constraints_per_env: int = 512

    def __post_init__(self):
        HullBudget(self.max_hulls, self.max_hull_vertices)  # checks them
        for name in ("substeps", "iterations", "ls_iterations"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("max_geom_pairs", "max_contact_points"):
            if getattr(self, name) == 0 or getattr(self, name) < -1:
                raise ValueError(f"{name} must be >= 1 or -1 (no cap), got {getattr(self, name)}")
        if not self.impratio > 0 or self.target_margin < 0:
            raise ValueError(
                f"impratio must be > 0 and target_margin >= 0, got {self.impratio} and {self.target_margin}"
            )
        if self.object_condim not in (1, 3, 4, 6):
            raise ValueError(f"object_condim {self.object_condim}: MuJoCo takes 1, 3, 4 or 6")
        if self.cone not in ("pyramidal", "elliptic"):
            raise ValueError(f"cone {self.cone!r}: want 'pyramidal' or 'elliptic'")
        if self.impl not in ("auto", "jax", "warp"):
            raise ValueError(f"impl {self.impl!r}: want 'jax', 'warp' or 'auto'")
        if self.impl == "warp" and importlib.util.find_spec("warp") is None:
            raise ValueError("impl 'warp' needs the warp-lang package: pip install 'xhand_mjx[warp]'")
        if self.contacts_per_env < 1 or self.constraints_per_env < 1:
            raise ValueError("contacts_per_env and constraints_per_env must be >= 1")

    @property
    def timestep(self) -> float:
        return DECISION_DT / self.substeps

    @property
    def hull_budget(self) -> HullBudget:
        return HullBudget(self.max_hulls, self.max_hull_vertices)

    def resolved(self) -> PhysicsConfig:
        """This config with impl "auto" made concrete ("warp" where warp-lang is installed and
        JAX's default backend is a GPU, else "jax"); any other impl as it is."""
        if self.impl != "auto":
            return self
        on_warp = importlib.util.find_spec("warp") is not None and jax.default_backend() == "gpu"
        return dataclasses.replace(self, impl="warp" if on_warp else "jax")


@dataclasses.dataclass(frozen=True)
class ObjectBody:
    """What the scene needs of one object: hull slots (H, V, 3) in the object frame (origin at
    the centre of mass), their true vertex counts and validity, mass, friction, the inertia
    about the centre of mass (3, 3) and the rest orientation `rest` (3, 3, object frame ->
    world; None: the identity), the one the object starts in on the floor (objects.rest)."""

    name: str
    hull_vertices: np.ndarray
    hull_counts: np.ndarray
    hull_valid: np.ndarray
    mass: float
    friction: float
    inertia: np.ndarray
    rest: np.ndarray | None = None

    @classmethod
    def from_prepared(
        cls, obj: PreparedObject, slots: int | None = None, budget: HullBudget | None = None
    ) -> ObjectBody:
        """From a prepared object: its hulls, or with `budget` its physics hulls within that
        budget (objects.physics_hulls), in `slots` hull slots (default: as many as it has; the
        extra slots hold a tiny tetrahedron buried at the object's deepest point)."""
        hulls, rest = physics_body(obj.hulls.hulls, budget)
        return cls.from_hulls(obj, hulls, slots, rest)

    @classmethod
    def from_hulls(
        cls, obj: PreparedObject, hulls: list[np.ndarray], slots: int | None = None, rest: np.ndarray | None = None
    ) -> ObjectBody:
        """From a prepared object's mass, friction and mesh with `hulls` as its collision hulls
        (and `rest`, their rest orientation, when known)."""
        n = len(hulls) if slots is None else slots
        if n < len(hulls):
            raise ValueError(f"object {obj.name!r}: {len(hulls)} hulls do not fit {n} slots")
        h = pad_hulls(hulls, n, max(len(p) for p in hulls), deepest_grid_point(obj.sdf))
        if rest is None:
            rest = rest_rotation(np.concatenate(hulls))  # on the hulls the simulator collides, not the mesh
        return cls(
            obj.name,
            h.vertices,
            h.counts,
            h.valid,
            obj.mass,
            obj.friction,
            mesh_inertia(obj.vertices, obj.faces, obj.mass),
            rest,
        )


def object_bodies(objects: list[PreparedObject], budget: HullBudget | None = None) -> list[ObjectBody]:
    """The physics bodies of an object set (within `budget`, if given), all with the set's
    largest hull count as their slot count (what build_scene needs)."""
    bodies = [physics_body(o.hulls.hulls, budget) for o in objects]  # (hulls, rest), from the disk cache
    slots = max(len(hulls) for hulls, _ in bodies)
    return [ObjectBody.from_hulls(o, hulls, slots, rest) for o, (hulls, rest) in zip(objects, bodies)]


def mesh_inertia(vertices: np.ndarray, faces: np.ndarray, mass: float) -> np.ndarray:
    """Inertia tensor (3, 3) of a solid watertight mesh of uniform density and total `mass`,
    about its centre of mass."""
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    mesh.density = mass / mesh.volume
    return np.asarray(mesh.moment_inertia, float)


def scene_spec(hand: Hand, obj: ObjectBody, physics: PhysicsConfig) -> mujoco.MjSpec:
    """The MjSpec of one object's scene, not yet compiled: hand + floor + the object's hull slots,
    the object resting on the floor at the origin, `physics`' options set. `compile_scene`
    compiles it; a caller may edit it first (add meshes or geoms)."""
    spec = mujoco.MjSpec.from_string(hand.xml)
    spec.option.timestep = physics.timestep
    spec.option.iterations = physics.iterations
    spec.option.ls_iterations = physics.ls_iterations
    spec.option.impratio = physics.impratio
    spec.option.cone = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}[
        physics.cone
    ]
    for name, value in (("max_geom_pairs", physics.max_geom_pairs), ("max_contact_points", physics.max_contact_points)):
        if value > -1:
            spec.add_numeric(name=name, data=[float(value)])
    if physics.merge_slots and len(obj.hull_counts) > 1:  # one collision group per geom type (env.merged_collision)
        spec.add_numeric(name=merged_collision.NUMERIC, data=[float(len(obj.hull_counts))])
    for act in spec.actuators:
        act.ctrlrange = [act.ctrlrange[0] - physics.target_margin, act.ctrlrange[1] + physics.target_margin]
    spec.worldbody.add_geom(
        name=FLOOR_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[0, 0, 0.05],
        contype=FLOOR_CONTYPE,
        conaffinity=FLOOR_CONAFFINITY,
        friction=[1.0, 0.005, 0.0001],
    )
    rest = np.eye(3) if obj.rest is None else np.asarray(obj.rest, float)
    lowest = min(
        (obj.hull_vertices[h, : obj.hull_counts[h]] @ rest.T)[:, 2].min()
        for h in range(len(obj.hull_counts))
        if obj.hull_valid[h]
    )
    rest_quat = np.zeros(4)
    mujoco.mju_mat2Quat(rest_quat, rest.reshape(-1))
    body = spec.worldbody.add_body(name=OBJECT_BODY, pos=[0.0, 0.0, -lowest], quat=rest_quat)
    body.add_freejoint(name="object_free")
    # The hulls overlap, so their summed volumes would overstate the mass: the body's inertia
    # is the mesh's own (mass from the manifest, uniform density).
    evals, evecs = np.linalg.eigh(obj.inertia)
    if np.linalg.det(evecs) < 0:
        evecs[:, 0] *= -1
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, evecs.reshape(-1))
    body.explicitinertial = True
    body.mass = obj.mass
    body.ipos = [0.0, 0.0, 0.0]
    body.iquat = quat
    body.inertia = np.maximum(evals, 1e-9)
    for h in range(len(obj.hull_counts)):
        add_hull(spec, body, obj, h, physics, f"hull{h}")
    return spec


def add_hull(spec: mujoco.MjSpec, body, obj: ObjectBody, h: int, physics: PhysicsConfig, name: str) -> None:
    """Object `obj`'s hull slot h as mesh `name` and a geom "object_NAME" of `body` (object
    frame), with the object's collision bits, condim and friction; a spare slot is hidden
    (group 3)."""
    spec.add_mesh(name=name, uservert=obj.hull_vertices[h, : obj.hull_counts[h]].reshape(-1).tolist())
    add_hull_geom(body, obj, h, physics, f"object_{name}", name)


def add_hull_geom(body, obj: ObjectBody, h: int, physics: PhysicsConfig, name: str, mesh: str) -> None:
    """A geom `name` of `body` on `mesh` as object `obj`'s hull slot h (add_hull's geom)."""
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=mesh,
        contype=OBJECT_CONTYPE,
        conaffinity=OBJECT_CONAFFINITY,
        condim=physics.object_condim,
        friction=[obj.friction, 0.005, 0.0001],
        group=3 if not obj.hull_valid[h] else 0,
        rgba=[0.8, 0.55, 0.3, 1.0],
    )


def compile_scene(hand: Hand, obj: ObjectBody, physics: PhysicsConfig = PhysicsConfig()) -> mujoco.MjModel:
    """The C MuJoCo model of one object's scene (also the reference of the tests)."""
    return scene_spec(hand, obj, physics).compile()


def _pad_rows(a: np.ndarray, n: int) -> np.ndarray:
    """a with rows repeated from row 0 up to n rows (a duplicate changes no support function
    and no separating axis)."""
    a = np.asarray(a)
    if len(a) > n:
        raise ValueError(f"cannot pad {len(a)} rows to {n}")
    return np.concatenate([a, np.repeat(a[:1], n - len(a), axis=0)]) if len(a) < n else a


def _pad_convex(meshes: list, sizes: dict) -> list:
    """Every ConvexMesh of one slot padded to the slot's common sizes (numpy in, numpy out)."""
    out = []
    for cm in meshes:
        face = np.asarray(cm.face)
        if face.shape[1] < sizes["poly"]:  # polygon length: repeat each face's last index
            face = np.concatenate([face, np.repeat(face[:, -1:], sizes["poly"] - face.shape[1], 1)], 1)
        out.append(
            type(cm)(
                vert=_pad_rows(cm.vert, sizes["vert"]),
                face=_pad_rows(face, sizes["face"]),
                face_normal=_pad_rows(cm.face_normal, sizes["face"]),
                edge=_pad_rows(cm.edge, sizes["edge"]),
                edge_face_normal=_pad_rows(cm.edge_face_normal, sizes["edge"]),
            )
        )
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class Scene:
    """A hand's scene with an object library (a plain container: pass `model` to jitted code as
    an argument, not as a closure constant, which XLA would fold into the program).

    Attributes:
      model: an mjx.Model whose object-dependent leaves carry a leading object axis (B); the
        others are shared.
      per_object: (leaves,) static bools, True for the leaves with the object axis, in the
        model's flattening order.
      names: the objects' names.
      mj_model: the C model of object 0's scene (names, ids, sizes, rendering).
      physics: the PhysicsConfig it was built with.
      hand: the Hand.
    """

    model: mjx.Model
    per_object: tuple
    names: tuple
    mj_model: mujoco.MjModel
    physics: PhysicsConfig
    hand: Hand

    @property
    def num_objects(self) -> int:
        return len(self.names)

    @property
    def model_axes(self):
        """in_axes for a model batched over envs by `env_model` under vmap: 0 where per object."""
        treedef = jax.tree_util.tree_structure(self.model)
        return jax.tree_util.tree_unflatten(treedef, [0 if b else None for b in self.per_object])

    def object_id(self, name: str) -> int:
        return self.names.index(name)


def build_scene(hand: Hand, objects: list[ObjectBody], physics: PhysicsConfig = PhysicsConfig()) -> Scene:
    """The scene of `hand` with every object of `objects` in its library (all with the same
    number of hull slots: see `ObjectBody.from_prepared`)."""
    if not objects:
        raise ValueError("build_scene needs at least one object")
    slots = {len(o.hull_counts) for o in objects}
    if len(slots) != 1:
        raise ValueError(f"objects of a scene need one hull-slot count, got {sorted(slots)}")
    mj_models = [compile_scene(hand, o, physics) for o in objects]
    mx = [mjx.put_model(m, impl="jax") for m in mj_models]
    n_slots = slots.pop()
    convex = [list(m._impl.mesh_convex) for m in mx]
    for s in range(n_slots):
        # merged slots (env.merged_collision) share one size: every slot padded to the largest of all
        per_obj = [c[t] for c in convex for t in (range(n_slots) if physics.merge_slots else [s])]
        sizes = {
            "vert": max(len(c.vert) for c in per_obj),
            "face": max(len(c.face) for c in per_obj),
            "poly": max(np.asarray(c.face).shape[1] for c in per_obj),
            "edge": max(len(c.edge) for c in per_obj),
        }
        for c, padded in zip(convex, _pad_convex([c[s] for c in convex], sizes)):
            c[s] = jax.tree.map(jnp.asarray, padded)
    mx = [m.tree_replace({"_impl.mesh_convex": tuple(c)}) for m, c in zip(mx, convex)]
    template_leaves, treedef = jax.tree_util.tree_flatten(mx[0])
    # The objects' models differ in static metadata (mesh sizes), so only their leaves are read;
    # one structure means one leaf order.
    per_model = [jax.tree_util.tree_leaves(m) for m in mx]
    if len({len(p) for p in per_model}) != 1:
        raise RuntimeError("object scenes have different model structures; cannot batch them")
    leaves, axes = [], []
    for i, leaf in enumerate(template_leaves):
        column = [np.asarray(p[i]) for p in per_model]
        if all(c.shape == column[0].shape and np.array_equal(c, column[0]) for c in column[1:]):
            leaves.append(leaf)
            axes.append(None)
        else:
            leaves.append(jnp.asarray(np.stack(column)))
            axes.append(0)
    model = jax.tree_util.tree_unflatten(treedef, leaves)
    return Scene(
        model=model,
        per_object=tuple(a == 0 for a in axes),
        names=tuple(o.name for o in objects),
        mj_model=mj_models[0],
        physics=physics,
        hand=hand,
    )


def env_model(model: mjx.Model, per_object: tuple, index: jax.Array) -> mjx.Model:
    """The model of the envs' objects: every per-object leaf of the library `model` gathered at
    `index` (an int array of env object ids, any shape, traced or not; a scalar gives one
    object's own model), the shared leaves untouched. For a batch `index` (E,) step the result
    with `jax.vmap(mjx.step, in_axes=(scene.model_axes, 0))`."""
    leaves, treedef = jax.tree_util.tree_flatten(model)
    return jax.tree_util.tree_unflatten(treedef, [leaf[index] if b else leaf for leaf, b in zip(leaves, per_object)])
