"""Does streaming a robot run to a Rerun viewer delay the control loop?

The emulated robot (a simulated world behind the emulated controller on a pty, the simulated
camera's full-size frames) runs SPA three ways: without a stream ("none"), streaming to a Rerun
gRPC server it hosts on 127.0.0.1 ("serve", no viewer connected), and streaming to a "viewer" on
127.0.0.1 that accepts the connection and never reads ("stalled_viewer", a laptop that went to
sleep). The figure is the driver's send jitter: how far each 50 Hz command frame's write time is
from 20 ms after the one before (p99 and max, ms), from the driver's own write stamps.

The jitter of one run moves by about a millisecond with the machine's load, as much as the
figure's bound. So the three conditions are interleaved: several rounds, each running all three
in a rotated order (after a warm-up run that is not counted), each run long enough for its p99 to
rest on hundreds of frames. Per condition: the median over rounds of the run's p99; against
"none": the median of the per-round differences (the same round, the same load) and their
interquartile range. Load-independent: the stream's own CPU per tick on the control loop's
thread (what step() costs the loop, averaged over every tick, sent or not due), its wall time per tick (p99: it never waits), the stream
process's CPU per tick it logged, and the whole robot process's CPU per tick.

    python benchmarks/live_stream.py [seconds per run, default 10] [rounds, default 5]
"""

from __future__ import annotations

import os
import socket
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from omnilab.robot.run import emulated_robot, robot_pipeline, run_robot  # noqa: E402
from omnilab.runfile import RunConfig  # noqa: E402
from omnilab.viz.stream import LiveStream  # noqa: E402

CFG = RunConfig(perception="camera")
MODES = ("none", "serve", "stalled_viewer")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def one_run(mode: str, seconds: float) -> dict[str, float]:
    layout = CFG.layout.build()
    sink = None
    with emulated_robot(layout, cfg=CFG) as robot:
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
            deadline = time.monotonic() + 60.0
            while not stream.ready and time.monotonic() < deadline:  # it has imported Rerun, its sink is up
                time.sleep(0.05)
            if not stream.ready:
                raise SystemExit(f"live_stream: the stream's process was not ready after 60 s ({mode})")
            time.sleep(0.5)
            cpu0 = stream.process_cpu
        n0 = len(robot.driver.send_times)
        p0 = time.process_time()
        res = run_robot(robot.driver, robot.camera, robot.goal_start, CFG.updated(time_limit=seconds),
                        hooks=[stream] if stream is not None else [])
        process_cpu = time.process_time() - p0
        sends = np.array(list(robot.driver.send_times)[n0:])
        period = robot.driver.params.send_period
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
    jitter = np.abs(np.diff(sends) - period) * 1e3
    return {"p99": float(np.percentile(jitter, 99)), "max": float(jitter.max()), "sends": float(len(sends)),
            "ticks": float(res.summary.ticks), "process_cpu": process_cpu / res.summary.ticks * 1e3, **out}


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
    rounds = int(sys.argv[2]) if len(sys.argv) > 2 else 5
    print(f"load: {os.getloadavg()}")
    one_run("none", min(seconds, 3.0))  # warm-up: the first run in a process pays for compiling and caches
    runs: dict[str, list[dict[str, float]]] = {m: [] for m in MODES}
    for r in range(rounds):
        for m in MODES[r % 3:] + MODES[:r % 3]:  # rotated: no condition always follows the same one
            runs[m].append(one_run(m, seconds))
            shown = {k: round(v, 3) for k, v in runs[m][-1].items()}
            print(f"round {r} {m}: {shown} load {os.getloadavg()[0]:.2f}", flush=True)
    print(f"load: {os.getloadavg()}")

    def med(m: str, key: str) -> float:
        return float(np.median([x[key] for x in runs[m]]))

    base = np.array([x["p99"] for x in runs["none"]])
    print(f"rounds: {rounds} x")
    print(f"seconds_per_run: {seconds:g} s")
    for m in MODES:
        print(f"send_jitter_p99_{m}: {med(m, 'p99'):.2f} ms (median over rounds)")
        print(f"send_jitter_max_{m}: {max(x['max'] for x in runs[m]):.2f} ms")
        print(f"process_cpu_per_tick_{m}: {med(m, 'process_cpu'):.2f} ms")
        if m == "none":
            continue
        diff = np.array([x["p99"] for x in runs[m]]) - base
        q1, q3 = np.percentile(diff, [25, 75])
        print(f"send_jitter_p99_{m}_minus_none: {np.median(diff):+.2f} ms "
              f"(median of {rounds} same-round differences, interquartile {q1:+.2f} to {q3:+.2f})")
        print(f"stream_loop_cpu_per_tick_{m}: {med(m, 'loop_cpu'):.3f} ms")
        print(f"stream_loop_wall_p99_{m}: {med(m, 'loop_wall_p99'):.3f} ms")
        print(f"stream_loop_wall_max_{m}: {max(x['loop_wall_max'] for x in runs[m]):.3f} ms")
        print(f"stream_process_cpu_per_tick_logged_{m}: {med(m, 'stream_cpu'):.2f} ms")
        print(f"stream_ticks_sent_{m}: {sum(x['sent'] for x in runs[m]):.0f}")
        print(f"stream_ticks_dropped_{m}: {sum(x['dropped'] for x in runs[m]):.0f}")
        print(f"stream_ticks_not_due_{m}: {sum(x['not_due'] for x in runs[m]):.0f}")
        print(f"stream_frames_sent_{m}: {sum(x['frames'] for x in runs[m]):.0f}")


if __name__ == "__main__":
    main()
