"""Probe: can the default networks learn to act like the scripted expert from its replay rows?

    python experiments/probes/imitation_probe.py --hand shadow --envs 8 --warmup 300 --points 128 \
        --updates 3000 [--plain-stop] [--net point_sharing=all --net point_sharing=critic] \
        --out experiments/results/imitation_probe_balanced_cpu.md

The joint run leans on the imitation term (`xhand train --imitation`) to start near the expert
in minutes instead of days. This checks that part alone, at sizes a CPU can take:

1. `learn.train.Trainer`'s warm-up (the expert acting, its rows filling the expert ring) for
   `--warmup` env steps of `--envs` envs of one hand;
2. the rows split by time: the last `--held-out` share (later episodes' states) is held out;
3. SAC updates (`learn.sac.Sac.update`, the train step's update) on batches of the other rows,
   all marked as expert rows, with `--imitation` as the weight;
4. every so often: the held-out error of the greedy action (tanh of the mean) against the
   expert's, per action part (wrist, keypoints, stop), beside the error of the constant action
   that fits the training rows best (their mean); and the stops: the held-out rows where the
   expert stops (a_s > 0) and the greedy action does too, and false stops elsewhere.

With several `--net` variants, each trains from its own fresh parameters on the same rows and
batches (the warm-up runs once), one table per variant.

Not a success rate: the greedy policy is not stepped here (the grid evaluation does that).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import sys
import time
from pathlib import Path

# experiments/ on the path (whether run from the repo root or from this folder): the helpers the
# scripts share are in experiments/common.py
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import jax
import jax.numpy as jnp
import numpy as np
from common import net_variant

from xhand_mjx import hands
from xhand_mjx.env.actions import ACTION_DIM
from xhand_mjx.env.core import GraspEnv, train_env_config
from xhand_mjx.learn.networks import WRIST, CriticEnsemble, Policy, sac_networks
from xhand_mjx.learn.sac import Sac
from xhand_mjx.learn.train import TrainConfig, Trainer
from xhand_mjx.objects.prepare import prepare_builtin

REPO = Path(__file__).resolve().parents[2]  # the repo root: experiments/<room>/<script>.py
PARTS = {"wrist": slice(0, WRIST), "keypoints": slice(WRIST, -1), "stop": slice(-1, None)}


def held_out_errors(actor, params, rows, fit_mean):
    """Mean squared error per existing action entry, by part, of the greedy action and of the
    constant `fit_mean`; and of the rows where the expert stops (a_s > 0) those where the greedy
    action stops too, and of the others those where it stops."""
    mean, _, mask = actor(params, rows.obs)
    greedy, want, mask = np.tanh(np.asarray(mean)), np.asarray(rows.action), np.asarray(mask)
    out = {}
    for part, cut in PARTS.items():
        m = mask[:, cut]
        out[part] = float(np.sum(((greedy - want)[:, cut] ** 2) * m) / max(m.sum(), 1))
        out[f"{part} (mean action)"] = float(np.sum(((fit_mean - want)[:, cut] ** 2) * m) / max(m.sum(), 1))
    stops, stopped = want[:, -1] > 0, greedy[:, -1] > 0  # a_s > 0 ends the reach
    out["stops caught"] = f"{int(np.sum(stopped & stops))}/{int(np.sum(stops))}"
    out["false stops"] = f"{int(np.sum(stopped & ~stops))}/{int(np.sum(~stops))}"
    return out


def fit_variant(trainer, config, variant: str, state, train, test, fit_mean, args):
    """`args.updates` SAC updates of fresh networks of `variant` (the first variant: the trainer's
    own, as initialised with its state) on batches of `train`, all expert rows; the held-out
    errors every `args.every` updates. The batches' key is the same for every variant. Returns
    ([(updates, errors, metrics)], seconds)."""
    if variant == args.net[0]:
        sac, sac_state = trainer.sac, state.sac
    else:
        net = net_variant(variant)
        policy, critic = Policy(net), CriticEnsemble(net)
        sac = Sac(config=config.sac, **sac_networks(policy, critic))
        tokens = jax.tree.map(lambda x: x[: args.envs], train.obs)
        k_net, k_crit = jax.random.split(jax.random.PRNGKey(args.seed + 2))
        actor = policy.init(k_net, tokens)
        sac_state = sac.init(actor, critic.init(k_crit, tokens, jnp.zeros((args.envs, ACTION_DIM))))
    cut = len(train.action)

    @jax.jit
    def updates(sac_state, key):
        def one(s, k):
            k_rows, k_upd = jax.random.split(k)
            index = jax.random.randint(k_rows, (args.batch,), 0, cut)
            batch = jax.tree.map(lambda d: d[index], train)
            return sac.update(s, batch, k_upd, demo=jnp.ones(args.batch))

        return jax.lax.scan(one, sac_state, jax.random.split(key, args.every))

    key, lines = jax.random.PRNGKey(args.seed + 1), []
    lines.append((0, held_out_errors(sac.actor, sac_state.actor, test, fit_mean), {}))
    t1 = time.monotonic()
    for done in range(args.every, args.updates + 1, args.every):
        key, k = jax.random.split(key)
        sac_state, metrics = updates(sac_state, k)
        lines.append(
            (
                done,
                held_out_errors(sac.actor, sac_state.actor, test, fit_mean),
                {m: float(jnp.mean(v)) for m, v in metrics.items()},
            )
        )
        print(variant, done, lines[-1][1], file=sys.stderr)
    return lines, time.monotonic() - t1


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hand", default="shadow")
    ap.add_argument("--objects", default="box_7x7x3,cylinder_r3_h10,soap_9x6x3,cube_5")
    ap.add_argument("--envs", type=int, default=8)
    ap.add_argument("--warmup", type=int, default=150)
    ap.add_argument("--points", type=int, default=128)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--updates", type=int, default=2000)
    ap.add_argument("--every", type=int, default=250, help="updates between held-out measurements")
    ap.add_argument("--imitation", type=float, default=0.2)
    ap.add_argument("--held-out", type=float, default=0.2)
    ap.add_argument("--plain-stop", action="store_true", help="the stop's error not class-balanced (bc_balanced off)")
    ap.add_argument(
        "--net",
        action="append",
        help="NetConfig variant: 'default' or 'field=value+field=value', e.g. point_mlp=64-128; "
        "repeat to compare several on the same rows (default: 'default')",
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=REPO / "experiments" / "results" / "imitation_probe_cpu.md")
    args = ap.parse_args(argv)
    args.net = args.net or ["default"]

    t0 = time.monotonic()
    objects = prepare_builtin(names=args.objects.split(","))
    env = GraspEnv(hands.load(args.hand), objects, train_env_config(args.points))  # xhand train's env
    capacity = args.envs * args.warmup
    config = TrainConfig(
        envs=args.envs, batch=args.batch, buffer=args.envs, expert_buffer=capacity, net=net_variant(args.net[0])
    )
    config = dataclasses.replace(
        config,
        sac=dataclasses.replace(
            config.sac, bc_weight=args.imitation, bc_balanced=None if args.plain_stop else config.sac.bc_balanced
        ),
    )
    trainer = Trainer({args.hand: env}, config)
    state = trainer.init(jax.random.PRNGKey(args.seed))
    for _ in range(args.warmup):
        state, _ = trainer.jit_step(state, True)
    n = int(state.expert.size)  # rows in the order written (the ring does not wrap: capacity >= rows)
    h = state.hands[0]
    print(
        f"warm-up: {n} expert rows, {int(h.episodes)} episodes, {int(h.successes)} lifted, "
        f"{time.monotonic() - t0:.0f} s",
        file=sys.stderr,
    )
    cut = round(n * (1 - args.held_out))
    rows = jax.tree.map(lambda x: x[:n], state.expert.data)
    train = jax.tree.map(lambda x: x[:cut], rows)
    test = jax.tree.map(lambda x: x[cut:], rows)
    fit_mean = np.asarray(jnp.mean(train.action, axis=0))

    tables = []
    for variant in args.net:
        lines, train_s = fit_variant(trainer, config, variant, state, train, test, fit_mean, args)
        tables.append((variant, lines, train_s))
    command = " ".join(argv if argv is not None else sys.argv[1:])
    out = [
        f"# Imitation probe: {args.hand}'s scripted expert, held-out action error ({jax.devices()[0].device_kind})",
        "",
        (
            f"- date {datetime.date.today()}, jax {jax.__version__}; command "
            f"`python experiments/probes/imitation_probe.py {command}`"
        ),
        (
            f"- {n} expert rows from {args.warmup} warm-up steps of {args.envs} envs ({int(h.episodes)} episodes, "
            f"{int(h.successes)} lifted) over {args.objects}; N = {args.points}; the last {len(test.action)} rows "
            f"held out; batch {args.batch}, imitation weight {args.imitation}, stop error "
            f"{'plain' if args.plain_stop else 'class-balanced (bc_balanced)'}"
        ),
        "",
        (
            "Mean squared error per existing action entry (actions in [-1, 1]); 'mean action': the training rows' "
            "mean action, the best constant."
        ),
    ]
    for variant, lines, train_s in tables:
        first = lines[0][1]
        out += [
            "",
            f"## networks: {variant}",
            "",
            f"{args.updates} updates in {train_s:.0f} s ({args.updates / train_s:.1f} updates/s, compile included)",
            "",
            "| updates | wrist | keypoints | stop | stops caught | false stops | imitation (train batch) | critic loss |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for done, err, met in lines:
            out.append(
                f"| {done} | {err['wrist']:.4f} | {err['keypoints']:.4f} | {err['stop']:.4f} | "
                f"{err['stops caught']} | {err['false stops']} | {met.get('imitation', float('nan')):.4f} | "
                f"{met.get('critic_loss', float('nan')):.2f} |"
            )
        out.append(
            f"| mean action | {first['wrist (mean action)']:.4f} | {first['keypoints (mean action)']:.4f} | "
            f"{first['stop (mean action)']:.4f} | | | | |"
        )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(out) + "\n")
    print("\n".join(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
