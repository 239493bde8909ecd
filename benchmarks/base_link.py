"""The serial link to the base over a pseudo-terminal: latency, send-rate jitter, CPU share.

The emulated controller runs in its own process (``omnilab base emulate --pty --log``) and
stamps every frame it receives with ``time.monotonic()``; the driver runs here at 50 Hz. Every
0.1 s the command changes to a new speed (so each command has its own PWM); the latency of a
command is from ``driver.command()`` to the first frame with its PWM at the emulator (waiting
for the next send slot included: half a period on average), the wire latency from the frame's
write to its arrival. Jitter is the spread of the arrival intervals around 20 ms. CPU share is
the driver threads' CPU time over the wall time.

    python benchmarks/base_link.py [--seconds 5]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from omnilab.robot.base import BaseDriver, BaseParams, wheel_speeds_to_pwm  # noqa: E402
from omnilab.robot.kinematics import body_to_wheels  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="how long to drive (default 5)")
    args = ap.parse_args()
    log = Path(tempfile.mkdtemp()) / "rx.csv"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    emu = subprocess.Popen([sys.executable, "-m", "omnilab.cli", "base", "emulate", "--pty", "--log", str(log)],
                           stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, env=env)
    port = emu.stdout.readline().split()[1]
    params = BaseParams()
    commands = []  # (monotonic s, pwm)
    t_cpu0 = time.process_time()
    d = BaseDriver(port, params, handle_signals=False)
    t0 = time.monotonic()
    i = 0
    while time.monotonic() - t0 < args.seconds:
        vx = 0.05 + 0.01 * (i % 40)  # a new speed every 0.1 s: each command its own PWM
        t = time.monotonic()
        d.command(vx, 0.0, 0.0)
        commands.append((t, wheel_speeds_to_pwm(params, body_to_wheels(params.base, np.array([vx, 0, 0])))[0]))
        i += 1
        while time.monotonic() - t < 0.1:
            d.command(vx, 0.0, 0.0)  # renew, as a loop does
            time.sleep(0.02)
    t_close = time.monotonic()
    wall = t_close - t0
    d.close()
    sends = np.array(d.send_times)
    cpu_threads = d.cpu_time["sender"] + d.cpu_time["reader"]
    cpu_process = time.process_time() - t_cpu0
    emu.terminate()
    emu.communicate(timeout=10)
    rows = np.loadtxt(log, delimiter=",", skiprows=1, ndmin=2)
    rx_t, rx_pwm = rows[:, 0], rows[:, 1:-1].astype(int)

    lat = []
    for t_cmd, pwm in commands:
        hit = np.nonzero((rx_t > t_cmd) & np.all(rx_pwm == np.array(pwm), axis=1))[0]
        if hit.size:
            lat.append(rx_t[hit[0]] - t_cmd)
    lat = np.array(lat) * 1e3
    # wire latency: each received frame against the latest write before it
    rx_run = rx_t[rx_t < t_close]  # the stop frames close() sends are not in send_times
    k = np.searchsorted(sends, rx_run) - 1
    ok = k >= 0
    wire = (rx_run[ok] - sends[k[ok]]) * 1e3
    driving = rx_t[(rx_t > t0 + 0.2) & (rx_t < t0 + wall - 0.1)]
    iv = np.diff(driving) * 1e3
    period = 1e3 / params.send_rate
    print(f"commands: {len(commands)}, matched at the emulator: {lat.size}; frames received: {rx_t.size}")
    print(f"command_latency_median: {np.median(lat):.2f} ms")
    print(f"command_latency_p99: {np.percentile(lat, 99):.2f} ms")
    print(f"wire_latency_median: {np.median(wire):.3f} ms")
    print(f"wire_latency_p99: {np.percentile(wire, 99):.3f} ms")
    print(f"send_rate: {1e3 / np.mean(iv):.2f} Hz")
    print(f"send_jitter_std: {np.std(iv - period):.3f} ms")
    print(f"send_jitter_p99: {np.percentile(np.abs(iv - period), 99):.3f} ms")
    print(f"driver_threads_cpu: {100 * cpu_threads / wall:.2f} %")
    print(f"process_cpu: {100 * cpu_process / wall:.2f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
