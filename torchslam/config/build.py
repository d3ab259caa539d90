"""The one place where a config becomes library objects, and where its values are checked.

A script composes its config with Hydra and converts it **once** with ``OmegaConf.to_object`` into the
schema dataclasses of :mod:`torchslam.config.sim`, :mod:`~torchslam.config.psdp` and
:mod:`~torchslam.config.evaluate`; the functions here take those dataclasses (never a ``DictConfig``)
and return library objects. Every value is checked once: by the library constructor that receives it
(``MotionModel``, ``WorldSettings``, ``PSDPSettings``, ...), whose error names its own parameter, or here,
for the values no library object owns (``dtype``, ``device``, ``num_threads``, ``psdp.cv_folds``).
:func:`keys` turns a library error into a :class:`ConfigError` that names the config key::

    MotionModel(sigma_trans=inf)  ->  ValueError("sigma_trans: must be finite and >= 0, got inf")
    motion_model(cfg.noise)       ->  ConfigError("noise.sigma_trans: must be finite and >= 0, got inf")
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import math
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from hydra.utils import to_absolute_path
from omegaconf import DictConfig, OmegaConf

from ..controller import ControllerParams
from ..ekf import EKFSLAM
from ..evaluation import TrialSettings
from ..gradient import DistillSettings, GradientLearner, GradientSettings, distill_policy
from ..motion import MotionModel
from ..noise import derive_seed
from ..policy import Classifier, MLPClassifier, Policy, SVMClassifier, ValueKernelRidge, ValueMLP
from ..policy.bagging import BaggedClassifier
from ..policy.io import PolicyFileError
from ..psdp import PSDP, PSDPSettings, param_grid
from ..refine import DecisionSettings, RefinedPolicy
from ..replay import HeadingBias, Recovery
from ..rollout import Simulator
from ..runs import Checkpoint, TrainingRun, config_differences, flatten
from ..sensor import RangeBearingSensor
from ..spline import ActionRanges, sample_action_set
from ..world import WorldSettings
from .evaluate import HAND, EvalRunConfig, effective_sim_config, split
from .gradient import GradientRunConfig
from .psdp import MLPPolicyConfig, SVMPolicyConfig, TrainConfig, ValueKRRPolicyConfig, ValueMLPPolicyConfig
from .replay import ReplayConfig
from .sim import ActionConfig, ControllerConfig, FilterConfig, NoiseConfig, SensorConfig, WorldConfig

DTYPES = {"float32": torch.float32, "float64": torch.float64}


class ConfigError(ValueError):
    """A config value that cannot run; the message is one line naming the key and the value."""


def _rename(msg: str, names: Mapping[str, str]) -> str:
    """``msg`` with every parameter name of ``names`` (at the start, or before ``=`` / ``:``) replaced."""
    if not names:
        return msg
    pattern = r"(?<![\w.])(" + "|".join(map(re.escape, sorted(names, key=len, reverse=True))) + r")(?=[=:])"
    return re.sub(pattern, lambda m: names[m.group(1)], msg)


@contextmanager
def keys(prefix: str = "", names: Mapping[str, str] | None = None) -> Iterator[None]:
    """Re-raise a library ``ValueError`` as a :class:`ConfigError` that names config keys.

    A library message starts with the parameter it is about (``"m1: must be ..."``). That name, and the
    names of ``names`` wherever they stand before ``=`` or ``:``, become config keys: ``names[name]`` if
    given, else ``prefix.name``. A :class:`ConfigError` passes unchanged.
    """
    try:
        yield
    except ConfigError:
        raise
    except ValueError as e:
        msg = " ".join(str(e).split())
        lead = msg.split(":", 1)[0]
        table = dict(names or {})
        if lead.isidentifier() and lead not in table and prefix:
            table[lead] = f"{prefix}.{lead}"
        out = _rename(msg, table)
        if out == msg and prefix and not lead.isidentifier():
            out = f"{prefix}: {msg}"
        raise ConfigError(out) from None


def _group(prefix: str, schema: Any) -> dict[str, str]:
    """``{field: "prefix.field"}`` for every field of a dataclass schema."""
    return {f.name: f"{prefix}.{f.name}" for f in dataclasses.fields(schema)}


def _fields(cls: type, cfg: Any) -> Any:
    """``cls`` built from the attributes of ``cfg`` that are ``cls``'s fields (generic conversion)."""
    return cls(**{f.name: getattr(cfg, f.name) for f in dataclasses.fields(cls) if hasattr(cfg, f.name)})


# values no library object owns ------------------------------------------------------------------------
def dtype(name: str, key: str = "dtype") -> torch.dtype:
    """``torch.float32`` / ``torch.float64`` from its name."""
    if name not in DTYPES:
        raise ConfigError(f"{key}: must be float32 or float64, got {name}")
    return DTYPES[name]


