"""A small text progress bar for long CLI steps (no dependency)."""

from __future__ import annotations

import sys
import time


class Progress:
    """``Progress()(stage, done, total)`` redraws one line on a terminal, prints stage ends
    otherwise (CI logs stay short)."""

    def __init__(self, stream=None, width: int = 30):
        self.stream = stream or sys.stderr
        self.width = width
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.stage = None
        self.t0 = time.perf_counter()

    def __call__(self, stage: str, done: int, total: int) -> None:
        if stage != self.stage:
            if self.stage is not None:
                self._end()
            self.stage, self.t0 = stage, time.perf_counter()
        self.done, self.total = done, total
        if self.tty:
            n = int(self.width * min(done, total) / max(total, 1))
            self.stream.write(f"\r  {stage:<10} [{'#' * n}{'.' * (self.width - n)}] "
                              f"{done}/{total}")
            self.stream.flush()

    def _end(self) -> None:
        dt = time.perf_counter() - self.t0
        if self.tty:
            self.stream.write("\n")
        else:
            self.stream.write(f"  {self.stage:<10} {self.done}/{self.total} in {dt:.2f} s\n")
        self.stream.flush()

    def close(self) -> None:
        if self.stage is not None:
            self._end()
            self.stage = None
