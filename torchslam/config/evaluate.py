"""Schema of ``train/evaluate.py`` and the rule that makes the checkpoint's training config the default.

``conf/evaluate.yaml`` extends :class:`EvalRunConfig`. The simulator groups are those of
:mod:`torchslam.config.sim`, plus one extra option per group, ``from_checkpoint``, registered here:

    world: from_checkpoint      # every key '???': take the checkpoint's training value
    world: default              # conf/world/default.yaml: the repository defaults, whatever was trained

``from_checkpoint`` (the default of every group in ``conf/evaluate.yaml``) is the group's schema with every
value MISSING (``???``). Whatever sets a key -- an ``eval_experiment`` preset or the command line
(``world.num_landmarks=40``) -- replaces the MISSING value; :func:`effective_sim_config` then takes the
checkpoint's ``policy/manifest.json`` ``config`` group by group and overwrites exactly the keys that are
set. Keys stay typed (``noise.sigma_theta=abc`` fails in Hydra) and a mistyped key fails with Hydra's
"not in struct" error. With ``checkpoint=hand`` there is no training config, and the repository defaults
(the schema defaults, equal to ``conf/<group>/default.yaml``) take its place.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, OmegaConf

from . import sim

# the groups an evaluation inherits from the checkpoint (the action set comes with the policy itself)
SIM_GROUPS = ("world", "noise", "sensor", "controller", "filter")
HAND = "hand"  # checkpoint=hand / baseline=hand: the hand controller instead of a learned policy


def _from_checkpoint_schema(schema: type) -> type:
    """A copy of a simulator schema whose every field defaults to MISSING (same names and types)."""
    hints = typing.get_type_hints(schema)
    fields = [(f.name, hints[f.name], field(default=MISSING)) for f in dataclasses.fields(schema)]
    return dataclasses.make_dataclass(f"FromCheckpoint{schema.__name__}", fields)


FROM_CHECKPOINT = {g: _from_checkpoint_schema(sim.GROUPS[g]) for g in SIM_GROUPS}


@dataclass
class EvalConfig:
    trials: int = 300  # [-] test trials (paper Fig. 5b: 300)
    waypoints: int = 4  # [-] legs per trial (waypoints visited after the start)
    iterate: str = "receding"  # policy of horizon T on more than T legs: "receding" or "restart"
    allow_train_seed: bool = False  # permit seed == the checkpoint's training seed
    require_baseline: bool = False  # refuse baseline=hand (presets that compare two checkpoints: C6)
    # [m] count legs leaving the corridor around their start-goal line (corridor_violations); null: the
    # checkpoint's reward.corridor_width (none: not counted)
    corridor_width: float | None = None


@dataclass
class RefineConfig:
    """Gradient refinement of the checkpoint's actions at decision time (torchslam.refine)."""

    steps: int = 0  # [-] projected gradient steps on the expected end-of-leg pose trace; 0: off
    lr: float = 0.05  # step size in box units (1 = a parameter's whole range)
    draws: int = 4  # [-] belief worlds (pose from the belief, unmapped landmarks from the prior) per decision
    method: str = "linesearch"  # "linesearch" (backtracking steepest descent) or "adam"
    backtrack: int = 7  # [-] line search: trial steps lr 2^-j, j < backtrack


@dataclass
class PlotConfig:
    enabled: bool = True  # write summary.png and example_trial.png
    example_trial: int = 0  # [-] index of the trial drawn learned vs hand
    ellipse_every: int = 8  # [steps] pose 2-sigma ellipses along the drawn trajectory; 0 disables
    landmark_ellipses: bool = True  # 2-sigma ellipses of the mapped landmarks at the end of the trial
    dpi: int = 150  # [dots/inch] of summary.png and example_trial.png


