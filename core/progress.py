"""Progress reporting. A progress callback is `f(stage: str, fraction: float) -> None`,
fraction in [0, 1] within the stage. It may raise core.errors.Cancelled to stop the work."""
from __future__ import annotations

import sys
import time
from typing import Callable, Optional

ProgressFn = Optional[Callable[[str, float], None]]

# the dense map's own stages, as the core reports them (core.correspondence, core.guided_base,
# core.two_shape); the batch starts its map-free work beside them (shapecoll_addon/batch.py)
INTERMAP = "inter-map"
POINTMAP = "point-to-point map"
MAP_STAGES = (INTERMAP, POINTMAP)


def report(progress: ProgressFn, stage: str, fraction: float) -> None:
    """Call the callback if there is one (the core calls this at every step)."""
    if progress is not None:
        progress(stage, min(max(float(fraction), 0.0), 1.0))


class StderrProgress:
    """A one-line progress display on stderr for the command line."""

    def __init__(self, stream=None, min_interval: float = 0.2):
        self.stream = stream or sys.stderr
        self.min_interval = min_interval
        self._last = 0.0
        self._stage = None
        self._t0 = time.perf_counter()

    def __call__(self, stage: str, fraction: float) -> None:
        now = time.perf_counter()
        if stage != self._stage:
            if self._stage is not None:
                self.stream.write("\n")
            self._stage = stage
            self._t0 = now
        elif fraction < 1.0 and now - self._last < self.min_interval:
            return
        self._last = now
        bar = "#" * int(fraction * 20)
        self.stream.write(f"\r[{bar:<20}] {fraction * 100:5.1f}% {stage} ({now - self._t0:.1f} s)")
        self.stream.flush()

    def close(self) -> None:
        if self._stage is not None:
            self.stream.write("\n")
            self.stream.flush()
