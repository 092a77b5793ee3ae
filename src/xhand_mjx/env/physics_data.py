"""What the env's physics data looks like on each of MJX's backends (PhysicsConfig.impl).

JAX backend ("jax"): every field of a batch of mjx.Data carries the env axis, each env has its
own fixed contact slots (`data._impl.contact`, a far candidate has a large dist), and the env
treats the batch as any pytree.

Warp backend ("warp"): the contact buffer is one for all worlds (envs) of a physics call:
`contact__*` rows, `naconmax` of them, the first `nacon` filled, each tagged with its world
(`contact__worldid`); those fields and a few counts have no env axis. `jax.tree.map` over such a
Data breaks it (a mask broadcast onto the shared buffer); `Data.where` under `vmap` (a scalar
mask per env) keeps the shared fields. A Warp Data is made from the C model only, so the env's
start states come from one template per batch size (`template`), replaced field by field.

Each function here serves both backends, so that the env above it has one code path.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco

from xhand_mjx.mjx_import import mjx


def template(impl: str, mj_model: mujoco.MjModel, model, envs: int, contacts_per_env: int, constraints_per_env: int):
    """A start Data of one env, to use under `vmap` over `envs` envs: on the JAX backend MJX's
    make_data of the env's own (traced) `model`; on Warp the C model's, with a contact buffer of
    `contacts_per_env` x envs rows and `constraints_per_env` constraint rows per env. Its
    contact rows are traced zeros (not constants baked into the program: 64 x 8192 rows are tens
    of MB)."""
    if impl == "jax":
        return mjx.make_data(model, impl="jax")
    d = mjx.make_data(mj_model, impl="warp", naconmax=contacts_per_env * envs, njmax=constraints_per_env)
    buffer = {
        f"_impl.{name}": jnp.zeros(value.shape, value.dtype)
        for name, value in vars(d._impl).items()
        if name.startswith("contact__")
    }
    return d.tree_replace(buffer)


def where(mask: jax.Array, new, old):
    """Env e of `new` where mask[e] (E,), else of `old` (batched Data of E envs), on either
    backend (Warp's shared contact buffer stays `old`'s: the next physics step refills it).
    `new` may come from a physics call of another batch size (reset_where's fresh envs, gathered
    to E rows): on Warp its contact buffer then has another length, which is also part of the
    Data's static metadata, so `old`'s buffer and metadata are taken before the merge."""
    return jax.vmap(lambda m, n, o: o.where(m, n))(mask, _like(new, old), old)


def _like(new, old):
    """`new`'s leaves in `old`'s pytree structure, with `old`'s leaf wherever the shapes differ
    (only Warp's shared contact rows can: every per-env field has the same (E, ...) shape)."""
    new_leaves, _ = jax.tree_util.tree_flatten(new)
    old_leaves, structure = jax.tree_util.tree_flatten(old)
    if len(new_leaves) != len(old_leaves):
        raise ValueError(f"physics data of different layouts: {len(new_leaves)} against {len(old_leaves)} fields")
    leaves = [n if n.shape == o.shape else o for n, o in zip(new_leaves, old_leaves)]
    return jax.tree_util.tree_unflatten(structure, leaves)


def contact_rows(data, contacts_per_env: int | None):
    """The contact rows of a physics call's data, read inside a vmap over its envs:
    (geom1, geom2, dist, world, worlds). JAX backend: the env's own candidate contacts, world
    None. Warp: the shared buffer's rows (the same arrays in every env of the vmap: work on them
    is done once for all envs), `world` (rows,) the env each row belongs to (`worlds` for the
    unfilled rows past nacon), and `worlds` the number of envs (contacts_per_env rows each)."""
    impl = data._impl
    if hasattr(impl, "contact"):  # JAX backend
        return impl.contact.geom1, impl.contact.geom2, impl.contact.dist, None, 1
    if contacts_per_env is None:
        raise ValueError("Warp's contact rows need contacts_per_env (PhysicsConfig.contacts_per_env)")
    rows = impl.contact__dist.shape[0]
    worlds = rows // contacts_per_env
    filled = jnp.arange(rows) < impl.nacon[0]
    world = jnp.where(filled, impl.contact__worldid, worlds)
    return impl.contact__geom[:, 0], impl.contact__geom[:, 1], impl.contact__dist, world, worlds
