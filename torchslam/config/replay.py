"""Schema of ``train/replay.py``: dataclasses registered in Hydra's ConfigStore.

The YAML files extend these schemas (``conf/replay.yaml`` -> :class:`ReplayConfig`,
``conf/dataset/mrclam.yaml`` -> :class:`MrclamDatasetConfig`, ``conf/dataset/npz.yaml`` ->
:class:`NpzDatasetConfig`), so a mistyped key fails with Hydra's own error. Call :func:`register` once
before composing (the train script does).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING

__all__ = [
    "DatasetConfig",
    "HeadingBiasConfig",
    "LogRef",
    "RecoveryConfig",
    "MotionNoiseConfig",
    "MrclamDatasetConfig",
    "NpzDatasetConfig",
    "ReplayConfig",
    "ReplayLoloConfig",
    "SensorNoiseConfig",
    "SmootherConfig",
    "register",
]


@dataclass
class MotionNoiseConfig:
    """:class:`torchslam.motion.MotionModel` noise: std = sigma * |command| + floor, per control step."""

    sigma_trans: float = 0.05  # [m/m]
    sigma_theta: float = 0.3  # [rad/rad]
    floor_trans: float = 0.0  # [m] per step
    floor_theta: float = 0.0  # [rad] per step


@dataclass
class SensorNoiseConfig:
    """:class:`torchslam.sensor.RangeBearingSensor` noise std."""

    sigma_range: float = 0.1  # [m]
    sigma_bearing: float = 0.035  # [rad]


@dataclass
class HeadingBiasConfig:
    """``heading_bias``: a heading-rate bias state of the filter (:class:`torchslam.replay.HeadingBias`)."""

    initial_std: float | None = None  # [rad/s] prior std of the bias; null: no bias state (the default)
    walk: float = 0.0  # [rad/s per sqrt(s)] random-walk std of the bias
    turn_scale_std: float | None = (
        None  # prior std of a second state, the logged turn's relative error; null: off
    )
    turn_scale_walk: float = 0.0  # [1/sqrt(s)] its random-walk std


@dataclass
class RecoveryConfig:
    """``recovery``: the replay's lost-lock rule (:class:`torchslam.replay.Recovery`); needs the gate."""

    gated_run: int | None = None  # gated readings in a row (none fused) that declare lost lock; null: off
    position_std: float = 0.5  # [m] added to the pose's x and y std per trigger
    heading_std: float = 0.2  # [rad] added to the heading std per trigger


@dataclass
class DatasetConfig:
    """A log to replay and the noise model that suits the robot that recorded it (with the filter's two
    options, chosen with the noise values for MRCLAM by leave-one-log-out: docs/replay.md)."""

    name: str = MISSING
    path: str = MISSING  # relative paths are resolved against the directory the script was started in
    motion: MotionNoiseConfig = field(default_factory=MotionNoiseConfig)
    sensor: SensorNoiseConfig = field(default_factory=SensorNoiseConfig)
    heading_bias: HeadingBiasConfig = field(default_factory=HeadingBiasConfig)
    init_noise_scale: float = 1.0  # factor on the reading noise std when a reading initialises a landmark
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)
    error: str = "additive"  # the filter's error: "additive" (standard EKF) or "invariant" (torchslam.ekf)
    retraction: str = (
        "additive"  # error=invariant: "additive" or "exponential" mean correction (torchslam.ekf)
    )
    # Gauss-Newton steps per fused reading: 1 the EKF, more the iterated EKF (torchslam.ekf.filter)
    update_iterations: int = 1


@dataclass
class MrclamDatasetConfig(DatasetConfig):
    """UTIAS MRCLAM dataset directory (see :func:`torchslam.datasets.load_mrclam`)."""

    name: str = "mrclam"
    robot: str = "Robot1"
    max_period: float = 0.1  # [s] longest control period
    odometry_delay: float = 0.0  # [s] the robot executes a logged velocity this much later
    odometry_scale: list[float] = field(default_factory=lambda: [1.0, 1.0])  # on the logged (v, omega)
    odometry_turn_slowdown: float = 0.0  # [m/rad] forward speed lost per rad/s of logged turn rate
    odometry_drift: float = 0.0  # [rad/m] heading change per metre driven that the log does not show
    # the camera's range distortion: each range / (1 + a + b min(|bearing|, max_bearing)^2)
    range_offset: float = 0.0  # a
    range_bearing_sq: float = 0.0  # b [1/rad^2]
    range_max_bearing: float = 0.6  # [rad] bearings beyond it corrected as at it
    initial_pose_std: list[float] = field(default_factory=lambda: [0.01, 0.01, 0.01])  # [m, m, rad]
    unknown_barcode: str = "error"  # "error" refuses, "skip" skips readings of barcodes not in Barcodes.dat
    clip_to_groundtruth: bool = True


