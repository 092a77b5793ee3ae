"""The object library of one scene model (env.scene) against each object's own model.

Independent references: every object's own unbatched MJX model (`mjx.put_model` of its own
compiled scene, so a different compiled program), and C MuJoCo for the settled pose. The hand is
the small test-written URDF hand (fast to compile), parked 0.5 m up; the objects drop 1 cm,
settle, and are pushed sideways (a velocity kick), so the trajectory exercises floor contacts
with every hull slot, padded ones included.
"""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from xhand_mjx.env.scene import ObjectBody, PhysicsConfig, build_scene, compile_scene, env_model
from xhand_mjx.objects.decompose import pad_hulls

SETTLE, PUSH = 60, 40  # steps (timestep 1/216 s): 0.28 s of settling, 0.19 s after the kick
# object velocity after settling: 0.3 m/s sideways and a 4 rad/s spin about z, which slides and
# turns every object without tipping it (a tipping object is chaotic: float noise decides)
KICK = np.array([0.3, 0.1, 0.0, 0.0, 0.0, 4.0], np.float32)
SLOTS = 2


def box(hx, hy, hz, centre=(0.0, 0.0, 0.0)):
    return np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) + centre


def prism(r, hz, n=12, centre=(0.0, 0.0, 0.0)):
    a = 2 * np.pi * np.arange(n) / n
    ring = np.stack([r * np.cos(a), r * np.sin(a)], axis=1)
    return np.concatenate([np.c_[ring, -hz * np.ones(n)], np.c_[ring, hz * np.ones(n)]]) + centre


def body(name, hulls, inertia, rest=None):
    h = pad_hulls(hulls, SLOTS, 24, np.zeros(3))
    return ObjectBody(name, h.vertices, h.counts, h.valid, 0.1, 1.0, np.diag(inertia), rest)


ON_ITS_SIDE = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])  # a quarter turn about x

OBJECTS = [  # the box rests on another face: the start orientation is per object too
    body("box", [box(0.03, 0.02, 0.015)], [1.7e-5, 2.5e-5, 3.3e-5], ON_ITS_SIDE),  # one hull + a buried filler
    body("can", [prism(0.025, 0.03), prism(0.012, 0.01, 8, (0.0, 0.0, 0.04))], [2.5e-5, 2.5e-5, 3.1e-5]),
    body("ell", [box(0.04, 0.01, 0.01), box(0.01, 0.01, 0.03, (0.03, 0.0, 0.02))], [1e-5, 6e-5, 6e-5]),
]


@pytest.fixture(scope="module")
def scene(all_hands):
    return build_scene(all_hands["urdf_hand"], OBJECTS, PhysicsConfig())


def start_data(mj_model):
    """The hand parked 0.5 m up, the object 1 cm above its resting height."""
    d = mujoco.MjData(mj_model)
    hand_adr = mj_model.joint("hand_free").qposadr[0]
    obj_adr = mj_model.joint("object_free").qposadr[0]
    d.qpos[hand_adr + 2] += 0.5
    d.mocap_pos[0, 2] += 0.5
    d.qpos[obj_adr + 2] += 0.01
    return d, obj_adr


def rollout(step, model, d, kick):
    """Object pose (position, quaternion) after every step: settle, then a velocity kick (the
    object's free-joint velocity, 6), then the push (one scan: one compile; the kick is an
    argument, so changing it reuses the compiled program)."""
    nq = d.qpos.shape[-1]
    kick = jnp.zeros(d.qvel.shape[-1]).at[-6:].set(kick)

    def body_fn(d, t):
        d = d.replace(qvel=jnp.where(t == SETTLE, d.qvel + kick, d.qvel))
        d = step(model, d)
        return d, d.qpos[..., nq - 7 : nq]

    return jax.lax.scan(body_fn, d, jnp.arange(SETTLE + PUSH))[1]


@pytest.fixture(scope="module")
def batched(scene):
    """The library's batched rollout, env i on object i from its own rest height: the object
    pose (T, 3 envs, 7) after every step. Both tests below read this one compiled program."""
    starts = [mjx.put_data(m, start_data(m)[0], impl="jax") for m in (compile_scene(scene.hand, o) for o in OBJECTS)]
    batch = jax.tree.map(lambda *x: jnp.stack(x), *starts)
    ids = jnp.arange(3)
    step_batched = jax.vmap(mjx.step, in_axes=(scene.model_axes, 0))
    traj = jax.jit(lambda m, d, k: rollout(step_batched, env_model(m, scene.per_object, ids), d, k))(
        scene.model, batch, KICK
    )
    return np.asarray(traj)


def test_library_shapes(scene):
    assert scene.num_objects == 3 and scene.names == ("box", "can", "ell")
    leaves = jax.tree_util.tree_leaves(scene.model)
    batched = [leaf for leaf, b in zip(leaves, scene.per_object) if b]
    assert batched and all(leaf.shape[0] == 3 for leaf in batched)
    one_slot = ObjectBody(
        "one",
        OBJECTS[0].hull_vertices[:1],
        OBJECTS[0].hull_counts[:1],
        OBJECTS[0].hull_valid[:1],
        0.1,
        1.0,
        np.eye(3) * 1e-5,
    )
    with pytest.raises(ValueError, match="hull-slot"):
        build_scene(scene.hand, [OBJECTS[0], one_slot])