def device(name: str, key: str = "device") -> torch.device:
    """``cpu`` or an available ``cuda[:n]``."""
    name = str(name)
    if not (name == "cpu" or name == "cuda" or name.startswith("cuda:")):
        raise ConfigError(f"{key}: unknown device {name}")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"{key}: {name} requested but CUDA is not available on this machine")
    return torch.device(name)


def check_threads(n: int, key: str = "num_threads") -> int:
    """Torch intra-op threads: an integer >= 0 (0 keeps torch's default)."""
    if not (isinstance(n, int) and not isinstance(n, bool) and n >= 0):
        raise ConfigError(f"{key}: must be an integer >= 0, got {n}")
    return n


def num_threads(n: int, key: str = "num_threads") -> int:
    """Set torch's intra-op threads to ``n`` (checked by :func:`check_threads`; 0 keeps torch's default)."""
    if check_threads(n, key) > 0:
        torch.set_num_threads(n)
    return n


# the simulator -----------------------------------------------------------------------------------------
def world_settings(cfg: WorldConfig, prefix: str = "world") -> WorldSettings:
    with keys(prefix, _group(prefix, WorldConfig)):
        return _fields(WorldSettings, cfg)


def motion_model(cfg: NoiseConfig, prefix: str = "noise") -> MotionModel:
    """:class:`MotionModel` from a group whose fields are its parameters (``noise``, ``dataset.motion``)."""
    with keys(prefix):
        return MotionModel(**dataclasses.asdict(cfg))


def range_sensor(cfg: SensorConfig, prefix: str = "sensor") -> RangeBearingSensor:
    """:class:`RangeBearingSensor` from a group whose fields are its parameters (``sensor``,
    ``dataset.sensor``: the parameters a group leaves out keep the sensor's defaults)."""
    with keys(prefix, _group(prefix, type(cfg))):
        return RangeBearingSensor(**dataclasses.asdict(cfg))


def controller_params(cfg: ControllerConfig, prefix: str = "controller") -> ControllerParams:
    """:class:`ControllerParams` from the controller group's fields of the same names."""
    with keys(prefix):
        return _fields(ControllerParams, cfg)


def simulator(
    *, noise: NoiseConfig, sensor: SensorConfig, controller: ControllerConfig, filter: FilterConfig
) -> Simulator:
    """The :class:`~torchslam.rollout.Simulator` of four config groups."""
    m, s, c = motion_model(noise), range_sensor(sensor), controller_params(controller)
    names = {
        "max_steps": "controller.max_steps",
        **{k: f"filter.{k}" for k in ("gate_prob", "update", "backend")},
    }
    with keys("", names):
        return Simulator(
            m,
            s,
            c,
            controller.max_steps,
            filter.gate_prob,
            update=filter.update,
            backend=filter.backend,
            whole_leg=filter.whole_leg,
        )


def replay_filter(cfg: ReplayConfig) -> tuple[EKFSLAM, HeadingBias | None, float]:
    """The filter ``train/replay.py`` replays a log with: the EKF of the dataset's motion and sensor noise
    and the gate, the heading-bias state (``None``: off) and the initialising reading's noise scale; a bad
    value is a :class:`ConfigError` naming its key."""
    motion = motion_model(cfg.dataset.motion, prefix="dataset.motion")
    sensor = range_sensor(cfg.dataset.sensor, prefix="dataset.sensor")
    names = {f: f"dataset.{f}" for f in ("error", "retraction", "update_iterations")}
    with keys("", {"gate_prob": "gate_prob", **names}):
        ekf = EKFSLAM(
            motion,
            sensor,
            gate_prob=cfg.gate_prob,
            error=cfg.dataset.error,
            retraction=cfg.dataset.retraction,
            update_iterations=cfg.dataset.update_iterations,
        )
    bias, hb, init_scale = None, cfg.dataset.heading_bias, cfg.dataset.init_noise_scale
    if hb.initial_std is not None:  # HeadingBias names the key (heading_bias.*) and value when refused
        try:
            bias = HeadingBias(
                initial_std=hb.initial_std,
                walk=hb.walk,
                turn_scale_std=hb.turn_scale_std,
                turn_scale_walk=hb.turn_scale_walk,
            )
        except ValueError as e:
            raise ConfigError(f"dataset.{e}") from None
    if not (math.isfinite(init_scale) and init_scale > 0):
        raise ConfigError(f"dataset.init_noise_scale: must be finite and > 0, got {init_scale}")
    return ekf, bias, init_scale


