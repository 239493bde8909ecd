"""Does streaming a robot run to a Rerun viewer delay the control loop?

The emulated robot (a simulated world behind the emulated controller on a pty, the simulated
camera's full-size frames) runs SPA three ways: without a stream ("none"), streaming to a Rerun
gRPC server it hosts on 127.0.0.1 ("serve", no viewer connected), and streaming to a "viewer" on
127.0.0.1 that accepts the connection and never reads ("stalled_viewer", a laptop that went to
sleep). The figure is the issue's: the driver's send jitter, how far each 50 Hz command frame's
write time is from 20 ms after the one before, as its p99 per run (ms), from the driver's own
write stamps; and how much streaming adds to it, the p99 with the stream minus the p99 without.

The jitter of one run moves with the machine's load, on a shared machine by more than the
figure's bound. So the conditions are interleaved: several rounds, each running all of them in a
rotated order (after a warm-up run that is not counted), each run long enough for its p99 to rest
on hundreds of frames. Per condition: the median over rounds of the run's p99; against "none":
the median of the per-round differences (the same round, the same load) and their interquartile
range. The runs use what ``robot run`` uses: the interpreter's switch interval at 0.5 ms during
the run (``omnilab.robot.run.SWITCH_INTERVAL``) and the driver's sender at real-time priority
(``BaseParams.realtime_priority``, SCHED_FIFO 10). ``--old`` adds each mode with the scheduling
before them (Python's 5 ms switch interval, normal priority), named ``..._old``, and prints the
new p99 minus the old one per mode (same round). Load-independent: the stream's own CPU per tick
on the control loop's thread (what step() costs the loop, averaged over every tick, sent or not
due), its wall time per tick (p99: it never waits), the stream process's CPU per tick it logged,
and the whole robot process's CPU per tick.

    python benchmarks/live_stream.py [seconds per run, default 10] [rounds, default 5] [--old]
"""

from __future__ import annotations

import os
import socket
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from omnilab.robot.base import BaseParams  # noqa: E402
from omnilab.robot.run import SWITCH_INTERVAL, emulated_robot, robot_pipeline, run_robot  # noqa: E402
from omnilab.runfile import RunConfig  # noqa: E402
from omnilab.viz.stream import LiveStream  # noqa: E402

CFG = RunConfig(perception="camera")
MODES = ("none", "serve", "stalled_viewer")
OLD = {"switch_interval": 0.005, "realtime_priority": 0}  # the scheduling before: Python's default, normal priority
NEW = {"switch_interval": SWITCH_INTERVAL, "realtime_priority": BaseParams().realtime_priority}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def one_run(mode: str, seconds: float, sched: dict[str, float] = NEW) -> dict[str, float]:  # noqa: B006 (read only)
    layout = CFG.layout.build()
    sink = None
    # the emulated robot's link timeout (1 s: its controller is a thread of this process)
    params = BaseParams(link_timeout=1.0, realtime_priority=int(sched["realtime_priority"]))
    with emulated_robot(layout, cfg=CFG, base_params=params) as robot:
        stream = None
        if mode == "serve":
            stream = LiveStream(serve=_free_port(), bind="127.0.0.1", layout=layout, vision=robot_pipeline(CFG).vision)
        elif mode == "stalled_viewer":
            sink = socket.socket()  # listens, accepts (the kernel does) and never reads
            sink.bind(("127.0.0.1", 0))
            sink.listen(1)
            stream = LiveStream(connect=f"127.0.0.1:{sink.getsockname()[1]}", layout=layout,
                                vision=robot_pipeline(CFG).vision)
        if stream is not None:
            if not stream.wait_ready(60.0):  # it has imported Rerun, its sink is up
                raise SystemExit(f"live_stream: the stream's process was not ready after 60 s ({mode})")
            time.sleep(0.5)
            cpu0 = stream.process_cpu
        n0 = len(robot.driver.send_times)
        p0 = time.process_time()
        res = run_robot(robot.driver, robot.camera, robot.goal_start, CFG.updated(time_limit=seconds),
                        hooks=[stream] if stream is not None else [], switch_interval=sched["switch_interval"])
        process_cpu = time.process_time() - p0
        sends = np.array(list(robot.driver.send_times)[n0:])
        period = robot.driver.params.send_period
        scheduling = robot.driver.scheduling
        out = {}
        if stream is not None:
            costs = np.array(stream.costs)
            out = {"loop_cpu": float(costs[:, 0].mean() * 1e3), "loop_wall_p99": float(np.percentile(costs[:, 1], 99) * 1e3),
                   "loop_wall_max": float(costs[:, 1].max() * 1e3), "stream_cpu": (stream.process_cpu - cpu0) / max(stream.sent, 1) * 1e3,
                   "sent": float(stream.sent), "dropped": float(stream.dropped), "not_due": float(stream.skipped),
                   "frames": float(stream.frames)}
            stream.close(timeout=1.0)
    if sink is not None:
        sink.close()
    if sched["realtime_priority"] and not scheduling.startswith("SCHED_FIFO"):
        print(f"note: the sender was not real-time: {scheduling}", flush=True)
    jitter = np.abs(np.diff(sends) - period) * 1e3
    return {"p99": float(np.percentile(jitter, 99)), "max": float(jitter.max()), "sends": float(len(sends)),
            "ticks": float(res.summary.ticks), "process_cpu": process_cpu / res.summary.ticks * 1e3, **out}