def test_objects_start_in_their_rest_orientation(scene):
    """The box starts turned onto its side (its 2 cm half-width now vertical), on the floor."""
    m = compile_scene(scene.hand, OBJECTS[0])
    q = m.qpos0[m.joint("object_free").qposadr[0] :][:7]
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, q[3:])
    np.testing.assert_allclose(rot.reshape(3, 3), ON_ITS_SIDE, atol=1e-9)
    assert q[2] == pytest.approx(0.02)


def test_physics_knobs_reach_the_model(scene):
    """PhysicsConfig's solver fields land in the compiled C model (and so in MJX's)."""
    knobs = PhysicsConfig(substeps=6, iterations=3, ls_iterations=5, impratio=10.0, object_condim=4, cone="elliptic")
    m = compile_scene(scene.hand, OBJECTS[0], knobs)
    assert (m.opt.iterations, m.opt.ls_iterations, m.opt.impratio) == (3, 5, 10.0)
    assert m.opt.timestep == pytest.approx(knobs.timestep)
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    obj = m.geom_bodyid == m.body("object").id
    assert np.all(m.geom_condim[obj] == 4) and np.all(m.geom_condim[~obj] == 3)  # the hand's stay
    default = compile_scene(scene.hand, OBJECTS[0])  # the defaults: impratio 10, MuJoCo's cone and condim
    assert default.opt.impratio == 10.0 and default.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    assert np.all(default.geom_condim == 3)
    with pytest.raises(ValueError, match="condim"):
        PhysicsConfig(object_condim=2)


def test_batched_objects_follow_their_own_models(scene, batched):
    """Env i of the batch (object i) == object i in its own unbatched MJX model, to 1e-5 m; and a
    wrong assignment differs (the per-env data is really used)."""
    own = []
    for obj in OBJECTS:
        m_i = compile_scene(scene.hand, obj)
        d_i = mjx.put_data(m_i, start_data(m_i)[0], impl="jax")  # each object at its own rest height
        own.append(
            np.asarray(jax.jit(lambda m, d, k: rollout(mjx.step, m, d, k))(mjx.put_model(m_i, impl="jax"), d_i, KICK))
        )
    own = [o[..., :3] for o in own]  # positions (T, 3)
    traj = batched[..., :3]  # (T, 3 envs, 3)
    for i in range(3):
        dev = np.max(np.abs(traj[:, i] - own[i]))
        moved = np.linalg.norm(own[i][-1, :2] - own[i][SETTLE - 1, :2])
        print(f"{OBJECTS[i].name}: max |batched - own| {dev:.2e} m; the push moved it {moved * 1e3:.1f} mm")
        assert dev < 1e-5
        assert moved > 2e-3  # the push really moved it
    assert np.max(np.abs(own[1] - own[2])) > 1e-3  # different objects do differ


def test_settled_pose_matches_c_mujoco(scene, batched):
    """After settling, height and up-axis of each object agree with C MuJoCo (1 mm, 2 deg): the
    library's env i (the batched rollout after SETTLE steps, before its kick) against C MuJoCo
    stepping object i's own model from the same start."""
    for i, obj in enumerate(OBJECTS):
        m_c = compile_scene(scene.hand, obj)
        d_c, adr = start_data(m_c)
        q_mjx = batched[SETTLE - 1, i]
        for _ in range(SETTLE):
            mujoco.mj_step(m_c, d_c)
        q_c = d_c.qpos[adr : adr + 7]
        up = [
            np.array(
                [2 * (q[1] * q[3] + q[0] * q[2]), 2 * (q[2] * q[3] - q[0] * q[1]), 1 - 2 * (q[1] ** 2 + q[2] ** 2)]
            )
            for q in (q_mjx[3:], q_c[3:])
        ]
        angle = np.degrees(np.arccos(np.clip(np.dot(*up) / np.prod([np.linalg.norm(u) for u in up]), -1, 1)))
        print(f"{obj.name}: z mjx {q_mjx[2]:.4f} C {q_c[2]:.4f}, up-axis angle {angle:.2f} deg")
        assert abs(q_mjx[2] - q_c[2]) < 1e-3
        assert angle < 2.0


def test_auto_impl_is_this_machines_backend_and_old_records_read_as_jax(all_hands, monkeypatch):
    """impl "auto" is "jax" on this CPU (warp-lang installed or not) and "warp" where warp-lang is
    there and JAX's backend is a GPU (both checks patched); GraspEnv records the concrete backend
    and the IBS kernels that follow it; a run's physics record without impl, written before the
    field existed, reads as "jax" whatever the default."""
    from small_env import make_env

    from xhand_mjx.cli.loaders import run_env_config
    from xhand_mjx.env import scene as scene_module

    assert PhysicsConfig(impl="auto").resolved().impl == "jax"
    env = make_env(all_hands["urdf_hand"], PhysicsConfig(impl="auto"))
    assert (env.config.physics.impl, env.config.ibs.kernels) == ("jax", "jax")
    assert run_env_config(128, {"substeps": 5}).physics.impl == "jax"
    assert run_env_config(128, {"substeps": 5, "impl": "auto"}).physics.impl == "auto"  # GraspEnv resolves it
    real_find_spec = scene_module.importlib.util.find_spec
    monkeypatch.setattr(
        scene_module.importlib.util, "find_spec", lambda name: object() if name == "warp" else real_find_spec(name)
    )
    monkeypatch.setattr(scene_module.jax, "default_backend", lambda: "gpu")
    assert PhysicsConfig(impl="auto").resolved().impl == "warp"
    assert PhysicsConfig(impl="jax").resolved().impl == "jax"