def replay_recovery(cfg: ReplayConfig) -> Recovery | None:
    """The replay's lost-lock rule from ``dataset.recovery`` (``None``: off, ``gated_run: null``); a bad
    value, or the rule without the gate, is a :class:`ConfigError` naming its key."""
    rc = cfg.dataset.recovery
    if rc.gated_run is None:
        return None
    if cfg.gate_prob is None:
        raise ConfigError(
            f"dataset.recovery.gated_run: the lost-lock rule needs the gate (gate_prob), got {rc.gated_run} "
            "with gate_prob=null (dataset.recovery.gated_run=null turns it off)"
        )
    try:
        return Recovery(gated_run=rc.gated_run, position_std=rc.position_std, heading_std=rc.heading_std)
    except ValueError as e:
        raise ConfigError(f"dataset.{e}") from None


def pose_cov(cfg: FilterConfig, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``(3, 3)`` diagonal initial pose covariance from ``filter.initial_pose_std`` [m, m, rad]."""
    std = torch.tensor(list(cfg.initial_pose_std), dtype=dtype)
    if std.shape != (3,) or not torch.isfinite(std).all() or (std < 0).any():
        raise ConfigError(
            f"filter.initial_pose_std: need three finite values >= 0, got {list(cfg.initial_pose_std)}"
        )
    return torch.diag(std.square())


def actions(cfg: ActionConfig, num_actions: int, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """``(A, 3)`` the sampled action set for the ranges and seed of the actions group."""
    with keys("actions", {"num_actions": "psdp.num_actions"}):
        ranges = ActionRanges(tuple(cfg.start_scale), tuple(cfg.arrival_angle), tuple(cfg.end_scale))
        return sample_action_set(num_actions, ranges, seed=cfg.seed, dtype=dtype)


# training ----------------------------------------------------------------------------------------------
_PSDP_KEYS = {
    "horizon": "horizon",
    "seed": "seed",
    "metric": "reward.metric",
    **{f"corridor_{k}": f"reward.corridor_{k}" for k in ("width", "penalty")},
    **{
        k: f"psdp.{k}"
        for k in (
            "m1",
            "m2",
            "chunk_size",
            "labels",
            "label_bandwidth",
            "label_top_k",
            "warmup",
            "warmup_extra",
            "features",
            "constant_fallback",
            "search_folds",
            "search_repeats",
            "fallback_margin_se",
            "waypoint_stream",
        )
    },
}


def psdp_settings(cfg: TrainConfig) -> PSDPSettings:
    """The learner's settings: the ``psdp`` group, ``horizon``, ``seed``, ``reward.metric``, the world."""
    p = cfg.psdp
    w = world_settings(cfg.world)
    with keys("psdp", _PSDP_KEYS):
        return PSDPSettings(
            horizon=cfg.horizon,
            m1=p.m1,
            m2=p.m2,
            chunk_size=p.chunk_size,
            metric=cfg.reward.metric,
            world=w,
            seed=cfg.seed,
            labels=p.labels,
            label_bandwidth=p.label_bandwidth,
            label_top_k=p.label_top_k,
            warmup=p.warmup,
            warmup_extra=p.warmup_extra,
            corridor_width=cfg.reward.corridor_width,
            corridor_penalty=cfg.reward.corridor_penalty,
            features=p.features,
            constant_fallback=p.constant_fallback,
            search_folds=p.search_folds,
            search_repeats=p.search_repeats,
            fallback_margin_se=p.fallback_margin_se,
            waypoint_stream=p.waypoint_stream,
        )


# policy schema -> (classifier, whether it takes the action count, a seed and the device)
CLASSIFIERS: dict[type, tuple[type, bool]] = {
    SVMPolicyConfig: (SVMClassifier, False),
    MLPPolicyConfig: (MLPClassifier, True),
    ValueMLPPolicyConfig: (ValueMLP, True),
    ValueKRRPolicyConfig: (ValueKernelRidge, True),
}


def classifier_factory(cfg: TrainConfig, num_actions: int) -> Callable[[int], Classifier]:
    """``t -> Classifier`` for step ``t`` of the policy group: the classifier of its schema
    (:data:`CLASSIFIERS`) built from the group's fields of the same names as its parameters, seeded per
    step (``(seed, name, t)``), or with ``psdp.bagging = M > 0`` a bagged ensemble of ``M`` of them
    (:class:`~torchslam.policy.bagging.BaggedClassifier`, resamples seeded by ``(seed, "bagging", t)``);
    one instance is built now, as a check."""
    p = cfg.policy
    if type(p) not in CLASSIFIERS:
        names = ", ".join(s.name for s in CLASSIFIERS)
        raise ConfigError(f"policy: unknown policy {getattr(p, 'name', p)!r} ({names})")
    cls, sized = CLASSIFIERS[type(p)]
    params = inspect.signature(cls).parameters
    kwargs = {f.name: getattr(p, f.name) for f in dataclasses.fields(p) if f.name in params}
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in kwargs.items()}

    def single(t: int, **override: float) -> Classifier:
        kw = {**kwargs, **override}
        if not sized:
            return cls(**kw)
        return cls(num_actions, **kw, seed=derive_seed(cfg.seed, p.name, t), device=str(cfg.device))

    bags = cfg.psdp.bagging
    if not (isinstance(bags, int) and bags >= 0):
        raise ConfigError(f"psdp.bagging: must be an integer >= 0 (0 = one classifier), got {bags!r}")

    def make(t: int, **override: float) -> Classifier:
        if bags == 0:
            return single(t, **override)
        seed = derive_seed(cfg.seed, "bagging", t)
        return BaggedClassifier(lambda: single(t, **override), members=bags, seed=seed)

    with keys("policy"):
        make(1)
    return make


