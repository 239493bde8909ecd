"""The dead-man of the jog panel, measured at the emulator."""

import time

from omnilab.robot.base import BaseDriver
from omnilab.robot.clock import Clock
from omnilab.robot.emulator import Emulator
from omnilab.robot.jog import DeadMan


def test_jog_command_expires_unless_renewed() -> None:
    clock = Clock()
    with Emulator(clock=clock) as em, BaseDriver(em.port, clock=clock, handle_signals=False) as d:
        dm = DeadMan(d, hold=0.4)
        try:
            t0 = clock.now()
            assert dm.renew(vx=0.2)
            for _ in range(4):  # renewed for 0.8 s: it drives all along
                time.sleep(0.2)
                dm.renew()
            t_last = clock.now()
            time.sleep(0.8)
            rx = em.received()
            driving = [r for r in rx if t0 + 0.05 < r.time < t_last]
            assert driving and not any(r.frame.is_stop for r in driving)
            first_stop = next(r.time for r in rx if r.time > t_last and r.frame.is_stop)
            # the dead-man stopped it hold s after the last renew (well before the host watchdog)
            assert 0.4 - 0.03 < first_stop - t_last < 0.4 + 0.1
            assert dm.expired_at is not None and not dm.active
            assert not d.status().watchdog or first_stop - t_last < 0.5
        finally:
            dm.close()


def test_refused_jog_is_a_fault_and_a_stop() -> None:
    with Emulator() as em, BaseDriver(em.port, handle_signals=False) as d:
        dm = DeadMan(d, hold=0.5)
        try:
            assert dm.renew(vx=5.0) is False
            time.sleep(0.15)
            assert all(r.frame.is_stop for r in em.received())
            faults = d.status().faults
            assert len(faults) == 1 and faults[0].kind == "command"
        finally:
            dm.close()
