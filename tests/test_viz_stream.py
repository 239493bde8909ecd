"""The live stream never delays the control loop: a viewer that is slow, vanished or never reads
costs the loop at most one copy into a free shared-memory slot per tick it sends; when no slot is
free the tick is dropped and counted. Real Rerun
gRPC sinks on 127.0.0.1; no viewer is spawned."""

import multiprocessing as mp
import os
import socket
import time

import numpy as np
import pytest

from omnilab.loop import Frame, Step, Tick
from omnilab.planning.base import Command
from omnilab.scan import Scan
from omnilab.viz.stream import LiveStream, _Rate, _Slots, connect_url


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _step(k: int) -> Step:
    frame = Frame(Scan.from_ranges(np.full(8, 2.0)), k, 0.05 * k, 0.05 * k)
    tick = Tick(k, 0.05 * k, frame, np.array([2.0, 0.0]), np.zeros(3), 0.05,
                extras={"base_status": f"tick {k}", "wheel_speeds": np.zeros(3)})
    return Step(tick, None, Command(0.1, 0.0, 0.0), True)


def test_connect_url_and_its_errors() -> None:
    assert connect_url("192.168.1.20:9876") == "rerun+http://192.168.1.20:9876/proxy"
    for bad in ("nohost", ":9876", "host:", "host:99999", "host:x"):
        with pytest.raises(ValueError, match="HOST:PORT"):
            connect_url(bad)


def test_a_viewer_that_never_reads_does_not_delay_the_loop_nor_its_end() -> None:
    # a "viewer" that accepts the connection and never reads a byte
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        port = server.getsockname()[1]
        stream = LiveStream(connect=f"127.0.0.1:{port}", slots=4, rate=1000.0)  # every tick offered
        image = np.random.default_rng(0).integers(0, 255, (493, 659, 3), dtype=np.uint8)
        costs = []
        for k in range(300):
            step = _step(k)
            step = Step(Tick(k, 0.05 * k, Frame(image, k, 0.05 * k, 0.05 * k), np.array([2.0, 0.0]), np.zeros(3),
                             0.05, extras={"base_status": f"tick {k}"}), None, step.command, True)
            t0 = time.perf_counter()
            stream.step(step)
            costs.append(time.perf_counter() - t0)
            time.sleep(0.002)
        t0 = time.perf_counter()
        line = stream.close(timeout=1.0)
        closing = time.perf_counter() - t0
    # a put_nowait: tens of microseconds; the tail is the GIL's switch interval (5 ms) on a loaded machine
    assert np.median(costs) < 0.0005 and np.percentile(costs, 95) < 0.006
    assert stream.dropped > 100 and stream.sent + stream.dropped <= 300
    assert f"{stream.dropped} dropped" in line
    assert closing < 5.5  # ended, whatever the viewer does: at most 1 s (put) + 3 s (join) + 1 s (kill), and some slack


def test_serve_listens_on_the_address_given() -> None:
    port = _free_port()
    stream = LiveStream(serve=port, bind="127.0.0.1", rate=1000.0)  # every tick
    try:
        for k in range(5):
            stream.step(_step(k))
        deadline = time.monotonic() + 30  # a spawned interpreter at nice 10 imports rerun: slow on a loaded machine
        while stream.sent < 5 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert stream.sent == 5 and stream.error is None
        with socket.create_connection(("127.0.0.1", port), timeout=2.0):
            pass  # the gRPC server accepts a viewer there
        assert str(port) in stream.uri
    finally:
        stream.close(timeout=1.0)


def test_wait_ready_returns_once_the_process_is_ready_and_at_once_when_interrupted() -> None:
    stream = LiveStream(serve=_free_port(), bind="127.0.0.1", rate=1000.0)  # every tick
    try:
        t0 = time.monotonic()
        # a freshly spawned interpreter has not imported rerun yet: an interrupted wait ends at once
        assert stream.wait_ready(30.0, interrupted=lambda: True) is False and time.monotonic() - t0 < 0.5
        assert stream.wait_ready(60.0) is True and stream.ready and stream.error is None
        for k in range(3):
            stream.step(_step(k))
        deadline = time.monotonic() + 10
        while stream.sent < 3 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert stream.sent == 3 and stream.dropped == 0  # ready: every tick offered is logged
    finally:
        stream.close(timeout=1.0)


def test_one_of_connect_and_serve() -> None:
    with pytest.raises(ValueError, match="one of"):
        LiveStream()
    with pytest.raises(ValueError, match="one of"):
        LiveStream(connect="127.0.0.1:1", serve=2)