def search_grid(cfg: TrainConfig) -> list[dict[str, float]]:
    """The points of ``policy.search`` (:func:`torchslam.psdp.param_grid`), each checked by building its
    classifier: a name the classifier does not take or a value it refuses is one error naming the key."""
    p = cfg.policy
    search = dict(getattr(p, "search", None) or {})
    cls = CLASSIFIERS[type(p)][0]
    params = inspect.signature(cls).parameters
    for k, v in search.items():
        if k not in params or k in ("num_actions", "seed", "device"):
            raise ConfigError(f"policy.search: {p.name} has no parameter {k!r} to search")
        if not all(isinstance(x, (int, float)) and x > 0 for x in v):
            raise ConfigError(f"policy.search.{k}: every value must be a number > 0, got {list(v)}")
    grid = param_grid({k: list(v) for k, v in search.items()})
    make = classifier_factory(cfg, 1)
    for point in grid:
        with keys("policy.search"):
            make(1, **point)  # a value the classifier refuses, e.g. "C: must be > 0", as policy.search.C
    return grid


def check_train(cfg: TrainConfig) -> None:
    """The training values no library object owns."""
    dtype(cfg.dtype)
    device(cfg.device)
    if not (isinstance(cfg.psdp.cv_folds, int) and (cfg.psdp.cv_folds == 0 or cfg.psdp.cv_folds >= 2)):
        raise ConfigError(f"psdp.cv_folds: must be 0 or an integer >= 2, got {cfg.psdp.cv_folds}")
    check_threads(cfg.num_threads)
    if not cfg.log_every_s >= 0:
        raise ConfigError(f"log_every_s: must be >= 0, got {cfg.log_every_s}")
    if not (isinstance(cfg.example_episodes, int) and cfg.example_episodes >= 0):
        raise ConfigError(f"example_episodes: must be an integer >= 0, got {cfg.example_episodes}")


def resume_config(cfg: DictConfig, saved: Mapping[str, Any], given: Sequence[str]) -> DictConfig:
    """The config a resumed run continues with: the saved run's value for every key the command line did
    not set (``given``, :func:`given_keys`), so ``resume=true hydra.run.dir=<run>`` alone continues a run
    trained with any overrides. A key that was given and differs stays as given, and the run directory
    refuses it (:meth:`torchslam.runs.TrainingRun.open`). A preset (``experiment=...``) may set any key,
    so with one on the command line every key counts as given.
    """
    from ..runs import config_differences, flatten, is_given

    if "experiment" in given:
        return cfg
    flat = flatten(dict(saved))
    out = cfg.copy()
    for k in config_differences(dict(saved), OmegaConf.to_container(cfg, resolve=True)):
        if k in flat and not is_given(k, given):
            OmegaConf.update(out, k, flat[k], merge=False)
    return out


def run_config(cfg: DictConfig, run_dir: Path, given: Sequence[str] | None) -> DictConfig:
    """The config a training script runs with: with ``resume=true`` and a saved run in ``run_dir``,
    :func:`resume_config` on the saved run's config (``given``: the keys set on the command line; ``None``:
    the config as it is, every key then compared with the saved run's); else ``cfg``."""
    from ..runs import MANIFEST, read_manifest

    if cfg.resume and given is not None and (Path(run_dir) / "policy" / MANIFEST).is_file():
        return resume_config(cfg, read_manifest(run_dir)[1].get("config", {}), given)
    return cfg


