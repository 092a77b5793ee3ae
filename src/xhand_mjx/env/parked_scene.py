"""The object library in the form MJX's Warp backend takes: every object's hulls parked in one model.

MJX's Warp backend (impl="warp") holds each geom's mesh (`geom_dataid`) fixed for all worlds, so
the JAX backend's library (env.scene: hull data swapped per env) has no Warp form. What a Warp
world can hold of its own is a set of model fields (per-world values: geom margins and friction,
body mass and inertia, ...). So the parked scene's object body carries the hull geoms of every
object of the set, and each env's model gives the geoms of the other objects a contact margin of
PARKED_MARGIN (-10 m): Warp adds the two geoms' margins, so such a geom makes a contact only past
10 m of penetration, never. The env's own object keeps its geoms' margin, friction and its body's
mass, inertia and inertial frame (and the fields that follow them: invweights, subtree mass, the
actuators' acc0), all taken from that object's own compiled scene (env.scene.compile_scene).

The result is a `Scene` like env.scene.build_scene's: a model whose per-object leaves carry a
leading object axis, so `env_model` and `Scene.model_axes` serve both backends. Geom ids: the
hand's and the floor's, and object 0's hull slots, are those of object 0's own scene; object k's
slot h is the geom "object_o{k}_hull{h}".

The broad phase still sees every parked geom (587 for the 71 built-in train objects): the GPU
benchmark experiments/bench/parked_scene.py measures what that costs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from xhand_mjx.env.scene import OBJECT_BODY, ObjectBody, PhysicsConfig, Scene, add_hull, compile_scene, scene_spec
from xhand_mjx.hands.hand import Hand
from xhand_mjx.mjx_import import mjx

PARKED_MARGIN = -10.0  # m: a geom with this margin makes a contact only past 10 m of penetration
# MuJoCo Warp's OverflowType bits for its solver's and line search's iteration caps (opt.warn_overflow)
_SOLVER_ITERATIONS, _LINESEARCH_ITERATIONS = 1 << 9, 1 << 10

# body- and dof-indexed fields that follow the object's mass and inertia (per-world in Warp);
# the geom-indexed ones (margin, friction) are mapped geom by geom in `parked_fields`
_FOLLOW_OBJECT = (
    "body_mass",
    "body_inertia",
    "body_ipos",
    "body_iquat",
    "body_subtreemass",
    "body_invweight0",
    "dof_invweight0",
    "actuator_acc0",
)


def parked_model(hand: Hand, bodies: list[ObjectBody], physics: PhysicsConfig) -> tuple[mujoco.MjModel, np.ndarray]:
    """The C model holding every object's hulls on the object body (object 0's first, under
    their own names), and each geom's owner: (ngeom,) object index, -1 for the hand and floor."""
    slots = {len(b.hull_counts) for b in bodies}
    if len(slots) != 1:
        raise ValueError(f"objects of a scene need one hull-slot count, got {sorted(slots)}")
    spec = scene_spec(hand, bodies[0], physics)
    body = spec.body(OBJECT_BODY)
    for k, obj in enumerate(bodies[1:], start=1):
        for h in range(len(obj.hull_counts)):
            add_hull(spec, body, obj, h, physics, f"o{k}_hull{h}")
    m = spec.compile()
    owner = np.full(m.ngeom, -1)
    for k, obj in enumerate(bodies):
        for h in range(len(obj.hull_counts)):
            owner[m.geom(f"object_hull{h}" if k == 0 else f"object_o{k}_hull{h}").id] = k
    return m, owner


def parked_fields(m_all: mujoco.MjModel, owner: np.ndarray, own: list[mujoco.MjModel]) -> dict[str, np.ndarray]:
    """The per-object model fields (B, ...) of the parked scene, from each object's own scene
    `own[k]`: its geoms' margin and friction at their parked ids (the other objects' geoms at
    PARKED_MARGIN), and the body/dof fields that follow its mass."""
    n = len(own)
    mine = owner[None] == np.arange(n)[:, None]  # (B, ngeom): env k's own object geoms
    margin = np.where(mine | (owner[None] < 0), m_all.geom_margin[None], PARKED_MARGIN)
    friction = np.repeat(m_all.geom_friction[None], n, axis=0)
    obj_body = m_all.body(OBJECT_BODY).id
    for k, m in enumerate(own):
        own_geoms = np.flatnonzero(m.geom_bodyid == obj_body)  # slot order, as parked_model added them
        friction[k, np.flatnonzero(owner == k)] = m.geom_friction[own_geoms]
        margin[k, np.flatnonzero(owner == k)] = m.geom_margin[own_geoms]
    out = {"geom_margin": margin, "geom_friction": friction}
    for f in _FOLLOW_OBJECT:
        out[f] = np.stack([getattr(m, f) for m in own])
    return out


def build_parked_scene(hand: Hand, bodies: list[ObjectBody], physics: PhysicsConfig, impl: str = "warp") -> Scene:
    """The scene of `hand` with every object of `bodies` parked in one model (see the module
    docstring), put on MJX's `impl` backend ("warp"; "jax" runs too, and compiles for minutes:
    it gives every parked geom its own collision calls)."""
    if not bodies:
        raise ValueError("build_parked_scene needs at least one object")
    m_all, owner = parked_model(hand, bodies, physics)
    own = [compile_scene(hand, b, physics) for b in bodies]
    fields = parked_fields(m_all, owner, own)
    mx = mjx.put_model(m_all, impl=impl)
    marker = object()
    leaves_with_path = jax.tree_util.tree_flatten_with_path(mx.replace(**{f: marker for f in fields}))[0]
    per_object = tuple(leaf is marker for _, leaf in leaves_with_path)
    model = mx.replace(**{f: jnp.asarray(v, np.asarray(getattr(mx, f)).dtype) for f, v in fields.items()})
    if impl == "warp":
        # a step whose solver stops at PhysicsConfig.iterations / ls_iterations is as configured (the
        # JAX backend stops there silently); Warp would print a line each time. Overflows of the
        # contact and constraint buffers (dropped contacts) still warn.
        warn = int(model.opt._impl.warn_overflow) & ~(_SOLVER_ITERATIONS | _LINESEARCH_ITERATIONS)
        model = model.tree_replace({"opt._impl.warn_overflow": warn})
    return Scene(
        model=model,
        per_object=per_object,
        names=tuple(b.name for b in bodies),
        mj_model=m_all,
        physics=physics,
        hand=hand,
    )
