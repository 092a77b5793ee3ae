"""MJX's Warp backend (impl="warp") against its JAX backend and C MuJoCo, on whatever device JAX has.

Three checks, each printed as a table row and written to --out:
1. the bare Shadow hand, 10 steps toward random targets: |qpos - C MuJoCo| and the compile time;
2. 4 envs under jax.vmap with a per-env model field (geom_friction times 1..4, a traced field
   that MuJoCo Warp keeps per world): |qpos - C MuJoCo| of the plain batch, and whether the
   batched friction changed the result;
3. per-env meshes through a per-world geom_dataid (MuJoCo Warp lists it among the per-world
   model fields): a free body whose one mesh geom is a cube in env 0 and a standing bar in env 1,
   dropped for 300 steps; each env against C MuJoCo stepping that mesh's own model. This is what
   the env's object library would need on the Warp backend (env/scene.py swaps MJX-JAX's convex
   data per env instead);
4. per-env objects by parking: the body holds both meshes as geoms, and per env (per-world
   geom_pos, geom_quat and body mass, inertia and inertial frame) the other object's geom sits
   10 m above the floor; each env against C MuJoCo stepping a model with its own mesh only.

Needs warp-lang at the version mujoco-mjx's [warp] extra pins (1.18.0 for mujoco-mjx 3.17):
    pip install --target /tmp/warpsite warp-lang==1.18.0
    PYTHONPATH=/tmp/warpsite python experiments/probes/warp_backend.py --out experiments/results/warp_backend_cpu.md
Warp compiles its kernels on first use and caches them under ~/.cache/warp; the compile times
printed are the process's own (run twice to see the cached ones).
"""

from __future__ import annotations

import argparse
import time
import traceback

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from xhand_mjx import hands


def c_steps(m, qpos, ctrl, steps):
    d = mujoco.MjData(m)
    d.qpos[:], d.ctrl[:] = qpos, ctrl
    for _ in range(steps):
        mujoco.mj_step(m, d)
    return d.qpos.copy()


def bare_hand(impl: str, hand) -> str:
    """Check 1: 10 steps of the hand alone."""
    m, d = hand.model, hand.rest_data()
    d.ctrl[:] = np.random.default_rng(1).uniform(*m.actuator_ctrlrange.T)
    want = c_steps(m, d.qpos, d.ctrl, 10)
    mx, dx = mjx.put_model(m, impl=impl), mjx.put_data(m, d, impl=impl)
    ten = jax.jit(lambda mx, dx: jax.lax.fori_loop(0, 10, lambda _, x: mjx.step(mx, x), dx))
    start = time.perf_counter()
    out = jax.block_until_ready(ten(mx, dx))
    compiled = time.perf_counter() - start
    start = time.perf_counter()
    out = jax.block_until_ready(ten(mx, dx))
    ran = time.perf_counter() - start
    err = np.abs(np.asarray(out.qpos) - want).max()
    return f"| {impl} | bare hand, 10 steps | {err:.2e} | {compiled:.1f} s | {ran * 1e3:.0f} ms |"


def batched_friction(impl: str, hand, envs: int = 4) -> str:
    """Check 2: envs under vmap, then the same with geom_friction per env."""
    m, d = hand.model, hand.rest_data()
    ctrl = np.random.default_rng(1).uniform(*m.actuator_ctrlrange.T, size=(envs, m.nu)).astype(np.float32)
    want = [c_steps(m, d.qpos, c, 5) for c in ctrl]
    mx, dx = mjx.put_model(m, impl=impl), mjx.put_data(m, d, impl=impl)
    batch = jax.vmap(lambda c: dx.replace(ctrl=c))(jnp.asarray(ctrl))
    five = jax.jit(jax.vmap(lambda dx: jax.lax.fori_loop(0, 5, lambda _, x: mjx.step(mx, x), dx)))
    start = time.perf_counter()
    plain = jax.block_until_ready(five(batch))
    compiled = time.perf_counter() - start
    err = max(np.abs(np.asarray(plain.qpos[e]) - want[e]).max() for e in range(envs))
    scale = jnp.arange(1, envs + 1, dtype=jnp.float32)[:, None, None]
    friction = jnp.broadcast_to(jnp.asarray(mx.geom_friction), (envs, *mx.geom_friction.shape)) * scale

    def step_with(f, dx):
        return jax.lax.fori_loop(0, 5, lambda _, x: mjx.step(mx.replace(geom_friction=f), x), dx)

    per_env = jax.jit(jax.vmap(step_with))(friction, batch)
    moved = float(jnp.abs(per_env.qpos - plain.qpos).max())
    return (
        f"| {impl} | {envs} envs under vmap, 5 steps; per-env geom_friction moved qpos by {moved:.1e} | "
        f"{err:.2e} | {compiled:.1f} s | |"
    )


def box_vertices(hx, hy, hz) -> str:
    v = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    return " ".join(f"{x:.4f}" for x in v.ravel())


def drop_scene(mesh: str, geoms: str | None = None) -> mujoco.MjModel:
    """A free body dropped from 10 cm: one geom "slot" of that mesh, or the given geoms."""
    geoms = geoms or f'<geom name="slot" type="mesh" mesh="{mesh}" mass="0.1"/>'
    return mujoco.MjModel.from_xml_string(
        f"""<mujoco><option timestep="0.002"/><asset>
        <mesh name="cube" vertex="{box_vertices(0.01, 0.01, 0.01)}"/>
        <mesh name="bar" vertex="{box_vertices(0.01, 0.01, 0.03)}"/></asset>
        <worldbody><geom type="plane" size="1 1 0.1"/>
        <body name="obj" pos="0 0 0.1"><freejoint/>{geoms}</body>
        </worldbody></mujoco>"""
    )


