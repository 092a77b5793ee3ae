"""The learned adapter of every built-in hand against zero joint change and damped least squares.

    python experiments/probes/check_adapters.py                         # all five hands, 2000 updates
    python experiments/probes/check_adapters.py --hands shadow --steps 500

For each hand: trains its adapter (learn.adapter.train_adapter: fresh random targets each
update) and reports, on held-out targets FK(j + dj*) with j uniform in the joint range and dj*
uniform within +-0.025 rad, the RMS keypoint error of
- zero joint change (the reference of the acceptance: the learned one must cut it by 80%),
- the learned adapter,
- damped least squares on the FK Jacobian (lambda as the env's IK adapter), for comparison,
and the self-collision the change adds. Writes experiments/results/adapters_<device>.md.
"""

from __future__ import annotations

import argparse
import datetime
import shlex
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from xhand_mjx import hands
from xhand_mjx.env.core import ActionConfig
from xhand_mjx.learn.adapter import (
    AdapterConfig,
    HandKinematics,
    init_adapter,
    keypoint_error,
    keypoint_targets,
    make_adapter,
    random_targets,
    train_adapter,
)

REPO = Path(__file__).resolve().parents[2]  # the repo root: experiments/<room>/<script>.py


def dls(kin: HandKinematics, joints, keypoints, displacements, damping: float, step: float):
    """Damped least squares on the FK Jacobian of the present finger keypoints, clipped."""
    mask = kin.mask[2:, None]

    def one(j, p, d):
        want = (keypoint_targets(p[None], d[None])[0] - p[2:]) * mask
        jac = jax.jacfwd(lambda q: kin.keypoints(q)[2:] * mask)(j).reshape(-1, kin.nu)
        dq = jnp.linalg.solve(jac.T @ jac + damping**2 * jnp.eye(kin.nu), jac.T @ want.reshape(-1))
        return jnp.clip(dq, -step, step)

    return jax.vmap(one)(joints, keypoints, displacements)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hands", default="shadow,schunk,mano,rutgers,allegro")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--held-out", type=int, default=1024)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    device = jax.devices()[0]
    dev_name = device.device_kind if device.platform == "gpu" else "cpu"
    actions = ActionConfig()
    rows = []
    for name in args.hands.split(","):
        kin = HandKinematics(hands.load(name))
        adapter = make_adapter(kin, AdapterConfig())
        params = init_adapter(adapter, jax.random.PRNGKey(0))
        t0 = time.time()
        params, losses = train_adapter(params, adapter, kin, jax.random.PRNGKey(1), args.steps, args.batch)
        losses.block_until_ready()
        seconds = time.time() - t0
        j, p, d, dj_true = random_targets(kin, jax.random.PRNGKey(12345), args.held_out)
        learned = adapter.apply(params, j, p, d)
        errors = {
            "zero": keypoint_error(kin, j, p, d, jnp.zeros_like(dj_true)),
            "learned": keypoint_error(kin, j, p, d, learned),
            "dls": keypoint_error(kin, j, p, d, dls(kin, j, p, d, actions.ik_damping, actions.joint_step)),
        }
        added = jax.vmap(kin.self_collision)(kin.clamp(j + learned), j)
        mean = {k: 1e3 * float(v.mean()) for k, v in errors.items()}
        cut = 1.0 - mean["learned"] / mean["zero"]
        rows.append(
            (name, kin.nu, mean, cut, 1e6 * float(added.mean()), seconds, float(np.mean(np.asarray(losses)[-100:])))
        )
        print(
            f"{name}: zero {mean['zero']:.3f} mm, learned {mean['learned']:.3f} mm ({100 * cut:.1f}% cut), "
            f"dls {mean['dls']:.3f} mm; {seconds:.0f} s",
            flush=True,
        )
    out = args.out or REPO / "experiments" / "results" / f"adapters_{dev_name.lower().replace(' ', '_')}.md"
    lines = [
        f"# Learned adapters vs zero change and damped least squares ({dev_name})",
        "",
        (
            f"- date {datetime.date.today()}, jax {jax.__version__}; command `python "
            f"{shlex.join(['experiments/probes/check_adapters.py', *sys.argv[1:]])}`"
        ),
        (
            f"- {args.steps} Adam updates of batch {args.batch} per hand (fresh random targets each); held-out: "
            f"{args.held_out} targets FK(j + dj*), j uniform in the joint range, dj* uniform within +-"
            f"{actions.joint_step} rad; errors are RMS over the present finger keypoints, mean over targets"
        ),
        "",
        (
            "| hand | nu | zero change (mm) | learned (mm) | cut | DLS IK (mm) | added self-overlap (mm^2) "
            "| train (s, incl. compile) | final loss |"
        ),
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, nu, mean, cut, added, seconds, loss in rows:
        lines.append(
            f"| {name} | {nu} | {mean['zero']:.3f} | {mean['learned']:.3f} | {100 * cut:.1f}% | "
            f"{mean['dls']:.3f} | {added:.4f} | {seconds:.0f} | {loss:.4f} |"
        )
    ok = all(r[3] >= 0.8 for r in rows)
    lines += ["", f"{sum(r[3] >= 0.8 for r in rows)} of {len(rows)} hands cut the error by 80% or more."]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