def open_run(
    cfg: DictConfig, run_dir: Path, *, header: dict[str, Any], device: str, given: Sequence[str] | None
) -> TrainingRun:
    """:meth:`torchslam.runs.TrainingRun.open` of a training script's run directory with its resolved
    config, the config's YAML (the run's ``config.yaml``), ``cfg.resume`` and the keys ``given`` on the
    command line; refuses a mismatching run there (``RunError``) before any work starts."""
    return TrainingRun.open(
        run_dir,
        config=OmegaConf.to_container(cfg, resolve=True),
        header=header,
        resume=bool(cfg.resume),
        config_text=OmegaConf.to_yaml(cfg, resolve=True),
        device=device,
        given=given or (),
    )


class Training:
    """Everything ``train/psdp.py`` builds from its config, every value checked (:class:`ConfigError`).

    Attributes:
        settings, sim, pose_cov, actions, make_classifier, dtype, device: the learner's arguments.
    """

    def __init__(self, cfg: TrainConfig) -> None:
        check_train(cfg)
        self.cfg = cfg
        self.dtype, self.device = dtype(cfg.dtype), device(cfg.device)
        self.settings = psdp_settings(cfg)
        self.sim = simulator(noise=cfg.noise, sensor=cfg.sensor, controller=cfg.controller, filter=cfg.filter)
        self.pose_cov = pose_cov(cfg.filter)
        self.actions = actions(cfg.actions, cfg.psdp.num_actions)
        self.make_classifier = classifier_factory(cfg, self.actions.shape[0])
        self.param_grid = search_grid(cfg)

    def learner(
        self, settings: PSDPSettings | None = None, progress: Callable[[int, int, int], None] | None = None
    ) -> PSDP:
        """The :class:`~torchslam.psdp.PSDP` learner of this config (``settings`` replace its own)."""
        return PSDP(
            self.sim.to(self.device),
            self.actions,
            self.settings if settings is None else settings,
            pose_cov=self.pose_cov,
            make_classifier=self.make_classifier,
            progress=progress,
            param_grid=self.param_grid,
            dtype=self.dtype,
            device=self.device,
        )


# gradient training -------------------------------------------------------------------------------------
# gradient.* keys of the run (its warm start, its files), not of the learner
_RUN_KEYS = ("checkpoint_every", "init_from", "init_policy", "distill_states", "distill_steps", "distill_lr")
_DISTILL_KEYS = {"distill_states": "states", "distill_steps": "steps", "distill_lr": "lr"}
_GRADIENT_KEYS = {
    "horizon": "horizon",
    "seed": "seed",
    "metric": "reward.metric",
    **{f"corridor_{k}": f"reward.corridor_{k}" for k in ("width", "penalty", "softness")},
}


def action_box(cfg: ActionConfig) -> ActionRanges:
    """The action box (ranges of the spline parameters) of the actions group."""
    with keys("actions"):
        return ActionRanges(tuple(cfg.start_scale), tuple(cfg.arrival_angle), tuple(cfg.end_scale))


def gradient_settings(cfg: GradientRunConfig) -> GradientSettings:
    """The gradient learner's settings: the ``gradient`` group, ``horizon``, ``seed``, ``reward``, the world."""
    g, r = cfg.gradient, cfg.reward
    w = world_settings(cfg.world)
    names = {**_GRADIENT_KEYS, **{f.name: f"gradient.{f.name}" for f in dataclasses.fields(g)}}
    with keys("gradient", names):
        return GradientSettings(
            horizon=cfg.horizon,
            **{f.name: getattr(g, f.name) for f in dataclasses.fields(g) if f.name not in _RUN_KEYS},
            metric=r.metric,
            corridor_width=r.corridor_width,
            corridor_penalty=r.corridor_penalty,
            corridor_softness=r.corridor_softness,
            world=w,
            seed=cfg.seed,
        )


