"""What a portable continuation costs the critic: from one training state (Shadow, 2 cubes, 4 envs,
N 128, IK adapters; 20 expert steps, then 20 of training), 40 more steps (i) straight on,
(ii) as a portable continuation (learn.fitting.completed(portable_part(...)): fresh envs, empty
rings refilled by 20 expert steps, fresh Adam, target := critic), and (iii) with one of those
changes alone. Prints the mean critic loss and policy entropy per 10 steps of each.
  python experiments/probes/continuation_probe.py   (CPU: some 6 minutes, the train step's compile included)
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from xhand_mjx.cli import loaders
from xhand_mjx.env.core import GraspEnv
from xhand_mjx.learn.train import TrainConfig, Trainer, completed, portable_part


def main() -> None:
    env = GraspEnv(
        loaders.load_hand("shadow", None), loaders.prepared_objects("cube_3,cube_5"), loaders.run_env_config(128)
    )
    cfg = TrainConfig(envs=4, batch=16, updates=1, buffer=1000, adapters=())
    cfg = dataclasses.replace(cfg, sac=dataclasses.replace(cfg.sac, bc_weight=0.0))  # `xhand train`'s, --imitation 0
    trainer = Trainer({"shadow": env}, cfg)
    key = jax.random.PRNGKey(0)
    state = trainer.init(key)
    for k in range(40):
        state, _ = trainer.jit_step(state, k < 20, True)
    fresh = trainer.init(jax.random.fold_in(key, 40))  # what fit's portable restore starts from
    sac = state.sac
    variants = {
        "straight on": (state, 0),
        "portable continuation": (completed(portable_part(state), fresh), 20),
        "fresh Adam only": (
            state.replace(sac=sac.replace(actor_opt=fresh.sac.actor_opt, critic_opt=fresh.sac.critic_opt)),
            0,
        ),
        "target := critic only": (state.replace(sac=sac.replace(target=sac.critic)), 0),
        "empty rings + refill only": (state.replace(agent=fresh.agent, expert=fresh.expert), 20),
        "fresh envs only": (
            state.replace(
                hands=tuple(
                    h.replace(env=f.env, obs=f.obs, pending=f.pending)
                    for h, f in zip(state.hands, fresh.hands, strict=True)
                )
            ),
            0,
        ),
    }
    for name, (start, expert_steps) in variants.items():
        # a copy: the variants share arrays with `state`, and the step donates its state
        s, rows = jax.device_put(jax.tree.map(jnp.copy, start), jax.devices()[0]), []
        for k in range(40):
            s, m = trainer.jit_step(s, k < expert_steps, True)
            rows.append((float(m["critic_loss"]), float(m["entropy"])))
        rows = np.array(rows).reshape(4, 10, 2).mean(axis=1)
        print(
            f"{name}: critic loss per 10 steps {np.round(rows[:, 0], 2).tolist()}, "
            f"entropy {np.round(rows[:, 1], 1).tolist()} (0: expert steps, no update)",
            flush=True,
        )


if __name__ == "__main__":
    main()
