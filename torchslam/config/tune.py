"""Schema of ``train/tune.py``: an Optuna study over the keys of one training script (:mod:`torchslam.tuning`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore


@dataclass
class TuneConfig:
    """Top level of ``conf/tune.yaml`` (reasons in docs/rl.md)."""

    script: str = "ppo"  # the training script tuned: psdp, gradient or ppo
    overrides: list[str] = field(default_factory=list)  # the script's overrides of every trial
    space: dict[str, Any] = field(default_factory=dict)  # key -> {type, low, high, log} | {type, choices}
    trials: int = 20  # [-] trials of the study in all (a resumed study runs the rest)
    seed: int = 0  # the TPE sampler's seed (the trials train with the script's own seed)
    pruner: str = "median"  # median (Optuna's MedianPruner on the validation at checkpoints) or none
    startup_trials: int = 5  # [-] trials before TPE models the space and before the pruner prunes
    validation_states: int = 256  # [-] training-seed start states of the objective
    resume: bool = False  # continue the study in hydra.run.dir
    num_threads: int = 1


def register(cs: ConfigStore | None = None) -> None:
    cs = ConfigStore.instance() if cs is None else cs
    cs.store(name="tune_schema", node=TuneConfig)