def test_an_error_in_the_streams_process_reaches_the_end_of_the_run() -> None:
    """The stream's process reports its failure (it cannot draw this layout) to the end of the
    run: its error queue is flushed before the process's own hard exit."""
    stream = LiveStream(serve=_free_port(), bind="127.0.0.1", layout="not a field layout")
    stream.start(None)
    stream._proc.join(20)
    line = stream.close(timeout=0.5)
    assert "stream stopped: AttributeError" in line and stream.error is not None, line


def test_the_streams_process_draws_the_obstacle_mask_from_the_frame_it_is_sent() -> None:
    # the stream is sent the frame and the frame's black level, not the vision stage's copy of the
    # ROI: the process crops the frame itself, and its mask is the vision stage's own
    from omnilab.loop import Hook
    from omnilab.runfile import RunConfig
    from omnilab.sim.trial import run_trial
    from omnilab.vision.stage import geometry_for, obstacle_roi_mask

    steps = []

    class Keep(Hook):
        def step(self, step):
            if step.new_frame and len(steps) < 3:
                steps.append(step)

    cfg = RunConfig(perception="camera").updated(("trial.time_limit", 1.0))
    run_trial(cfg, hooks=[Keep()])
    vision = cfg.build_vision()
    stream = LiveStream.__new__(LiveStream)  # its _light only: what the loop's side sends
    slots = _Slots(mp.get_context("spawn"), 2)  # both sides of the ring in this process
    geometry = geometry_for(vision.cal, vision.params)
    r0, r1, c0, c1 = geometry.roi
    try:
        for full in steps:
            light, image = stream._light(full, True)
            assert light.tick.frame.data is None and image is full.tick.frame.data  # the frame goes raw, not pickled
            item = slots.take(slots.put(light, image))  # what the stream's process gets
            assert not hasattr(item.result.mask, "shape")  # a level, not an image
            assert np.array_equal(item.tick.frame.data, full.tick.frame.data)
            mask = obstacle_roi_mask(item.tick.frame.data[r0:r1, c0:c1], geometry, item.result.mask)
            assert np.array_equal(mask, full.result.vision.obstacle_roi)
    finally:
        slots.release()



def _image_step(image: np.ndarray | None, k: int, new_frame: bool = True) -> Step:
    return Step(Tick(k, 0.05 * k, Frame(image, k, 0.05 * k, 0.05 * k), np.array([2.0, 0.0]), np.zeros(3), 0.05,
                     extras={"base_status": f"tick {k}"}), None, Command(0.1, 0.0, 0.0), new_frame)


def test_the_ring_of_slots_is_full_at_its_size_and_keeps_its_order() -> None:
    # both sides in this process: two slots, a third tick finds none free until one is taken
    slots = _Slots(mp.get_context("spawn"), 2)
    image = np.arange(480 * 480 * 3, dtype=np.uint32).astype(np.uint8).reshape(480, 480, 3)
    try:
        a, b = slots.put(_step(0)), slots.put(_step(1))
        assert (a, b) == (0, 1) and slots.put(_step(2)) is None
        assert slots.take(a).tick.index == 0
        c = slots.put(_image_step(None, 3), image)  # the freed slot, given a block big enough for the frame
        assert c == 0 and slots.blocks[0].size >= image.nbytes
        assert slots.take(b).tick.index == 1
        got = slots.take(c)
        assert got.tick.index == 3 and got.tick.frame.data.dtype == np.uint8
        assert np.array_equal(got.tick.frame.data, image)  # the frame as it was, out of the slot
        assert slots.put(_step(4)) == 1  # the ring goes on where it was
    finally:
        slots.release()


def _resident_kb(name: str) -> int:
    """kB of the shared-memory block ``name`` resident in this process (the kernel's smaps)."""
    rss, mine = 0, False
    with open("/proc/self/smaps") as f:
        for line in f:
            if line[0] in "0123456789abcdef" and "-" in line.split()[0]:
                mine = line.rstrip().endswith("/" + name.lstrip("/"))
            elif mine and line.startswith("Rss:"):
                rss += int(line.split()[1])
    return rss


@pytest.mark.skipif(not os.path.exists("/proc/self/smaps"), reason="needs Linux's /proc/self/smaps")
def test_a_new_slot_block_has_its_pages_in_before_the_frame_is_copied() -> None:
    # the frame's copy keeps the interpreter lock: a page fault there would hold the driver's sender
    slots = _Slots(mp.get_context("spawn"), 2)
    size = 3 << 20
    try:
        block = slots._block(0, size)
        assert block.size >= size
        assert _resident_kb(block.name) >= size // 1024  # every page of it, before any tick was written
    finally:
        slots.release()


