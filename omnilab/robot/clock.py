"""The clock the driver and the emulated controller share: wall time, optionally sped up.

On the robot everything runs on the wall clock (``rate = 1``). A closed-loop test through the
emulator may run its whole world faster than real time (``rate = 4``: four run-seconds per wall
second) so that a 20 s avoidance run takes 5 s; driver, emulator and loop then all read and
sleep on the same :class:`Clock`, so every period and timeout keeps its meaning in run time.
"""

from __future__ import annotations

import math
import time


class Clock:
    """Monotonic run time in s: ``rate`` run-seconds per wall-second (1 = real time)."""

    def __init__(self, rate: float = 1.0) -> None:
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"clock rate must be a positive number, got {rate!r}")
        self.rate = float(rate)
        self._t0 = time.monotonic()

    def now(self) -> float:
        """s of run time since the clock was made (wall time x rate)."""
        return (time.monotonic() - self._t0) * self.rate

    def to_monotonic(self, t: float) -> float:
        """``time.monotonic()`` at run time ``t`` (comparable across processes on one machine)."""
        return self._t0 + t / self.rate

    def to_wall(self, duration: float) -> float:
        """Wall seconds that ``duration`` run-seconds take."""
        return max(duration, 0.0) / self.rate

    def sleep(self, duration: float) -> None:
        """Sleep ``duration`` s of run time."""
        if duration > 0:
            time.sleep(duration / self.rate)

    def sleep_until(self, t: float) -> None:
        """Sleep until run time ``t`` (returns at once when it has passed)."""
        self.sleep(t - self.now())
