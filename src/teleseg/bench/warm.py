"""Imported by the forkserver of the recognition benchmark's workers (``preload`` of
:mod:`teleseg.pool`): what a calibration's worker needs (:mod:`teleseg.warm`), the
benchmark's methods, and the synthesis' compiled kernels (its workers synthesize; 0.4 s of
CPU that ``teleseg train``'s workers do without)."""

from __future__ import annotations

from .. import warm  # noqa: F401
from ..synthesis import _fast as synthesis_kernels
from .recbench import methods, tempo  # noqa: F401

synthesis_kernels.warm()
