"""Per-step policy classifiers (SVM, MLP), value regressors acting by their argmax, the non-stationary
policy, and safe policy files."""

from .base import Classifier, ConstantClassifier
from .mlp import MLPClassifier
from .policy import Policy
from .svm import SVMClassifier
from .value import ValueKernelRidge, ValueMLP

__all__ = [
    "Classifier",
    "ConstantClassifier",
    "MLPClassifier",
    "Policy",
    "SVMClassifier",
    "ValueKernelRidge",
    "ValueMLP",
]
