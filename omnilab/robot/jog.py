"""Jogging the base by hand with a dead-man: a command lives only as long as it is renewed.

:class:`DeadMan` keeps sending the jog command to the driver while it is fresh; every
:meth:`DeadMan.renew` (a slider moved, the "hold" button pressed again) keeps it alive for
``hold`` s more. When nobody renews it, the dead-man sends a stop at once; if even the dead-man's
thread stalls, the driver's host watchdog stops the base ``command_timeout`` later, and the
controller's firmware watchdog after that. The notebook's jog sliders sit on top of this.
"""

from __future__ import annotations

import math
import threading

from omnilab.robot.base import BaseDriver


class DeadMan:
    """Send ``(vx, vy, omega)`` to ``driver`` every ``period`` s until ``hold`` s after the last renew."""

    def __init__(self, driver: BaseDriver, hold: float = 1.0, period: float = 0.05) -> None:
        if not (math.isfinite(hold) and hold > 0 and math.isfinite(period) and period > 0):
            raise ValueError(f"hold and period must be positive seconds, got {hold}, {period}")
        self.driver, self.hold, self.period = driver, hold, period
        self._lock = threading.Lock()
        self._cmd = (0.0, 0.0, 0.0)
        self._until = -math.inf
        self._stop = threading.Event()
        self.expired_at: float | None = None  # driver clock time of the last expiry
        self._thread = threading.Thread(target=self._run, name="omnilab-deadman", daemon=True)
        self._thread.start()

    def renew(self, vx: float | None = None, vy: float | None = None, omega: float | None = None) -> bool:
        """Keep driving for ``hold`` s more, with new values where given. False when the driver
        refuses the command (NaN, beyond the limits: it is then told to stop)."""
        with self._lock:
            old = self._cmd
            self._cmd = (old[0] if vx is None else float(vx), old[1] if vy is None else float(vy),
                         old[2] if omega is None else float(omega))
            self._until = self.driver.clock.now() + self.hold
            cmd = self._cmd
        ok = self.driver.command(*cmd)
        if not ok:  # refused (and recorded once as a fault): do not keep sending it
            with self._lock:
                self._until, self._cmd = -math.inf, (0.0, 0.0, 0.0)
        return ok

    def release(self) -> None:
        """Let go: stop now."""
        with self._lock:
            self._until = -math.inf
        self.driver.stop()

    @property
    def active(self) -> bool:
        return self.driver.clock.now() < self._until

    @property
    def command(self) -> tuple[float, float, float]:
        return self._cmd

    def _run(self) -> None:
        was_active = False
        while not self._stop.is_set():
            now = self.driver.clock.now()
            with self._lock:
                active, cmd = now < self._until, self._cmd
            if self.driver.closed:
                return
            if active:
                self.driver.command(*cmd)
            elif was_active:
                self.driver.stop()
                self.expired_at = now
            was_active = active
            self._stop.wait(self.driver.clock.to_wall(self.period))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        if not self.driver.closed:
            self.driver.stop()