class GradientTraining:
    """Everything ``train/gradient.py`` builds from its config, every value checked (:class:`ConfigError`).

    Attributes:
        settings, sim, pose_cov, box, dtype, device: the learner's arguments.
    """

    def __init__(self, cfg: GradientRunConfig) -> None:
        dtype(cfg.dtype)
        device(cfg.device)
        check_threads(cfg.num_threads)
        if not cfg.log_every_s >= 0:
            raise ConfigError(f"log_every_s: must be >= 0, got {cfg.log_every_s}")
        if not (isinstance(cfg.example_episodes, int) and cfg.example_episodes >= 0):
            raise ConfigError(f"example_episodes: must be an integer >= 0, got {cfg.example_episodes}")
        if not cfg.gradient.checkpoint_every >= 1:
            raise ConfigError(f"gradient.checkpoint_every: must be >= 1, got {cfg.gradient.checkpoint_every}")
        self.cfg = cfg
        self.dtype, self.device = dtype(cfg.dtype), device(cfg.device)
        g = cfg.gradient
        g.hidden = tuple(g.hidden)
        g.train_legs = None if g.train_legs is None else tuple(g.train_legs)
        self.settings = gradient_settings(cfg)
        frozen = sorted(set(range(1, cfg.horizon + 1)) - set(self.settings.trained_legs))
        if frozen and g.init_from is None and g.init_policy is None:
            raise ConfigError(
                f"gradient.train_legs: legs {frozen} are not trained and would stay at the box centre; "
                "start them from a trained run with gradient.init_from=<run> (or gradient.init_policy=<PSDP run>)"
            )
        if g.paired_weight and g.init_policy is None:
            raise ConfigError(
                f"gradient.paired_weight: the paired term compares against gradient.init_policy's policy "
                f"(none is set), got {g.paired_weight}"
            )
        if g.fallback_bearing is not None and g.init_policy is None:
            raise ConfigError(
                f"gradient.fallback_bearing: the fallback plays gradient.init_policy's actions (none is set), "
                f"got {g.fallback_bearing}"
            )
        if g.keep_best_win is not None and g.init_policy is None:
            raise ConfigError(
                f"gradient.keep_best_win: compares the validated iterates with gradient.init_policy's policy "
                f"(none is set), got {g.keep_best_win}"
            )
        if g.residual and g.init_policy is None:
            raise ConfigError(
                "gradient.residual: the actors add offsets to gradient.init_policy's actions (none is set), got true"
            )
        if g.init_policy is not None and g.init_from is not None:
            raise ConfigError(
                f"gradient.init_policy: cannot be combined with gradient.init_from ({g.init_from}; one warm "
                f"start per run), got {g.init_policy}"
            )
        with keys("gradient"):
            self.distill = DistillSettings(**{v: getattr(g, k) for k, v in _DISTILL_KEYS.items()})
        if g.init_policy is None or g.residual:
            for k, v in _DISTILL_KEYS.items():
                if getattr(self.distill, v) != getattr(DistillSettings(), v):
                    why = "with gradient.residual the actors start fresh" if g.residual else "none is set"
                    raise ConfigError(
                        f"gradient.{k}: applies to gradient.init_policy's distillation only ({why}), got {getattr(g, k)!r}"
                    )
        self.sim = simulator(noise=cfg.noise, sensor=cfg.sensor, controller=cfg.controller, filter=cfg.filter)
        self.pose_cov = pose_cov(cfg.filter)
        self.box = action_box(cfg.actions)
        self._sources: dict[str, Checkpoint] = {}  # the warm-start runs checked so far, by config key
        self._device_policies: dict[Any, Policy] = {}  # their policies re-opened on a CUDA device, by path

    @property
    def warm_start_key(self) -> str | None:
        """The manifest key of this run's warm start: ``"init_from"``, ``"init_policy"`` or ``None``."""
        g = self.cfg.gradient
        return (
            "init_policy" if g.init_policy is not None else "init_from" if g.init_from is not None else None
        )

    def _source(self, key: str, spec: str, what: str) -> Checkpoint:
        """The run ``spec`` of config key ``key``, checked to be of this run's world (every simulator group);
        opened and checked once (``initial_actors`` checks the source before the run opens, then fits)."""
        if key in self._sources:
            return self._sources[key]
        ck = checkpoint(key, spec, torch.float64, torch.device("cpu"))
        if ck is None:
            raise ConfigError(f"{key}: must be {what}, got {spec}")
        groups = ("world", "noise", "sensor", "controller", "actions", "filter")
        mine = json.loads(json.dumps({g: dataclasses.asdict(getattr(self.cfg, g)) for g in groups}))
        theirs = {g: (ck.config or {}).get(g, {}) for g in groups}
        diff = config_differences(theirs, mine, ignore=())
        if diff:
            k = diff[0]
            raise ConfigError(
                f"{key}: {spec} was trained in another world ({k}: {flatten(theirs).get(k)} there, "
                f"{flatten(mine).get(k)} here)"
            )
        self._sources[key] = ck
        return ck

    def initial_actors(
        self, learner: GradientLearner, *, fit: bool = True
    ) -> tuple[list | None, dict[str, Any] | None]:
        """The warm start: ``(actors, record)`` for the manifest (under :attr:`warm_start_key`), or
        ``(None, None)`` without one.

        * ``gradient.init_from``: a gradient run of the same world (every simulator group equal) and action
          box; its actors start this run's (:meth:`GradientLearner.make_actors`).
        * ``gradient.init_policy``: a finished run of a policy over an action set (PSDP's) of the same world
          and horizon; fresh actors fitted to its decisions (:func:`torchslam.gradient.distill_policy`).
          With ``fit=False`` only the source is checked and ``(None, None)`` returned: a resumed run
          continues from its trainer state, and a refused one must fail before any work.

        ``record``: the source run's path, simulated legs and wall time (with ``init_policy`` also the
        fit, ``distill``).
        """
        g = self.cfg.gradient
        if g.init_policy is not None:
            return self._distilled(learner, fit)
        spec = g.init_from
        if spec is None:
            return None, None
        key = "gradient.init_from"
        ck = self._source(key, spec, "a gradient run directory")
        try:
            actors = learner.make_actors(list(ck.policy.classifiers))
        except ValueError as e:
            raise ConfigError(f"{key}: {spec}: {e}") from None
        legs, wall = ck.manifest.get("simulated_legs"), ck.manifest.get("wall_seconds")
        return actors, {
            "path": str(spec),
            "simulated_legs": None if legs is None else int(legs),
            "wall_seconds": wall,
        }

    def _distilled(self, learner: GradientLearner, fit: bool) -> tuple[list | None, dict[str, Any] | None]:
        """``gradient.init_policy`` (:meth:`initial_actors`)."""
        from ..runs import run_legs

        spec = self.cfg.gradient.init_policy
        ck = self._policy_source()
        if not fit:
            return None, None
        if self.settings.residual:  # fresh actors play the reference exactly: nothing to fit
            actors, fitted = learner.make_actors(), None
        else:
            actors, fitted = distill_policy(learner, self._on_device(ck), self.distill)
        return actors, {
            "path": str(spec),
            "simulated_legs": run_legs(ck.manifest),
            "wall_seconds": ck.manifest.get("wall_seconds"),
            "distill": fitted,
        }

    def learner(self) -> GradientLearner:
        """The learner; with ``gradient.paired_weight > 0``, ``gradient.fallback_bearing`` or
        ``gradient.residual`` its reference is ``gradient.init_policy``'s policy (checked as the warm
        start's source)."""
        return GradientLearner(
            self.sim.to(self.device),
            self.settings,
            pose_cov=self.pose_cov,
            box=self.box,
            dtype=self.dtype,
            device=self.device,
            reference=self._reference() if self.settings.needs_reference else None,
        )

    def _policy_source(self) -> Checkpoint:
        """``gradient.init_policy``'s run, checked: this world, this horizon, steps over an action set."""
        key, spec = "gradient.init_policy", self.cfg.gradient.init_policy
        ck = self._source(key, spec, "a PSDP run directory")
        pol = ck.policy
        if any(getattr(c, "continuous", False) for c in pol.classifiers):
            raise ConfigError(
                f"{key}: {spec} is a gradient run (continuous steps); start from it with gradient.init_from"
            )
        if pol.horizon != self.cfg.horizon:
            raise ConfigError(
                f"{key}: {spec} has horizon {pol.horizon}, this run {self.cfg.horizon} (distil a run of the same horizon)"
            )
        return ck

    def _on_device(self, ck: Checkpoint) -> Policy:
        """``ck``'s policy on this run's device (re-opened there once: the warm start and the paired
        term's reference share it)."""
        if self.device.type == "cpu":
            return ck.policy
        if ck.path not in self._device_policies:
            self._device_policies[ck.path] = Checkpoint.open(ck.path, device=str(self.device)).policy
        return self._device_policies[ck.path]

    def _reference(self) -> Policy:
        """``gradient.init_policy``'s policy on this run's device (the paired term's reference)."""
        return self._on_device(self._policy_source())


