"""The Remote's recognition: an online filter over all letters at once, and commit rules."""

from .commit import CommitRule
from .online import LetterFilter, RecognitionStep, SensorNoise, recognize_batch

__all__ = ["CommitRule", "LetterFilter", "RecognitionStep", "SensorNoise", "recognize_batch"]