def _iqr(x: np.ndarray) -> str:
    q1, q3 = np.percentile(x, [25, 75])
    return f"interquartile {q1:+.2f} to {q3:+.2f}"


def main() -> None:
    args = [a for a in sys.argv[1:] if a != "--old"]
    seconds = float(args[0]) if len(args) > 0 else 10.0
    rounds = int(args[1]) if len(args) > 1 else 5
    conditions = [(m, "") for m in MODES] + ([(m, "_old") for m in MODES] if "--old" in sys.argv else [])
    print(f"load: {os.getloadavg()}")
    one_run("none", min(seconds, 3.0))  # warm-up: the first run in a process pays for compiling and caches
    runs: dict[str, list[dict[str, float]]] = {m + v: [] for m, v in conditions}
    for r in range(rounds):
        k = r % len(conditions)
        for m, v in conditions[k:] + conditions[:k]:  # rotated: no condition always follows the same one
            runs[m + v].append(one_run(m, seconds, OLD if v else NEW))
            shown = {key: round(x, 3) for key, x in runs[m + v][-1].items()}
            print(f"round {r} {m + v}: {shown} load {os.getloadavg()[0]:.2f}", flush=True)
    print(f"load: {os.getloadavg()}")

    def med(name: str, key: str) -> float:
        return float(np.median([x[key] for x in runs[name]]))

    def p99(name: str) -> np.ndarray:
        return np.array([x["p99"] for x in runs[name]])

    print(f"rounds: {rounds} x")
    print(f"seconds_per_run: {seconds:g} s")
    print(f"switch_interval: {NEW['switch_interval'] * 1e3:g} ms")
    print(f"sender_realtime_priority: {NEW['realtime_priority']} (SCHED_FIFO)")
    for variant in dict.fromkeys(v for _, v in conditions):
        for m in MODES:
            name = m + variant
            print(f"send_jitter_p99_{name}: {med(name, 'p99'):.2f} ms (median over rounds)")
            print(f"send_jitter_max_{name}: {max(x['max'] for x in runs[name]):.2f} ms")
            print(f"process_cpu_per_tick_{name}: {med(name, 'process_cpu'):.2f} ms")
            if m == "none":
                continue
            diff = p99(name) - p99("none" + variant)
            print(f"send_jitter_p99_{name}_minus_none: {np.median(diff):+.2f} ms "
                  f"(median of {rounds} same-round differences, {_iqr(diff)})")
            print(f"stream_loop_cpu_per_tick_{name}: {med(name, 'loop_cpu'):.3f} ms")
            print(f"stream_loop_wall_p99_{name}: {med(name, 'loop_wall_p99'):.3f} ms")
            print(f"stream_loop_wall_max_{name}: {max(x['loop_wall_max'] for x in runs[name]):.3f} ms")
            print(f"stream_process_cpu_per_tick_logged_{name}: {med(name, 'stream_cpu'):.2f} ms")
            print(f"stream_ticks_sent_{name}: {sum(x['sent'] for x in runs[name]):.0f}")
            print(f"stream_ticks_dropped_{name}: {sum(x['dropped'] for x in runs[name]):.0f}")
            print(f"stream_ticks_not_due_{name}: {sum(x['not_due'] for x in runs[name]):.0f}")
            print(f"stream_frames_sent_{name}: {sum(x['frames'] for x in runs[name]):.0f}")
    if any(v for _, v in conditions):
        for m in MODES:
            diff = p99(m) - p99(m + "_old")
            print(f"send_jitter_p99_{m}_new_minus_old: {np.median(diff):+.2f} ms "
                  f"(median of {rounds} same-round differences, {_iqr(diff)})")


if __name__ == "__main__":
    main()