class _Offered:
    """A LiveStream's loop side with its slots replaced by a list: what step() would send."""

    def __init__(self, **kw) -> None:
        self.stream = LiveStream.__new__(LiveStream)
        self.stream._ticks, self.stream._images = _Rate(kw.get("rate", 10.0)), _Rate(kw.get("image_rate", 5.0))
        self.stream._stop, self.stream.skipped, self.stream.costs = None, 0, []
        self.sent: list[tuple[Step, np.ndarray | None]] = []
        self.stream._offer = lambda light, image=None: self.sent.append((light, image)) or True


def _planned_step(k: int, stop: str, new_frame: bool) -> Step:
    from types import SimpleNamespace

    step = _image_step(np.zeros((4, 4, 3), np.uint8), k, new_frame)
    result = SimpleNamespace(stop=stop, problem="", scan=None, vision=None, plan=SimpleNamespace(debug=None))
    return Step(step.tick, result, step.command, new_frame)


def test_ticks_go_at_most_rate_and_frames_at_most_image_rate_a_second() -> None:
    # 20 Hz ticks for 4 s, a 15 fps camera: at 10 ticks and 5 frames a second, 40 ticks and 20
    # frames (+-1 at the ends), never two frames closer than half a period
    o = _Offered(rate=10.0, image_rate=5.0)
    last = -1
    for k in range(80):
        frame_no = int(0.05 * k * 15 + 1e-9)
        o.stream.step(_planned_step(k, "", new_frame=frame_no != last))
        last = frame_no
    frames = [light.tick.time for light, image in o.sent if image is not None]
    assert all(light.new_frame == (image is not None) and light.tick.frame.data is None for light, image in o.sent)
    assert 39 <= len(o.sent) <= 41 and o.stream.skipped == 80 - len(o.sent), len(o.sent)
    assert 19 <= len(frames) <= 21 and min(np.diff(frames)) >= 0.5 / 5.0 - 1e-9, frames
    assert len(o.stream.costs) == 80  # the loop's cost of every tick, sent or not


def test_a_tick_whose_stop_changes_always_goes() -> None:
    # at 1 tick a second, 20 Hz ticks: a one-tick stop and its end both reach the viewer
    o = _Offered(rate=1.0, image_rate=1.0)
    stops = [""] * 5 + ["frozen"] + [""] * 5 + ["stale"] * 3 + [""] * 6
    for k, stop in enumerate(stops):
        o.stream.step(_planned_step(k, stop, new_frame=False))
    got = [(light.tick.index, light.result.stop) for light, _ in o.sent]
    assert got == [(0, ""), (5, "frozen"), (6, ""), (11, "stale"), (14, "")], got


def test_a_stream_process_that_never_reads_drops_all_but_its_slots_and_never_waits() -> None:
    """The slowest viewer there is: the stream's process stopped (SIGSTOP) once it is ready. Of 40
    ticks with a full-size frame, exactly ``slots`` wait in the ring and the other 36 are dropped,
    each tick costing the loop a copy, never a wait; woken up, the process logs the 4."""
    import os
    import signal

    port = _free_port()
    stream = LiveStream(serve=port, bind="127.0.0.1", slots=4, rate=1000.0, image_rate=1000.0)
    try:
        deadline = time.monotonic() + 30  # a spawned interpreter at nice 10 imports rerun: slow on a loaded machine
        while not stream.ready and time.monotonic() < deadline:
            time.sleep(0.02)
        assert stream.ready
        os.kill(stream._proc.pid, signal.SIGSTOP)
        image = np.random.default_rng(1).integers(0, 255, (493, 659, 3), dtype=np.uint8)
        for k in range(40):
            stream.step(_image_step(image, k))
        assert stream.dropped == 36 and stream.frames == 4
        walls = np.array([w for _, w in stream.costs])
        assert len(walls) == 40 and np.median(walls) < 0.005 and walls.max() < 0.1  # a copy, never a wait
        os.kill(stream._proc.pid, signal.SIGCONT)
        deadline = time.monotonic() + 30
        while stream.sent < 4 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert stream.sent == 4
    finally:
        os.kill(stream._proc.pid, signal.SIGCONT)
        line = stream.close(timeout=1.0)
    assert "36 dropped" in line and "4 frames" in line, line
