"""Per-step policy classifiers (SVM, MLP), value regressors acting by their argmax, continuous MLP
actors trained through the simulator, trained networks' deterministic actions (reinforcement learning), the non-stationary policy, and safe policy files."""

from .actor import SplineActor
from .base import Classifier, ConstantClassifier
from .mlp import MLPClassifier
from .network import NetworkStep
from .policy import Policy
from .svm import SVMClassifier
from .value import ValueKernelRidge, ValueMLP

__all__ = [
    "Classifier",
    "ConstantClassifier",
    "MLPClassifier",
    "NetworkStep",
    "Policy",
    "SVMClassifier",
    "SplineActor",
    "ValueKernelRidge",
    "ValueMLP",
]
