"""The Remote's recognition: an online filter over all letters at once, and commit rules."""

from .commit import CommitRule, calibrated_rule
from .online import LetterFilter, RecognitionStep, SensorNoise, recognize_batch
from .tempo import TempoTracker

__all__ = ["CommitRule", "LetterFilter", "RecognitionStep", "SensorNoise", "calibrated_rule",
           "TempoTracker", "recognize_batch"]
