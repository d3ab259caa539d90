"""Policy Search by Dynamic Programming (Bagnell et al. 2003) as used by Kollar & Roy (Fig. 2).

======================  ===================================================================================
:mod:`.algorithm`       :class:`PSDP`: the learner (the procedure is in its docstring), its settings and
                        the data of a step
:mod:`.selection`       a step's classifier: fitting, cross-validation, the parameter search by
                        cross-validated policy value and the constant-action fallback
:mod:`.progress`        what a run reports: each step's statistics and summary, the elapsed time and ETA
======================  ===================================================================================
"""

from .algorithm import (
    FEATURE_MODES,
    PSDP,
    WARMUP_MODES,
    WAYPOINT_STREAMS,
    Draws,
    PSDPSettings,
    Rollout,
    StepData,
)
from .progress import Progress, step_statistics
from .selection import (
    bound_factory,
    constant_cv_value,
    cross_validate,
    fit_classifier,
    param_grid,
    select_step,
)

__all__ = [
    "FEATURE_MODES",
    "PSDP",
    "WARMUP_MODES",
    "WAYPOINT_STREAMS",
    "Draws",
    "PSDPSettings",
    "Progress",
    "Rollout",
    "StepData",
    "bound_factory",
    "constant_cv_value",
    "cross_validate",
    "fit_classifier",
    "param_grid",
    "select_step",
    "step_statistics",
]