@dataclass
class EvalRunConfig:
    """Top level of ``conf/evaluate.yaml``."""

    checkpoint: str = MISSING  # PSDP run directory (or its policy/), or "hand"
    baseline: str = HAND  # a second checkpoint evaluated on the same trials (C6), or "hand"
    seed: int = 1  # eval seed; trial and noise seeds are derived from it and must differ from training
    dtype: str = "float64"
    device: str = "cpu"
    num_threads: int = 1  # torch intra-op threads; 0 keeps torch's default
    overwrite: bool = False  # replace the metrics and figures of an evaluation already in hydra.run.dir
    eval: EvalConfig = field(default_factory=EvalConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    plot: PlotConfig = field(default_factory=PlotConfig)
    world: Any = MISSING
    noise: Any = MISSING
    sensor: Any = MISSING
    controller: Any = MISSING
    filter: Any = MISSING


def run_name(*, _root_: DictConfig) -> str:
    """``<checkpoint>[_vs_<baseline>]_s<seed>`` for the run directory (the ``eval_name`` resolver of
    ``conf/evaluate.yaml``): a run directory's own name, ``hand`` for the hand controller."""

    def short(key: str) -> str:
        if OmegaConf.is_missing(_root_, key):
            return "no-checkpoint"
        p = Path(str(_root_[key]).rstrip("/"))
        return (p.parent.name if p.name == "policy" else p.name) or str(p)

    vs = "" if str(_root_.get("baseline", HAND)) == HAND else f"_vs_{short('baseline')}"
    return f"{short('checkpoint')}{vs}_s{_root_.get('seed')}"


def register(cs: ConfigStore | None = None) -> None:
    """Store the schemas (``evaluate_schema``, ``<group>/from_checkpoint``) in the ConfigStore."""
    cs = ConfigStore.instance() if cs is None else cs
    sim.register(cs)
    cs.store(name="evaluate_schema", node=EvalRunConfig)
    OmegaConf.register_new_resolver("eval_name", run_name, replace=True)
    for group, node in FROM_CHECKPOINT.items():
        cs.store(group=group, name="from_checkpoint", node=node)


def set_keys(node: DictConfig) -> dict[str, Any]:
    """The keys of a group node that are set (not MISSING), as plain values."""
    plain = OmegaConf.to_container(node)
    return {k: plain[k] for k in node if not OmegaConf.is_missing(node, k)}


def split(cfg: DictConfig) -> tuple[EvalRunConfig, dict[str, dict[str, Any]]]:
    """The edge of ``train/evaluate.py``: ``(top level as an EvalRunConfig, {group: the keys set})``.

    The simulator groups hold MISSING values (``from_checkpoint``) until :func:`effective_sim_config`
    fills them from the checkpoint, so they come back as plain dicts of the keys that are set, and the
    rest is converted once with ``OmegaConf.to_object`` (its sim groups are ``None``).

    Raises:
        ValueError: ``checkpoint`` is not given (``checkpoint: required ...``).
    """
    if OmegaConf.is_missing(cfg, "checkpoint"):
        raise ValueError("checkpoint: required (a PSDP run directory or 'hand'), got ???")
    overrides = {g: set_keys(cfg[g]) for g in SIM_GROUPS}
    top = cfg.copy()
    for g in SIM_GROUPS:
        top[g] = None
    return OmegaConf.to_object(top), overrides


def effective_sim_config(
    training: dict[str, Any] | None, overrides: dict[str, DictConfig | dict[str, Any]]
) -> dict[str, Any]:
    """The simulator config an evaluation runs with.

    Args:
        training: the checkpoint's training config (``manifest["config"]``), or ``None`` (hand controller:
            the schema defaults).
        overrides: ``{group: node}``; the set (non-MISSING) keys of each node replace the training values.

    Returns:
        ``{group: schema instance}`` for :data:`SIM_GROUPS` (typed and validated by OmegaConf).

    Raises:
        ValueError: a training group that does not fit the current schema (``checkpoint: ...``).
    """
    out = {}
    for group in SIM_GROUPS:
        base = OmegaConf.structured(sim.GROUPS[group])
        if training is not None and group in training:
            try:
                base = OmegaConf.merge(base, training[group])
            except Exception as e:  # a manifest from another version of the schema
                msg = " ".join(str(e).split("\n")[:1])
                raise ValueError(
                    f"checkpoint: training config group {group!r} does not fit the schema ({msg})"
                ) from None
        node = overrides.get(group)
        if node is not None:
            keys = set_keys(node) if isinstance(node, DictConfig) else dict(node)
            base = OmegaConf.merge(base, keys)
        out[group] = OmegaConf.to_object(base)
    return out


def as_plain(cfg: dict[str, Any]) -> dict[str, Any]:
    """``{group: dict}`` of :func:`effective_sim_config`'s dataclasses (for JSON)."""
    return {g: dataclasses.asdict(v) for g, v in cfg.items()}


def resolved_evaluation(cfg: DictConfig, effective: dict[str, Any]) -> dict[str, Any]:
    """The evaluation config as plain data with every simulator group's values those the run used.

    ``cfg``'s simulator groups hold ``???`` for every key taken from the checkpoint (``from_checkpoint``);
    here they are replaced by ``effective`` (:func:`effective_sim_config`), and ``from_checkpoint`` lists
    the dotted keys that came from the checkpoint rather than from a preset or the command line.
    """
    out = OmegaConf.to_container(cfg, resolve=True, throw_on_missing=False)
    taken = []
    for group in SIM_GROUPS:
        node = cfg.get(group)
        if node is None or group not in effective:
            continue
        taken += [f"{group}.{k}" for k in node if OmegaConf.is_missing(node, k)]
        out[group] = dataclasses.asdict(effective[group])
    out["from_checkpoint"] = taken
    return out
