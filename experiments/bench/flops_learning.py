"""Where an SAC update's floating-point operations go: XLA's count (cost_analysis of each piece,
jitted alone) for the networks' passes and the update's parts, with the per-point MLP's
forward and backward passes over the B x N points counted in each (common.point_passes).

    python experiments/bench/flops_learning.py --batch 64 --points 256 \
        --variants default,point_sharing=critic,point_sharing=all

A variant is bench_learning's (common.net_variant): "default" or "field=value+field=value" of NetConfig
("point_sharing=all+point_mlp=64-128"). Writes a markdown table to --out.
"""

from __future__ import annotations

import argparse
import datetime
import sys
from pathlib import Path

# experiments/ on the path (whether run from the repo root or from this folder): the helpers the
# scripts share are in experiments/common.py
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp
from common import net_variant, point_passes, update_setup, xla_flops

from xhand_mjx.learn.networks import (
    CriticEnsemble,
    NetConfig,
    PointEncoder,
    Policy,
)


def pieces(net: NetConfig, batch: int, n_points: int) -> list[tuple[str, object, tuple]]:
    """(name, function, arguments) of the network passes and the update's parts for one net."""
    sac, state, rows = update_setup(net, batch, n_points)
    policy, critic, obs, next_obs, action = Policy(net), CriticEnsemble(net), rows.obs, rows.next_obs, rows.action
    points = PointEncoder(net).init(jax.random.PRNGKey(2), obs)
    y_g = jnp.zeros(batch)
    features = None if sac.encode is None else sac.encode(state.critic, obs)
    next_features = None if sac.encode is None else sac.encode(state.target, next_obs)
    key = jax.random.PRNGKey(1)

    def point_net_grad(p, inp):
        return jax.grad(lambda q: jnp.sum(PointEncoder(net).apply(q, inp)))(p)

    def critic_grad(params, rows, y):
        return jax.grad(sac.critic_loss, has_aux=True)(params, rows, y)

    def actor_grad(actor, critic_params, log_alpha, inp, kk, feats):
        return jax.grad(sac.actor_loss, has_aux=True)(actor, critic_params, log_alpha, inp, kk, None, None, feats)

    return [
        ("PointNet forward (one, pooled)", PointEncoder(net).apply, (points, obs)),
        ("PointNet forward + weight gradient", point_net_grad, (points, obs)),
        ("policy forward", policy.apply, (state.actor, obs)),
        (f"critic ensemble forward (E {net.ensemble})", critic.apply, (state.critic, obs, action)),
        (
            "update: target y (actor on s', target critic; shared s' features given)",
            sac.critic_targets,
            (state, rows, key, next_features),
        ),
        ("update: critic loss + gradient", critic_grad, (state.critic, rows, y_g)),
        (
            "update: actor loss + gradient (critic on s, ã; shared s features given)",
            actor_grad,
            (state.actor, state.critic, state.log_alpha, obs, key, features),
        ),
        ("update: whole (with optimisers, Polyak)", sac.update, (state, rows, key)),
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--points", type=int, default=256)
    ap.add_argument("--variants", default="default,point_sharing=critic,point_sharing=all")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    lines = [
        (
            f"- date {datetime.date.today()}, jax {jax.__version__}, device {jax.devices()[0].device_kind}; "
            f"command `python experiments/bench/flops_learning.py {' '.join(sys.argv[1:])}`"
        ),
        "",
        "| variant | piece | GFLOP (XLA) | point passes fwd/bwd |",
        "|---|---|---|---|",
    ]
    for variant in args.variants.split(","):
        net = net_variant(variant)
        for name, fn, fn_args in pieces(net, args.batch, args.points):
            flops = xla_flops(jax.jit(fn), *fn_args) / 1e9
            fwd, bwd = point_passes(fn, fn_args, args.batch, args.points, net)
            lines.append(f"| {variant} | {name} | {flops:.3f} | {fwd}/{bwd} |")
            print(lines[-1], flush=True)
    text = "\n".join(lines) + "\n"
    if args.out:
        args.out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
