"""The trained policies shipped inside the package: a fresh install can evaluate and film a learned
grasp without training one first (`xhand evaluate --shipped NAME`).

Each is a run folder cut down to its policy (policy.json, policy.msgpack, as xhand train writes
them with every checkpoint), its run.json (the configs and train objects it was made with) and an
ABOUT.md that says which command made it and what it lifts; learn.checkpoint.load_policy reads it
like any run's.
"""

from __future__ import annotations

from pathlib import Path

from xhand_mjx.learn.checkpoint import CheckpointError

SHIPPED = Path(__file__).resolve().parents[1] / "data" / "policies"


def shipped_names() -> list[str]:
    """The names of the shipped policies, sorted."""
    return sorted(p.name for p in SHIPPED.iterdir() if (p / "policy.json").is_file()) if SHIPPED.is_dir() else []


def shipped_folder(name: str) -> Path:
    """The folder of the shipped policy `name`; CheckpointError naming the shipped ones."""
    names = shipped_names()
    if name not in names:
        raise CheckpointError(f"no shipped policy {name!r}; shipped: {', '.join(names) or 'none'}")
    return SHIPPED / name
