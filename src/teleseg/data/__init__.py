"""Data: containers, loaders, the embedded generator and features (eq. 1)."""

from .dataset import DataError, Dataset, Demos
from .features import feature_names, features

__all__ = ["DataError", "Dataset", "Demos", "feature_names", "features"]