def per_env_meshes(impl: str, steps: int = 300) -> str:
    """Check 3: env k's object geom uses mesh k (a per-world geom_dataid)."""
    models = [drop_scene(name) for name in ("cube", "bar")]
    want = [c_steps(m, m.qpos0, np.zeros(0), steps)[2] for m in models]
    m = models[0]
    mx, dx = mjx.put_model(m, impl=impl), mjx.put_data(m, mujoco.MjData(m), impl=impl)
    own = [mjx.put_model(mm, impl=impl) for mm in models]
    fields = ("geom_aabb", "geom_rbound", "geom_pos", "geom_quat", "body_inertia")
    per_world = {f: jnp.stack([jnp.asarray(getattr(o, f)) for o in own]) for f in fields}
    per_world["geom_dataid"] = jnp.stack([jnp.asarray(mm.geom_dataid, jnp.int32) for mm in models])
    per_world["geom_dataid"] = per_world["geom_dataid"].at[1, m.geom("slot").id].set(1)

    def drop(fields, dx):
        mxe = mx.replace(**fields)
        return jax.lax.fori_loop(0, steps, lambda _, x: mjx.step(mxe, x), dx)

    batch = jax.vmap(lambda _: dx)(jnp.arange(2))
    try:
        out = jax.jit(jax.vmap(drop))(per_world, batch)
    except Exception as e:  # noqa: BLE001 (the probe reports what the backend refuses)
        return f"| {impl} | per-env meshes (geom_dataid per world) | fails: {type(e).__name__}: {str(e).splitlines()[0][:160]} | | |"
    z = np.asarray(out.qpos)[:, 2]
    err = max(abs(z[e] - want[e]) for e in range(2))
    return f"| {impl} | per-env meshes: rest heights {z[0]:.4f}, {z[1]:.4f} m (C: {want[0]:.4f}, {want[1]:.4f}) | {err:.2e} | | |"


def parked_meshes(impl: str, steps: int = 300) -> str:
    """Check 4: both meshes on the body; env k parks the other one 10 m up."""
    own = [drop_scene(name) for name in ("cube", "bar")]
    want = [c_steps(m, m.qpos0, np.zeros(0), steps)[:7] for m in own]
    both = drop_scene(
        "", '<geom name="g0" type="mesh" mesh="cube" mass="0.1"/><geom name="g1" type="mesh" mesh="bar" mass="0.1"/>'
    )
    mx, dx = mjx.put_model(both, impl=impl), mjx.put_data(both, mujoco.MjData(both), impl=impl)
    slots = [both.geom(f"g{k}").id for k in range(2)]
    pos, quat = np.stack([np.asarray(mx.geom_pos)] * 2), np.stack([np.asarray(mx.geom_quat)] * 2)
    for e, m in enumerate(own):
        pos[e, slots[e]], quat[e, slots[e]] = m.geom_pos[m.geom("slot").id], m.geom_quat[m.geom("slot").id]
        pos[e, slots[1 - e], 2] += 10.0  # the other object's geom, out of reach
    fields = {"geom_pos": jnp.asarray(pos, jnp.float32), "geom_quat": jnp.asarray(quat, jnp.float32)}
    for f in ("body_mass", "body_inertia", "body_ipos", "body_iquat"):
        fields[f] = jnp.stack([jnp.asarray(getattr(m, f), jnp.float32) for m in own])

    def drop(fields, dx):
        mxe = mx.replace(**fields)
        return jax.lax.fori_loop(0, steps, lambda _, x: mjx.step(mxe, x), dx)

    start = time.perf_counter()
    q = np.asarray(jax.jit(jax.vmap(drop))(fields, jax.vmap(lambda _: dx)(jnp.arange(2))).qpos)
    compiled = time.perf_counter() - start
    err = max(np.abs(q[e, :7] - want[e]).max() for e in range(2))
    return (
        f"| {impl} | parked meshes: rest heights {q[0, 2]:.4f}, {q[1, 2]:.4f} m (C: {want[0][2]:.4f}, "
        f"{want[1][2]:.4f}) | {err:.2e} | {compiled:.1f} s | |"
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--impls", default="warp,jax")
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    hand = hands.build("shadow")
    rows = []
    for impl in args.impls.split(","):
        for check, extra in (
            (bare_hand, (hand,)),
            (batched_friction, (hand,)),
            (per_env_meshes, ()),
            (parked_meshes, ()),
        ):
            try:
                rows.append(check(impl, *extra))
            except Exception as e:  # noqa: BLE001
                traceback.print_exc(limit=2)
                rows.append(f"| {impl} | (check failed) | {type(e).__name__}: {str(e).splitlines()[0][:160]} | | |")
            print(rows[-1], flush=True)
    table = "\n".join(
        [
            f"device {jax.devices()[0]}, jax {jax.__version__}, mujoco {mujoco.__version__}",
            "",
            "| impl | check | max deviation from C MuJoCo (m, rad) | compile + first call | a call |",
            "|---|---|---|---|---|",
            *rows,
        ]
    )
    print(table)
    if args.out:
        with open(args.out, "w") as f:
            f.write(table + "\n")


if __name__ == "__main__":
    main()
