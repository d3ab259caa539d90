"""Per-step policy classifiers (SVM, MLP), the non-stationary policy, and safe policy files."""

from .base import Classifier, ConstantClassifier
from .mlp import MLPClassifier
from .policy import Policy
from .svm import SVMClassifier

__all__ = ["Classifier", "ConstantClassifier", "MLPClassifier", "Policy", "SVMClassifier"]