# evaluation --------------------------------------------------------------------------------------------
def trial_settings(cfg: EvalRunConfig, world: WorldSettings, window: int) -> TrialSettings:
    """The test trials of the ``eval`` group in ``world``, with a look-ahead of ``window`` waypoints."""
    with keys("eval"):
        return TrialSettings(trials=cfg.eval.trials, waypoints=cfg.eval.waypoints, window=window, world=world)


def checkpoint(key: str, spec: str, dtype: torch.dtype, device: torch.device) -> Checkpoint | None:
    """The checkpoint named by config key ``key`` (a run directory, relative to the launch directory), or
    ``None`` for ``hand``: the hand controller."""
    if spec == HAND:
        return None
    path = Path(to_absolute_path(spec))
    if not path.is_dir():
        raise ConfigError(f"{key}: not a directory (a PSDP run directory or 'hand'), got {spec}")
    try:
        return Checkpoint.open(path, device=str(device), dtype=dtype)
    except PolicyFileError as e:
        raise ConfigError(f"{key}: {e}") from None


class Evaluation:
    """Everything ``train/evaluate.py`` builds from its config, every value checked (:class:`ConfigError`).

    Attributes:
        cfg: the top level (:class:`EvalRunConfig`; its simulator groups are in ``sim_cfg``).
        checkpoints: ``{"rl": Checkpoint | None, "baseline": Checkpoint | None}`` (``None``: hand).
        sim_cfg: the effective simulator config (:func:`~torchslam.config.evaluate.effective_sim_config`):
            the training config of the checkpoint (or of the baseline), overridden by the keys set.
        sim, world, pose_cov, sides, trials, dtype, device: the evaluation's arguments; ``sides`` maps
            ``rl`` (, ``baseline``), ``hand`` to a policy or ``None`` (the hand controller).
    """

    def __init__(self, cfg: DictConfig) -> None:
        ev, overrides = split(cfg)
        check_eval(ev)
        self.cfg, self.dtype, self.device = ev, dtype(ev.dtype), device(ev.device)
        self.checkpoints = {
            "rl": checkpoint("checkpoint", ev.checkpoint, self.dtype, self.device),
            "baseline": checkpoint("baseline", ev.baseline, self.dtype, self.device),
        }
        if ev.eval.require_baseline and self.checkpoints["baseline"] is None:
            raise ConfigError(
                f"baseline: this preset compares two checkpoints (eval.require_baseline=true), got {ev.baseline}"
            )
        for key, c in zip(("checkpoint", "baseline"), self.checkpoints.values()):
            if c is not None and c.training_seed == ev.seed and not ev.eval.allow_train_seed:
                raise ConfigError(
                    f"seed: {ev.seed} equals the training seed of {key} {c.path}; choose another eval seed "
                    "(or eval.allow_train_seed=true)"
                )
        owner = self.checkpoints["rl"] or self.checkpoints["baseline"]
        self.sim_cfg = effective_sim_config(None if owner is None else owner.config, overrides)
        self.sim = simulator(**{g: self.sim_cfg[g] for g in ("noise", "sensor", "controller", "filter")})
        self.world = world_settings(self.sim_cfg["world"])
        self.pose_cov = pose_cov(self.sim_cfg["filter"])
        self.sides = {k: None if c is None else c.policy for k, c in self.checkpoints.items()}
        if self.checkpoints["baseline"] is None:
            del self.sides["baseline"]
        self.sides["hand"] = None
        horizons = [p.horizon for p in self.sides.values() if p is not None]
        self.trials = trial_settings(ev, self.world, window=max([1, *horizons]))
        training = (owner.config or {}) if owner is not None else {}
        self.corridor_width = ev.eval.corridor_width
        if self.corridor_width is None:
            self.corridor_width = (training.get("reward") or {}).get("corridor_width")
        if self.corridor_width is not None and not self.corridor_width > 0:
            raise ConfigError(f"eval.corridor_width: must be > 0 (or null), got {self.corridor_width}")
        r = ev.refine
        if not (isinstance(r.steps, int) and r.steps >= 0):
            raise ConfigError(f"refine.steps: must be an integer >= 0, got {r.steps}")
        if r.steps > 0:
            if self.sides["rl"] is None:
                raise ConfigError(
                    f"refine.steps: refines a learned policy's actions, got checkpoint={ev.checkpoint}"
                )
            names = {f.name for f in dataclasses.fields(ActionConfig)}
            trained = {k: v for k, v in (training.get("actions") or {}).items() if k in names}
            box = action_box(ActionConfig(**trained))
            reward = training.get("reward") or {}
            with keys("refine"):
                settings = DecisionSettings(
                    steps=r.steps,
                    lr=r.lr,
                    draws=r.draws,
                    method=r.method,
                    backtrack=r.backtrack,
                    metric=reward.get("metric", "trace"),
                    world_size=self.world.size,
                    corridor_width=self.corridor_width,
                    corridor_penalty=reward.get("corridor_penalty", 100.0),
                    corridor_softness=reward.get("corridor_softness", 0.02),
                    seed=derive_seed(ev.seed, "refine"),
                )
            self.sides["rl"] = RefinedPolicy(self.sides["rl"], self.sim, settings, box)


def check_eval(cfg: EvalRunConfig) -> None:
    """The evaluation values no library object owns (the trials are checked by :func:`trial_settings`)."""
    dtype(cfg.dtype)
    device(cfg.device)
    check_threads(cfg.num_threads)
    ev, plot = cfg.eval, cfg.plot
    if ev.iterate not in ("receding", "restart"):
        raise ConfigError(f"eval.iterate: must be 'receding' or 'restart', got {ev.iterate}")
    # eval.trials itself is checked by TrialSettings (trial_settings)
    if isinstance(ev.trials, int) and ev.trials >= 1 and not 0 <= plot.example_trial < ev.trials:
        raise ConfigError(
            f"plot.example_trial: must be in [0, eval.trials = {ev.trials}), got {plot.example_trial}"
        )
    if plot.ellipse_every < 0:
        raise ConfigError(f"plot.ellipse_every: must be >= 0, got {plot.ellipse_every}")
