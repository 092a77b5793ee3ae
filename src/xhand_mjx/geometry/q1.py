"""The generalized Q1 grasp metric (after Liu et al. 2020), pure JAX: jittable and vmappable.

A grasp is K contact points p_i on (or near) the object, each with its signed distance d_i to the
object surface and the unit outward surface normal n_i at the closest object point, all in the
object frame, plus a validity mask for padded contacts. Contact i can push with any force f in
the friction cone truncated at unit normal force,

    C_i = {f : f.n_i <= 1, |f - (f.n_i) n_i| <= mu (f.n_i)}        (apex 0 included),

which gives the wrench G_i f = (f, p_i x f). Wrenches are measured in the metric
M = diag(1, 1, 1, 1e-3, 1e-3, 1e-3) and contact i is discounted by its distance to the surface,
exp(-alpha |d_i|). The wrench set is

    W = conv( U_i  exp(-alpha |d_i|) M G_i C_i )      (i over valid contacts)

and Q1 is the radius of the largest ball about the origin inside W (0 when the origin is not
inside W). With H(s) = max_i h_i(s) the support function of W,

    Q1 = min over unit s in R^6 of H(s).

Units. Lengths are in DECIMETRES inside this module (and q1_wrench, q1_search), as in the
predecessor code, so that the metric's 1e-3 torque weight, alpha = 6 per dm and the reward
weight built on Q1 keep their meaning. The public `q1` takes metres and multiplies points and
distances by 10. Points are centred on the mean of the valid contacts before the wrenches are
built.

Support of one contact. For a 6-D direction s let u = G_i^T M s (a 3-vector: sᵀ M G_i f = u.f),
w_perp = u.n_i and w_par = |u - (u.n_i) n_i|. The extreme points of C_i are the apex 0 and the
rim f = n_i + mu t (t a unit tangent), so the support is exactly

    h_i(s) = exp(-alpha |d_i|) * max(0, w_perp + mu * w_par).

The project spec also writes a branch "w_perp + w_par^2 / w_perp when mu w_perp > w_par". That is
not the support of this truncated cone (the rim always gives w_perp + mu w_par), so both modes
use max(0, w_perp + mu w_par).

Modes.
  fast:  the predecessor's coarse direction set (`fast_directions`, 4032 unit directions: the
         grid points of the surface of the cube [-1, 1]^6 with coordinates in {-1, -1/3, 1/3, 1}),
         Q1_fast = min over the set of H. It is a min over a subset of the sphere, so it is an
         upper bound of Q1. Beware its scale: no coordinate of the set is 0, so every direction
         has a force part of at least 1/3 of its largest coordinate, while the minimiser of H is
         almost a pure torque (M weights torques 1e-3). Q1_fast is then set by the force extent
         of W: on random enclosing grasps it measured ~1.4e3 to 2e4 times Q1_exact.
  exact: a global search on the sphere (`exact_search`), all of whose candidates are values of
         H at unit directions; the result is the smallest, and never above Q1_fast. So
         Q1 <= exact <= fast always.

The exact search, why it looks as it does and what it was measured to achieve, is described in
the docstring of `q1_search.py`; the contacts, cones and support function live in `q1_wrench.py`.
Both are re-exported here, so `geometry.q1` stays the module to import.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from xhand_mjx.geometry.q1_search import (  # noqa: F401 (re-exported: the search's public names)
    EXACT_ITERS,
    EXACT_SEEDS,
    TORQUE_GRID_ITERS,
    exact_search,
    refine,
)
from xhand_mjx.geometry.q1_wrench import (  # noqa: F401 (re-exported: the wrench set's public names)
    ALPHA_PER_DM,
    FAST_RES,
    METRES_TO_DM,
    MU,
    TORQUE_WEIGHT,
    Contacts,
    contact_support,
    fast_directions,
    polyhedral_contacts,
    prepare_contacts,
    q1_fast_from_contacts,
    tangent_frames,
    wrench_support,
)


def q1(
    points,
    dist,
    normals,
    valid,
    mode: str = "exact",
    *,
    num_seeds: int = EXACT_SEEDS,
    num_iters: int = EXACT_ITERS,
    cone_edges: int | None = None,
) -> jax.Array:
    """Generalized Q1 of one grasp: a scalar >= 0 (0 when the origin is not inside W).

    Args:
      points: (K, 3) contact points, METRES, object frame (converted to dm inside).
      dist: (K,) signed distance from each contact point to the object surface, METRES.
      normals: (K, 3) unit outward object surface normals at the closest object points, object
        frame.
      valid: (K,) bool; False marks padding, which contributes nothing (its values are ignored).
      mode: "fast" (min of H over `fast_directions()`) or "exact" (`exact_search`); static.
      num_seeds, num_iters: the exact search's phase-2 knobs (static).
      cone_edges: None for round friction cones (the true Q1); else each cone is replaced by
        its inscribed polyhedral cone of this many edges (`polyhedral_contacts`; static), the
        model of a convex-hull computation over cone edges, for comparison with one.
    Returns:
      () float Q1 in the module's units (dm-based wrench metric, as the predecessor code).
      exact <= fast, and both are >= the true Q1 (each is H at some unit direction).

    Batch with `jax.vmap` over a leading axis of all four inputs; jit with
    `static_argnames=("mode", "num_seeds", "num_iters")` or a `functools.partial`.
    Cost: fast is 4032 support evaluations; exact adds 56 x (10 + 60) small Newton steps per
    grasp with the default knobs (~35 ms per grasp on a 2-core CPU), and its value is
    ~1.4e3-2e4 times smaller than fast's (module docstring): the two are not interchangeable
    under one reward weight.
    """
    if mode not in ("fast", "exact"):
        raise ValueError(f"mode must be 'fast' or 'exact', got {mode!r}")
    contacts = prepare_contacts(points, dist, normals, valid)
    if cone_edges is not None:
        contacts = polyhedral_contacts(contacts, cone_edges)
    q_fast = q1_fast_from_contacts(contacts)
    if mode == "fast":
        return q_fast
    _, direction = exact_search(contacts, num_seeds, num_iters)
    # Score the winning direction with the public support function, so the value is literally
    # H at a unit direction; fmin: never above fast, and a NaN from a degenerate search loses.
    return jnp.fmin(wrench_support(direction, contacts), q_fast)
