"""Per-step policy classifiers (SVM, MLP), value regressors acting by their argmax, continuous MLP
actors trained through the simulator, trained networks' deterministic actions (reinforcement learning), the non-stationary policy, bagged ensembles of any of them, an actor that falls back to a reference behind the robot, and safe policy files."""

from .actor import SplineActor
from .bagging import BaggedClassifier
from .base import Classifier, ConstantClassifier
from .gated import GatedStep
from .mlp import MLPClassifier
from .network import NetworkStep
from .policy import Policy
from .svm import SVMClassifier
from .value import ValueKernelRidge, ValueMLP

__all__ = [
    "BaggedClassifier",
    "Classifier",
    "ConstantClassifier",
    "GatedStep",
    "MLPClassifier",
    "NetworkStep",
    "Policy",
    "SVMClassifier",
    "SplineActor",
    "ValueKernelRidge",
    "ValueMLP",
]