@dataclass
class NpzDatasetConfig(DatasetConfig):
    """Generic ``.npz`` log (see :mod:`torchslam.datasets.npzlog`)."""

    name: str = "npz"


@dataclass
class SmootherConfig:
    """``estimator=gtsam``: the batch smoother of :mod:`torchslam.replay.smoother` (GTSAM, optional extra)."""

    optimizer: str = "lm"  # "lm" (Levenberg-Marquardt) or "isam2"
    lateral_std: float = 0.001  # [m] per step: sideways slip, which the odometry model has none of
    max_iterations: int = 100  # Levenberg-Marquardt iterations at most
    marginals: bool = True  # pose covariances (pose NEES); a few seconds on a 6000-pose log
    readings: str = "kept"  # "kept" (those the filter did not gate: the same data) or "all"
    heading_bias: bool = (
        True  # the filter's heading-rate bias state in the graph too (when it has one; LM only)
    )


@dataclass
class ReplayConfig:
    """Top level of ``conf/replay.yaml``."""

    dataset: DatasetConfig = MISSING
    estimator: str = "ekf"  # "ekf" (the filter) or "gtsam" (the batch smoother, an accuracy reference)
    smoother: SmootherConfig = field(default_factory=SmootherConfig)
    gate_prob: float | None = None  # chi-square innovation gate probability, e.g. 0.999; null disables
    dtype: str = "float64"  # "float64" or "float32"
    num_threads: int = 1  # torch intra-op threads (B = 1: more threads only add overhead)
    plot: bool = True  # write replay.png


@dataclass
class LogRef:
    """One MRCLAM log of the leave-one-log-out search: a dataset directory and a robot."""

    path: str = MISSING
    robot: str = "Robot1"


@dataclass
class ReplayLoloConfig:
    """Top level of ``conf/replay_lolo.yaml`` (``train/replay_lolo.py``, protocol in docs/replay.md)."""

    logs: list[LogRef] = field(default_factory=list)
    stage1: int = 512  # random candidates scored on every log
    neighbours: int = 64  # stage-2 perturbations around each fold's stage-1 winner
    seed: int = 0
    chunk: int = 128  # filters per batched replay
    workers: int = 2  # processes sharing the batched replays
    check: int = 32  # perturbations (x/÷ 1.2) of the chosen defaults scored on every log
    initial_pose_std: list[float] = field(default_factory=lambda: [0.01, 0.01, 0.01])  # [m, m, rad]
    unknown_barcode: str = "skip"
    num_threads: int = 1
    error: str = "additive"  # the filter's error for every candidate: additive or invariant
    retraction: str = (
        "additive"  # error=invariant: every candidate's mean correction, additive or exponential
    )
    # each fold's range distortion fitted on its training logs too (false: the logged ranges)
    fit_range: bool = False
    # earlier runs' results.json: choose among them, no replays
    merge: list[str] = field(default_factory=list)
    rule: str = "worst"  # the selection rule of torchslam.replay.tuning.rank_keys: worst or targets
    # earlier run directories whose stage 1 (candidates and stored scores) is this run's
    reuse: list[str] = field(default_factory=list)
    # "search": the noise search of docs/replay.md; "nested": structure and values chosen inside each fold
    # (torchslam.replay.nested, docs/research/2026-12-21-nested-lolo.md); "nested_inner": the same with each
    # fold's objective by an inner leave-one-log-out (docs/research/2026-12-25-nested-lolo-inner.md)
    protocol: str = "search"
    # protocol=nested_inner: among the candidates tied within noise, "simpler" (the registration's rule) or
    # "recovery" (the lost-lock rule on first: docs/research/2026-12-25-replay-safety-rule.md)
    tie_break: str = "simpler"
    # protocol=nested_inner: the candidates' loading groups, "inner" (torchslam.replay.nested.INNER_GROUPS) or
    # "inner_additive" (with the additive error under the fitted execution levels too)
    groups: str = "inner"


def register() -> None:
    """Store the schemas in Hydra's ConfigStore (idempotent)."""
    cs = ConfigStore.instance()
    cs.store(name="replay_schema", node=ReplayConfig)
    cs.store(name="replay_lolo_schema", node=ReplayLoloConfig)
    cs.store(group="schema/dataset", name="mrclam", node=MrclamDatasetConfig)
    cs.store(group="schema/dataset", name="npz", node=NpzDatasetConfig)
