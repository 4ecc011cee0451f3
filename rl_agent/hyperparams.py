"""Settings of a learner per task family, kept as data: ``rl_agent/hyperparams/<algo>.yml`` (the way
rl-baselines3-zoo keeps ``hyperparams/<algo>.yml`` per environment).

Each file maps a task (``pick``, ``place``, ``reach``) to TrainConfig fields. ``kuka-cell train-agent --algo
tqc --task pick`` takes the ``pick`` entry of ``tqc.yml`` for every field that its command line does not give;
a flag always wins. The run's ``config.json`` and card hold the settings that resulted, and the card says which
entry gave which of them (``hyperparams``). An algorithm without a file (``ppo``: the thesis's settings are
TrainConfig's defaults) is unchanged.
"""
from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import yaml

from rl_agent.config import TrainConfig

FOLDER = Path(__file__).parent / "hyperparams"


def table(algo: str) -> dict:
    """``hyperparams/<algo>.yml`` as a dict of task -> settings ({} where the algorithm has no file)."""
    path = FOLDER / f"{algo}.yml"
    if not path.exists():
        return {}
    data = yaml.safe_load(path.read_text()) or {}
    known = {f.name for f in fields(TrainConfig)}
    for task, entry in data.items():
        if unknown := sorted(set(entry) - known):
            raise ValueError(f"{path.name}: {task}: unknown training settings {unknown}")
    return data


def with_hyperparams(c: TrainConfig, given: set[str]) -> tuple[TrainConfig, dict | None]:
    """``c`` with its algorithm's entry for its task applied to the fields not in ``given`` (those named on the
    command line); and what the card records of it (None where no entry applies)."""
    entry = table(c.algo).get(c.task)
    if not entry:
        return c, None
    applied = {k: tuple(v) if isinstance(v, list) else v for k, v in entry.items() if k not in given}
    origin = {"file": f"rl_agent/hyperparams/{c.algo}.yml", "entry": c.task, "applied": sorted(applied),
              "overridden": sorted(set(entry) & given)}
    return c.replace(**applied), origin
