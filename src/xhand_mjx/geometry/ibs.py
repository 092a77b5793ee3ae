"""The Interaction Bisector Surface (IBS) between a hand and its scene, sampled in JAX.

The IBS is the set of points equidistant from the hand and the scene (object + floor): the zero
set of f = d_hand - d_scene (docs/method.md §4.1). The predecessor found it by a flood fill from a seed,
one env at a time on a CPU; here every cell of a cubic grid about the palm centre is evaluated at
once, which needs no data-dependent loop and vmaps over envs (docs/method.md §4.3):

1. f at every cell of a (2n+1)^3 grid of spacing `cell` (n = radius / cell), aligned with the
   palm frame and centred at the palm centre; cells outside the ball of `radius` are ignored.
   With `blocks` > 0 (coarse to fine) f is first taken at the centres of 2x2x2 blocks of cells;
   only the `blocks` blocks nearest the surface (smallest |f|) among those that can hold a band
   cell get their 8 cells evaluated, the other cells count as far from the surface. f is
   Lipschitz (the hand distance with constant 1, the object's trilinear grid with at most
   sqrt(3), the floor 1), so a block whose centre has |f| >= band + `lipschitz` x (the block's
   half-diagonal) holds no band cell: the cells found are the dense pass's, unless more blocks
   qualify than `blocks` (counted in `Ibs.n_blocks`; the farthest then drop).
2. IBS cells, as the predecessor emits them: cells on the hand side (f < 0) with |f| < 2 cells,
   next (26-neighbourhood) to a cell on the scene side (f >= 0, |f| < 2 cells). Unlike the flood
   fill, every connected piece of the surface inside the ball is found, not only the seed's.
3. Up to `max_cells` of them (those near the object first; more are counted in `n_cells` and
   dropped) are
   moved onto f = 0 by Newton steps x <- x - f grad f / |grad f|^2 (each at most a cell long;
   a point keeps its best iterate, and is valid when |f| < `converged_cells` cells there).
4. The per-component counts the rewards need (docs/method.md §4.5) over ALL projected cells, so the
   paper's thresholds keep their meaning whatever N is (docs/method.md §4.5): m_i, the points within
   `contact_dist` of the object nearest to component i, and c_i, those of them that lie inside
   the object (the outward normal at the nearest object point and the direction to it agree,
   n . toward > 0.5).
5. N of the projected points, drawn uniformly without replacement (the grid spreads them evenly
   over the surface; the predecessor drew them the same way), with the 18 channels of docs/method.md
   §4.4 in the hand's canonical palm frame (the same grasp looks the same whatever the wrist
   orientation), and a validity mask where fewer than N exist (padded rows are zeros).

Steps 1 and 3 evaluate the distances at ~17k and 4 x 2k points per env; `IbsConfig.kernels`
chooses how: XLA's fused loops ("jax") or one Warp kernel per step ("warp", geometry.ibs_warp:
the same formulas, nothing per primitive or grid corner written to memory; the env's default
under MJX's Warp physics). The selection, the mask, the counts and the sampling stay in JAX.

Channels of `Ibs.features` (N, 18), palm frame, metres:
  0-2 position relative to the palm centre; 3-5 unit direction to the nearest hand point;
  6-8 unit direction to the nearest scene point; 9 signed hand distance; 10 signed scene
  distance (the predecessor's were unsigned; negative here means inside); 11 inner-side value of
  the nearest hand point; 12 1 if the nearest scene point is on the object, 0 on the floor;
  13-17 one-hot of the component slot of the nearest hand point (pinky, ring, middle, index,
  thumb; the palm is all zeros).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from xhand_mjx.geometry.hand_distance import SLOTS, HandDistance, HandPrimitives, hand_distance, hand_sdf
from xhand_mjx.geometry.scene_distance import SceneDistance, ScenePose, scene_distance, scene_sdf

CHANNELS = 18
N_SLOTS = len(SLOTS)


@dataclasses.dataclass(frozen=True)
class IbsConfig:
    """Static knobs of the sampler (hashable: pass as a static argument)."""

    radius: float = 0.16  # m, the ball about the palm centre (docs/method.md §4.2)
    cell: float = 0.008  # m, grid spacing
    n_points: int = 4096  # N points returned
    # IBS cells projected and counted; a hand 4-12 cm from a mug has 1.6-2.5k at 8 mm
    # (experiments/results/bench_geometry_*.md); beyond, the cells far from the object drop
    max_cells: int = 4096
    newton_steps: int = 3
    contact_dist: float = 0.005  # m, "near the object" for the counts (docs/method.md §4.5)
    band_cells: float = 2.0  # |f| < band_cells * cell for an IBS cell (the predecessor's rule)
    converged_cells: float = 0.125  # a projected point is valid when |f| < this * cell (1 mm)
    blocks: int = 0  # coarse to fine (module docstring, step 1): 2x2x2 blocks evaluated; 0: every cell
    lipschitz: float = 3.0  # bound on |grad f| for the block test (1 + sqrt(3) inside the object's grid)
    # how the blocks of step 1 and the N points of step 5 are chosen: "sort" (lax.top_k: the
    # blocks nearest the surface, N points uniformly without replacement) or "rank" (running
    # counts, no sort: the qualifying blocks in index order, the nearer half first; N points by
    # systematic sampling, every valid point drawn with the same probability N / valid)
    select: str = "sort"
    # how f and the distances are evaluated: "jax" (XLA's fused loops), "warp" (one Warp kernel
    # per pass, geometry.ibs_warp: nothing per primitive or grid corner goes through memory; needs
    # warp-lang, and an object library's grid shared by the batch) or "auto": the env's physics
    # backend's (GraspEnv: "warp" under PhysicsConfig(impl="warp"); "jax" elsewhere)
    kernels: str = "auto"

    def __post_init__(self):
        if self.max_cells < self.n_points:
            raise ValueError(f"max_cells {self.max_cells} < n_points {self.n_points}")
        if not (0 < self.cell < self.radius):
            raise ValueError(f"need 0 < cell {self.cell} < radius {self.radius}")
        if self.select not in ("sort", "rank"):
            raise ValueError(f"select must be 'sort' or 'rank', got {self.select!r}")
        if self.kernels not in ("auto", "jax", "warp"):
            raise ValueError(f"kernels must be 'auto', 'jax' or 'warp', got {self.kernels!r}")
        if self.kernels == "warp" and importlib.util.find_spec("warp") is None:
            raise ValueError("IbsConfig(kernels='warp') needs the warp-lang package: pip install 'xhand_mjx[warp]'")

    @property
    def half_cells(self) -> int:
        return round(self.radius / self.cell)


@flax.struct.dataclass
class HandPose:
    """Where the hand is (world frame): primitive poses (`pose_primitives`), the palm centre
    (3,) and the palm frame `palm_rot` (3, 3), columns = the canonical palm axes in world."""

    prim_pos: jax.Array
    prim_rot: jax.Array
    palm_centre: jax.Array
    palm_rot: jax.Array


@flax.struct.dataclass
class Ibs:
    """One IBS sample (add a leading env axis under vmap).

    Attributes:
      features: (N, 18) float32, channels in the module docstring; zeros where not valid.
      points: (N, 3) world positions of the points.
      valid: (N,) bool.
      slot: (N,) int32 component slot of the nearest hand point (0 palm .. 5 thumb).
      near_object: (6,) int32 m_i per slot, over all projected cells.
      penetrating: (6,) int32 c_i per slot, over all projected cells.
      n_cells: () int32 IBS cells found in the ball (may exceed max_cells).
      n_projected: () int32 of the projected cells, those that converged inside the ball.
      n_blocks: () int32 blocks that could hold a band cell (coarse to fine; 0 when dense): more
        than `IbsConfig.blocks` means some were not evaluated.
    """

    features: jax.Array
    points: jax.Array
    valid: jax.Array
    slot: jax.Array
    near_object: jax.Array
    penetrating: jax.Array
    n_cells: jax.Array
    n_projected: jax.Array
    n_blocks: jax.Array


@functools.lru_cache(maxsize=8)
def cell_grid(cfg: IbsConfig):
    """The grid of step 1: cell offsets (S^3, 3) in the palm frame (m), S = 2 half_cells + 1, and
    the flat indices of the cells inside the ball of `radius` (numpy constants, cached per
    config)."""
    n = cfg.half_cells
    axis = np.arange(-n, n + 1)
    ijk = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    in_ball = np.sum(ijk**2, axis=-1) * cfg.cell**2 <= cfg.radius**2 + 1e-12
    return (ijk * cfg.cell).astype(np.float32), np.flatnonzero(in_ball).astype(np.int32)


@functools.lru_cache(maxsize=8)
def _blocks(cfg: IbsConfig):
    """The 2x2x2 blocks of cells that touch the ball: their centres (B, 3) in the palm frame (m)
    and, per block, the flat cube indices of its 8 cells (B, 8), S^3 (out of range) for a cell
    outside the cube or the ball (numpy constants)."""
    n, s = cfg.half_cells, 2 * cfg.half_cells + 1
    first = np.arange(-n, n + 1, 2)  # each block's lowest cell per axis; the last may stick out
    lo = np.stack(np.meshgrid(first, first, first, indexing="ij"), axis=-1).reshape(-1, 3)
    corner = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)])
    cells = lo[:, None, :] + corner[None]  # (B, 8, 3) cell coordinates
    inside = np.all(cells <= n, axis=-1) & (np.sum(cells**2, axis=-1) * cfg.cell**2 <= cfg.radius**2 + 1e-12)
    flat = np.ravel_multi_index(tuple(np.clip(cells + n, 0, s - 1).transpose(2, 0, 1)), (s, s, s))
    flat = np.where(inside, flat, s**3)
    keep = inside.any(axis=1)
    centres = (lo[keep] + 0.5) * cfg.cell
    return centres.astype(np.float32), flat[keep].astype(np.int32)


def _grid_values(cfg: IbsConfig, prims: HandPrimitives, hand: HandPose, scene: ScenePose):
    """f and d_scene at the cells (flat cube indices (M,), S^3 where none) the grid pass reads,
    and the count of blocks that could hold a band cell (0 when dense)."""
    offsets, ball = cell_grid(cfg)

    def at(table, rows):  # palm-frame positions table[rows] -> (f, d_scene); rows past the end: any
        if cfg.kernels == "warp":
            from xhand_mjx.geometry import ibs_warp

            return ibs_warp.grid_pass(table, prims, hand, scene, rows)
        world = hand.palm_centre + jnp.asarray(table)[jnp.minimum(rows, len(table) - 1)] @ hand.palm_rot.T
        d_scene = scene_sdf(scene, world)
        return hand_sdf(prims, hand.prim_pos, hand.prim_rot, world)[0] - d_scene, d_scene

    if cfg.blocks <= 0:
        return jnp.asarray(ball), *at(offsets, jnp.asarray(ball)), jnp.int32(0)
    centres, flat = _blocks(cfg)
    f_centre, _ = at(centres, jnp.arange(len(centres), dtype=jnp.int32))
    reach = cfg.band_cells * cfg.cell + cfg.lipschitz * cfg.cell * np.sqrt(3) / 2  # band + L x half-diagonal
    may_hold = jnp.abs(f_centre) < reach
    k = min(cfg.blocks, len(centres))
    s = 2 * cfg.half_cells + 1
    if cfg.select == "sort":
        top, pick = jax.lax.top_k(jnp.where(may_hold, -jnp.abs(f_centre), -jnp.inf), k)
        found = top > -jnp.inf
    else:
        pick, found = ranked(may_hold & (jnp.abs(f_centre) < reach / 2), may_hold, k)
    idx = jnp.where(found[:, None], jnp.asarray(flat)[pick], s**3).reshape(-1)
    f, d_scene = at(offsets, idx)
    return idx, f, d_scene, jnp.sum(may_hold, dtype=jnp.int32)


def ibs_cells(cfg: IbsConfig, prims: HandPrimitives, hand: HandPose, scene: ScenePose):
    """The IBS cells of step 2 as (S, S, S) bool masks: all of them, and those near the object
    side's surface (|d_scene| < contact_dist + band), which are projected first; and the blocks
    that could hold a band cell (coarse to fine; 0 when dense)."""
    s = 2 * cfg.half_cells + 1
    idx, f_cells, d_scene, n_blocks = _grid_values(cfg, prims, hand, scene)
    band = cfg.band_cells * cfg.cell
    f = jnp.full(s**3, jnp.inf, f_cells.dtype).at[idx].set(f_cells, mode="drop").reshape(s, s, s)
    near = jnp.zeros(s**3, bool).at[idx].set(jnp.abs(d_scene) < cfg.contact_dist + band, mode="drop")
    near = near.reshape(s, s, s)
    in_band = jnp.abs(f) < band  # False outside the ball (f = inf there)
    scene_side = (in_band & (f >= 0)).astype(jnp.float32)
    # a 3x3x3 max filter: True where any of the 26 neighbours (or the cell) is on the scene side
    zero = jnp.zeros((), scene_side.dtype)  # (a Python 0.0 is float64 under JAX_ENABLE_X64)
    next_to_scene = jax.lax.reduce_window(scene_side, zero, jax.lax.max, (3, 3, 3), (1, 1, 1), "SAME") > 0
    mask = in_band & (f < 0) & next_to_scene
    return mask, mask & near, n_blocks


def ranked(first: jax.Array, member: jax.Array, k: int) -> tuple[jax.Array, jax.Array]:
    """Up to `k` indices of the True entries of `member` (M,), those also in `first` before the
    rest, each group in index order, by running counts and one scatter (no sort): (index (k,),
    found (k,) bool; index 0 where not found)."""
    m = member.shape[0]
    rest = member & ~first
    counts = jnp.cumsum(jnp.stack([first, rest]).astype(jnp.int32), axis=1)  # (2, M)
    n_first = counts[0, -1]
    rank = jnp.where(first, counts[0] - 1, jnp.where(rest, n_first + counts[1] - 1, k))
    index = jnp.zeros(k, jnp.int32).at[rank].set(jnp.arange(m, dtype=jnp.int32), mode="drop")
    return index, jnp.arange(k) < jnp.sum(member)


def systematic_sample(key: jax.Array, valid: jax.Array, n: int) -> tuple[jax.Array, jax.Array]:
    """`n` distinct indices of the True entries of `valid` (M,) without a sort: all of them (in
    index order) when there are at most n, else the valid entries of rank floor((j + u) V / n),
    j < n, u ~ U[0, 1), V valid: each drawn with probability n / V, spread evenly over the index
    order (the grid's raster order, so over the surface). Returns (index (n,), chosen (n,))."""
    m = valid.shape[0]
    n_valid = jnp.sum(valid, dtype=jnp.int32)
    rank = jnp.where(valid, jnp.cumsum(valid.astype(jnp.int32)) - 1, m)
    compact = jnp.zeros(m, jnp.int32).at[rank].set(jnp.arange(m, dtype=jnp.int32), mode="drop")
    j = jnp.arange(n)
    spread = jnp.floor((j + jax.random.uniform(key)) * n_valid / n).astype(jnp.int32)
    target = jnp.where(n_valid > n, jnp.minimum(spread, n_valid - 1), j)
    chosen = target < n_valid
    return compact[jnp.minimum(target, m - 1)], chosen


def first_cells(cfg: IbsConfig, mask: jax.Array, first: jax.Array) -> jax.Array:
    """The cells step 3 projects, from the masks `ibs_cells` returns: flat (cube) indices of up
    to max_cells cells of `mask`, those also in `first` before the rest, each group in index
    order (so that on overflow the cells near the object, which the counts need, are kept).
    Only the ball's cells can be set, so only they are ranked: one running count over them and
    one scatter (measured: choosing the cells was a quarter of an IBS when it ran two
    `nonzero`s over the whole cube)."""
    _, ball = cell_grid(cfg)
    in_first = first.reshape(-1)[ball]
    index, found = ranked(in_first, mask.reshape(-1)[ball], cfg.max_cells)
    return jnp.where(found, jnp.asarray(ball)[index], 0)


def project(cfg: IbsConfig, prims: HandPrimitives, hand: HandPose, scene: ScenePose, idx: jax.Array):
    """Step 3: the cells `idx` (flat cube indices) moved onto f = 0 by Newton steps, each at most
    one cell long; every point keeps its best iterate (smallest |f|): where the scene distance
    has a kink (the axis above a bowl's rim, equidistant from the whole rim) the steps can
    overshoot, and the cell itself is then the better answer. Returns the points (M, 3) and the
    HandDistance and SceneDistance there."""
    offsets, _ = cell_grid(cfg)
    if cfg.kernels == "warp":
        from xhand_mjx.geometry import ibs_warp

        x, hd, ht, hslot, hinner, sd, sn, sobj = ibs_warp.project(
            offsets, cfg.newton_steps, cfg.cell, prims, hand, scene, idx
        )
        h = HandDistance(dist=hd, toward=ht, slot=hslot, normal=jnp.where((hd >= 0)[:, None], -ht, ht), inner=hinner)
        is_object = sobj > 0
        sc = SceneDistance(dist=sd, toward=jnp.where((sd >= 0)[:, None], -sn, sn), normal=sn, is_object=is_object)
        return x, h, sc

    def evaluate(x):
        return x, hand_distance(prims, hand.prim_pos, hand.prim_rot, x), scene_distance(scene, x)

    best = evaluate(hand.palm_centre + jnp.asarray(offsets)[idx] @ hand.palm_rot.T)
    current = best
    for _ in range(cfg.newton_steps):
        x, h, sc = current
        grad = h.normal - sc.normal  # gradient of f: both normals are distance gradients
        g2 = jnp.maximum(jnp.sum(grad * grad, axis=-1, keepdims=True), 1e-2)
        step = -(h.dist - sc.dist)[:, None] * grad / g2
        step_len = jnp.linalg.norm(step, axis=-1, keepdims=True)
        current = evaluate(x + step * jnp.minimum(1.0, cfg.cell / jnp.maximum(step_len, 1e-12)))
        better = jnp.abs(current[1].dist - current[2].dist) < jnp.abs(best[1].dist - best[2].dist)
        best = jax.tree.map(
            lambda new, old, better=better: jnp.where(better.reshape(-1, *([1] * (new.ndim - 1))), new, old),
            current,
            best,
        )
    return best


def sample_ibs(cfg: IbsConfig, prims: HandPrimitives, hand: HandPose, scene: ScenePose, key: jax.Array) -> Ibs:
    """The IBS of one hand pose in one scene (module docstring). Jittable with `cfg` static;
    vmap over envs (hand, scene, key batched; prims shared or batched)."""
    mask, near, n_blocks = ibs_cells(cfg, prims, hand, scene)
    n_cells = jnp.sum(mask, dtype=jnp.int32)
    idx = first_cells(cfg, mask, near)
    in_capacity = jnp.arange(cfg.max_cells) < n_cells
    x, h, sc = project(cfg, prims, hand, scene, idx)

    in_ball = jnp.sum((x - hand.palm_centre) ** 2, axis=-1) <= cfg.radius**2
    converged = jnp.abs(h.dist - sc.dist) < cfg.converged_cells * cfg.cell
    valid = in_capacity & in_ball & converged

    near = valid & sc.is_object & (jnp.abs(sc.dist) < cfg.contact_dist)
    inside = near & (jnp.sum(sc.normal * sc.toward, axis=-1) > 0.5)
    near_object = jax.ops.segment_sum(near.astype(jnp.int32), h.slot, N_SLOTS)
    penetrating = jax.ops.segment_sum(inside.astype(jnp.int32), h.slot, N_SLOTS)

    if cfg.select == "sort":  # N points uniformly without replacement: the top N of random scores
        score = jnp.where(valid, jax.random.uniform(key, (cfg.max_cells,)), -1.0)
        top, pick = jax.lax.top_k(score, cfg.n_points)
        chosen = top >= 0
    else:
        pick, chosen = systematic_sample(key, valid, cfg.n_points)
    to_palm = lambda v: v[pick] @ hand.palm_rot  # world -> palm frame (R^T v, row form)
    slot = h.slot[pick]
    features = jnp.concatenate(
        [
            to_palm(x - hand.palm_centre),
            to_palm(h.toward),
            to_palm(sc.toward),
            h.dist[pick, None],
            sc.dist[pick, None],
            h.inner[pick, None],
            sc.is_object[pick, None].astype(jnp.float32),
            jax.nn.one_hot(slot, N_SLOTS, dtype=jnp.float32)[:, 1:],
        ],
        axis=-1,
    )
    return Ibs(
        features=jnp.where(chosen[:, None], features, 0.0),
        points=jnp.where(chosen[:, None], x[pick], 0.0),
        valid=chosen,
        slot=jnp.where(chosen, slot, 0),
        near_object=near_object,
        penetrating=penetrating,
        n_cells=n_cells,
        n_projected=jnp.sum(valid, dtype=jnp.int32),
        n_blocks=n_blocks,
    )
