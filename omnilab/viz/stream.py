"""The robot watched live: a run's ticks streamed to a Rerun viewer on a laptop, never in the
control loop's way.

:class:`LiveStream` is a hook of the run. At most ``rate`` ticks a second (5; a tick whose stop
changes always goes), its :meth:`~LiveStream.step` writes a light copy of the tick (the scan, the
command, the status, the planner's record, and the camera frame when one is due: at most
``image_rate`` frames a second, 5) into a free slot of a small ring of **shared-memory slots**,
and posts a semaphore. That is all the loop does: a pickle of a few kB and one copy of the frame,
on the loop's own thread, measured (:attr:`~LiveStream.costs`), without letting go of the
interpreter lock (no system call that releases it: another thread would take the lock and the
loop, or the driver's sender, wait for it) but once a slot, when its block is made and its pages
faulted in (a page fault under the lock would hold the sender too); no queue thread pickles a
megabyte behind the loop's back. When no slot is free (the stream's process is behind: a slow viewer, a busy machine) the
tick is dropped and counted (:attr:`~LiveStream.dropped`); nothing ever waits.

A **separate process** takes the slots in their order, copies the tick out of each, frees it, and logs
it with notebook 08's layout (:func:`omnilab.viz.blueprints.hil_08`,
:class:`omnilab.viz.hil.RobotRunLogger`): the camera frame (JPEG) with the vision stage's obstacle
mask over it, the scan, SPA's dynamic windows, the command, the wheel speeds and the status with
the stop reasons. A process, not a thread: the logging's Python work never holds the control
loop's interpreter lock, it runs at a lower priority (nice 10) so the control loop gets the
processor first, and a viewer that stops reading (Rerun's gRPC client then waits for ever to
flush) blocks only that process, which :meth:`~LiveStream.close` ends after its timeout.

Two ways to reach the viewer:

- ``connect``: ``HOST:PORT`` of a viewer that listens (``rerun`` on the laptop listens on 9876):
  the robot connects to ``rerun+http://HOST:PORT/proxy``;
- ``serve``: the robot hosts the gRPC server (``bind`` address, ``port``); the laptop's viewer
  connects to ``rerun+http://ROBOT:PORT/proxy``.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import os
import pickle
import queue
import struct
import time
from collections import deque
from collections.abc import Callable
from multiprocessing import shared_memory
from types import SimpleNamespace
from typing import Any

import numpy as np

from omnilab.loop import Frame, Hook, RunInfo, RunSummary, Step

_HEADER = struct.Struct("qq")  # a slot begins with: the pickled tick's length, the frame's offset (-1: none)
_NAME = 40  # bytes of a slot's shared-memory block name in the names table
_MAX_SLOTS = 64
_MIN_BLOCK = 64 * 1024  # bytes: a slot's first block (a tick without a frame is a few kB)


def connect_url(host_port: str) -> str:
    """``rerun+http://HOST:PORT/proxy`` from ``HOST:PORT`` (a clear error otherwise)."""
    host, sep, port = host_port.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"--rerun-connect wants HOST:PORT (e.g. 192.168.1.20:9876), got {host_port!r}")
    return f"rerun+http://{host}:{int(port)}/proxy"


class _Slots:
    """A ring of shared-memory slots, one tick each, between the loop and the stream's process.

    The loop's side :meth:`put` writes a tick (pickled) and its frame (raw) into a free slot; the
    process's side :meth:`take` copies them out and frees the slot. A slot's block grows (a new
    block, found by its name in a shared table) only while it is free."""

    def __init__(self, ctx: Any, n: int) -> None:
        self.busy = ctx.RawArray("b", n)  # 1 from when the loop takes a slot until the process has copied it out
        self.names = ctx.RawArray("c", n * _NAME)  # each slot's current shared-memory block
        self.blocks: list[shared_memory.SharedMemory | None] = [None] * n  # the loop's side: its own blocks
        self.attached: dict[int, shared_memory.SharedMemory] = {}  # the process's side
        self.next = 0  # the next slot to fill (the loop's side) or to take (the process's side)

    def __getstate__(self) -> dict[str, Any]:  # to the spawned process: the shared tables only
        return {"busy": self.busy, "names": self.names}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.busy, self.names = state["busy"], state["names"]
        self.blocks, self.attached, self.next = [], {}, 0

    # --- the loop's side ------------------------------------------------------------------------
    def put(self, item: Any, image: np.ndarray | None = None) -> int | None:
        """Write ``item`` (and ``image``) into a free slot; its number, or None when none is free."""
        slot = self.next  # the slots are filled and taken in their order: when this one is busy, all are
        if self.busy[slot]:
            return None
        self.busy[slot] = 1
        meta = None if image is None else (image.shape, image.dtype.str)
        data = pickle.dumps((item, meta), protocol=pickle.HIGHEST_PROTOCOL)
        offset = -(-(_HEADER.size + len(data)) // 64) * 64  # the frame 64-byte aligned after the pickle
        block = self._block(slot, offset + (0 if image is None else image.nbytes))
        _HEADER.pack_into(block.buf, 0, len(data), -1 if image is None else offset)
        block.buf[_HEADER.size:_HEADER.size + len(data)] = data
        if image is not None:
            if image.flags.c_contiguous:  # a memcpy that keeps the interpreter lock (numpy's copy lets go of it)
                block.buf[offset:offset + image.nbytes] = memoryview(image).cast("B")
            else:
                np.copyto(np.ndarray(image.shape, image.dtype, buffer=block.buf, offset=offset), image)
        self.next = (slot + 1) % len(self.blocks)
        return slot

    def _block(self, slot: int, size: int) -> shared_memory.SharedMemory:
        block = self.blocks[slot]
        if block is not None and block.size >= size:
            return block
        largest = max((b.size for b in self.blocks if b is not None), default=0)
        new = shared_memory.SharedMemory(create=True, size=max(size, largest, _MIN_BLOCK))
        # its pages faulted in here, by numpy, which lets go of the interpreter lock: not by the
        # frame's copy below, which keeps it (the driver's sender would wait out the page faults)
        np.ndarray(new.size, np.uint8, buffer=new.buf).fill(0)
        self.names[slot * _NAME:(slot + 1) * _NAME] = new.name.encode().ljust(_NAME, b"\0")
        self.blocks[slot] = new
        if block is not None:
            block.close()
            block.unlink()
        return new

    def release(self) -> None:
        """The loop's side, at the end: its blocks closed and removed."""
        for block in self.blocks:
            if block is not None:
                block.close()
                block.unlink()
        self.blocks = [None] * len(self.blocks)

    # --- the process's side ---------------------------------------------------------------------
    def take(self, slot: int) -> Any:
        """The tick in ``slot``, copied out (its frame back in it); the slot is free after this.
        The process takes ``self.next`` when it is busy."""
        try:
            name = bytes(self.names[slot * _NAME:(slot + 1) * _NAME]).rstrip(b"\0").decode()
            block = self.attached.get(slot)
            if block is None or block.name != name:  # the loop gave the slot a bigger block
                if block is not None:
                    block.close()
                self.attached[slot] = block = shared_memory.SharedMemory(name=name)
            length, offset = _HEADER.unpack_from(block.buf, 0)
            item, meta = pickle.loads(block.buf[_HEADER.size:_HEADER.size + length])
            if meta is not None:
                shape, dtype = meta
                image = np.ndarray(shape, np.dtype(dtype), buffer=block.buf, offset=offset).copy()
                frame = dataclasses.replace(item.tick.frame, data=image)
                item = dataclasses.replace(item, tick=dataclasses.replace(item.tick, frame=frame))
            return item
        finally:
            self.busy[slot] = 0


class _Rate:
    """At most ``rate`` events a second of the run's clock: on time, one every period; late (nothing
    to send when due), the next at least half a period after the last."""

    def __init__(self, rate: float) -> None:
        if not (np.isfinite(rate) and rate > 0):
            raise ValueError(f"a live stream's rate must be a positive number a second, got {rate}")
        self.period = 1.0 / float(rate)
        self.due: float | None = None  # run time s from which the next event goes

    def ready(self, t: float) -> bool:
        return self.due is None or t >= self.due

    def take(self, t: float) -> None:
        self.due = t + self.period if self.due is None else max(self.due + self.period, t + 0.5 * self.period)


class LiveStream(Hook):
    """Streams a run to a Rerun viewer from a separate process (see the module docstring).

    Exactly one of ``connect`` (``HOST:PORT``) and ``serve`` (a port) is given; ``bind`` is the
    address the served port listens on. ``vision`` (the pipeline's vision stage) lets the stream
    draw the obstacle mask. Ticks go at most ``rate`` a second of the run's clock (the others are
    :attr:`skipped`), but a tick whose stop differs from the last one sent always goes (a stop or
    its end is never missed); a new camera frame goes with its tick at most ``image_rate`` times
    a second. At most ``slots`` ticks wait for the stream's process; :attr:`dropped` counts those
    that found no free slot, :attr:`sent` those logged."""

    def __init__(self, *, connect: str | None = None, serve: int | None = None, bind: str = "0.0.0.0",  # noqa: S104
                 layout: Any = None, vision: Any = None, slots: int = 8, rate: float = 5.0,
                 image_rate: float = 5.0) -> None:
        if (connect is None) == (serve is None):
            raise ValueError("give one of connect (HOST:PORT) and serve (a port)")
        if not 1 <= int(slots) <= _MAX_SLOTS:
            raise ValueError(f"slots must be 1 to {_MAX_SLOTS}, got {slots}")
        self._ticks, self._images = _Rate(rate), _Rate(image_rate)
        self.uri = connect_url(connect) if connect is not None else f"rerun+http://{bind}:{int(serve)}/proxy"
        ctx = mp.get_context("spawn")  # a fresh interpreter: nothing of this one's threads is copied
        n = int(slots)
        self._slots = _Slots(ctx, n)
        self._sent = ctx.Value("l", 0)
        self._ready = ctx.Value("b", 0)  # the process has its sink and the layout: it logs from now on
        self._cpu = ctx.Value("d", 0.0)  # s, the stream's process's CPU time so far
        self._errors = ctx.Queue()
        self._posted = ctx.Semaphore(0)  # one post a slot filled (sem_post: it keeps the interpreter lock)
        self._end = ctx.RawValue("b", 0)  # close(): the process logs what is in its slots and ends
        self._closed = False
        spec = {"connect": self.uri if connect is not None else None, "serve": serve, "bind": bind,
                "layout": layout, "flush": 2.0, "cal": getattr(vision, "cal", None), "vision": getattr(vision, "params", None)}
        self._proc = ctx.Process(target=_serve_stream,
                                 args=(self._slots, self._posted, self._end, self._sent, self._ready, self._cpu, self._errors, spec),
                                 name="omnilab-live-stream", daemon=True)
        self._proc.start()
        self._stop: str | None = None  # the stop of the last tick sent (None: none sent yet)
        self.skipped = 0  # ticks not due (the rate)
        self.dropped = 0  # ticks that found no free slot
        self.frames = 0  # camera frames handed to the stream's process
        self.error: str | None = None
        # (thread CPU s, wall s) of each step() on the loop's thread, the newest 10 000 ticks
        self.costs: deque[tuple[float, float]] = deque(maxlen=10_000)

    @property
    def sent(self) -> int:
        """Ticks the stream's process has logged."""
        return int(self._sent.value)

    @property
    def ready(self) -> bool:
        """The stream's process has its sink and the layout (it has imported Rerun: seconds)."""
        return bool(self._ready.value)

    def wait_ready(self, timeout: float, interrupted: Callable[[], bool] = lambda: False) -> bool:
        """Wait at most ``timeout`` s (less if ``interrupted()`` or the stream's process ends) for the
        stream's process to be ready; whether it is. Before it is, ticks fill the ring, then are dropped."""
        deadline = time.monotonic() + timeout
        while not self.ready and time.monotonic() < deadline and not interrupted() and self._proc.is_alive():
            time.sleep(0.05)
        return self.ready

    @property
    def process_cpu(self) -> float:
        """s of CPU time the stream's process has used so far."""
        return float(self._cpu.value)

    # --- the loop's side: never blocks --------------------------------------------------------------
    def start(self, info: RunInfo) -> None:
        self._offer(("start", None))

    def step(self, step: Step) -> None:
        c0, w0 = time.thread_time(), time.perf_counter()
        t = step.tick.time
        stop = "no frame yet" if step.result is None else step.result.stop
        image = (step.new_frame and step.tick.frame is not None and not hasattr(step.tick.frame.data, "ranges")
                 and self._images.ready(t))
        if image or stop != self._stop or self._ticks.ready(t):
            self._ticks.take(t)
            if image:
                self._images.take(t)
            if self._offer(*self._light(step, image)):
                self._stop = stop
        else:
            self.skipped += 1
        self.costs.append((time.thread_time() - c0, time.perf_counter() - w0))

    def end(self, summary: RunSummary) -> None:
        self._offer(("end", summary))

    def _offer(self, item: Any, image: np.ndarray | None = None) -> bool:
        """Write ``item`` (and ``image``) into the next slot and post it; a tick that finds it busy
        (the ring is full) is dropped (counted). Never waits."""
        slot = None if self._closed else self._slots.put(item, image)
        if slot is None:
            self.dropped += 1
            return False
        self._posted.release()
        self.frames += image is not None
        return True

    def _light(self, step: Step, with_image: bool) -> tuple[Step, np.ndarray | None]:
        """What the stream needs of a tick, cheap to copy, and its frame ``with_image``."""
        t, r = step.tick, step.result
        image = t.frame.data if with_image else None
        frame = None if t.frame is None else Frame(None, t.frame.index, t.frame.capture_time, t.frame.usable_time)
        extras = {k: t.extras[k] for k in ("wheel_speeds", "base_status") if k in t.extras}
        tick = dataclasses.replace(t, frame=frame, extras=extras, truth=t.truth if hasattr(t.truth, "x") else None)
        light = None
        if r is not None:
            v = r.vision if image is not None else None
            # the frame's black level only: the stream's process crops the ROI out of the frame it
            # is sent anyway (the vision stage's own copy of those pixels would double the bytes)
            mask = getattr(v, "level", None) if v is not None and hasattr(v, "image_roi") else None
            light = SimpleNamespace(scan=r.scan, stop=r.stop, problem=r.problem, mask=mask,
                                    plan=SimpleNamespace(debug=r.plan.debug if hasattr(r.plan.debug, "v_protected") else None))
        return Step(tick, light, step.command, image is not None), image

    def close(self, timeout: float = 2.0) -> str:
        """Let the stream's process log what is in its slots and flush (up to ``timeout`` s), then
        end it, also when a viewer that stopped reading holds it. Returns a line for the end of the run."""
        if not self._closed:
            self._closed = True
            self._end.value = 1
            self._posted.release()
        self._proc.join(2 * timeout + 1.0)  # its slots, then its flush (at most ``timeout`` s)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join(1.0)
            self.error = self.error or (f"the stream's process had not finished {2 * timeout + 1:g} s after the run "
                                        "(a viewer that stopped reading?): ended")
        try:
            self.error = self.error or self._errors.get_nowait()
        except queue.Empty:
            pass
        self._slots.release()
        cost = np.mean([c for c, _ in self.costs]) * 1e3 if self.costs else 0.0
        return (f"live stream: {self.sent} ticks sent to {self.uri} ({self.frames} frames), {self.dropped} dropped "
                f"(no free slot), {self.skipped} not due (at most {1 / self._ticks.period:g} a second); "
                f"the loop's cost {cost:.2f} ms CPU a tick"
                + (f"; {self.error}" if self.error else ""))


def _serve_stream(slots: _Slots, posted: Any, end: Any, sent: Any, ready: Any, cpu: Any, errors: Any,
                  spec: dict[str, Any]) -> None:
    """The stream's process: a recording with its gRPC sink, notebook 08's logger, until
    :meth:`LiveStream.close` (or the run's process is gone). It runs at a lower priority (nice 10): on a busy
    robot computer the control loop gets the processor first and the stream what is left (the
    loop drops ticks rather than wait). Not the idle class (SCHED_IDLE): on a machine loaded by
    other work too it got nothing at all."""
    try:
        os.nice(10)
    except OSError:
        pass
    import cv2
    import rerun as rr

    from omnilab.viz import CAMERA, ROBOT, blueprints
    from omnilab.viz.hil import RobotRunLogger

    rec = rr.RecordingStream("omnilab_robot")
    try:
        if spec["connect"] is not None:
            rec.set_sinks(rr.GrpcSink(spec["connect"]))
        else:
            rec.set_sinks(rr.GrpcServerSink(spec["bind"], int(spec["serve"]), server_memory_limit="256MiB",
                                            newest_first=True))
        rec.send_blueprint(blueprints.hil_08())
        logger = RobotRunLogger(rec, spec["layout"], image_every=1)
        geometry = None
        if spec["cal"] is not None and spec["vision"] is not None:
            from omnilab.vision.stage import geometry_for, obstacle_roi_mask

            geometry = geometry_for(spec["cal"], spec["vision"])
        cpu.value = time.process_time()  # its start-up (imports, sink, layout) apart from its logging
        ready.value = 1
        parent = os.getppid()
        while True:
            if not posted.acquire(timeout=1.0):
                if os.getppid() != parent:  # the run's process is gone (killed): nothing more comes
                    break
                continue
            slot = slots.next
            if not slots.busy[slot]:  # the post of close(), all slots taken
                if end.value:
                    break
                continue
            slots.next = (slot + 1) % len(slots.busy)
            item = slots.take(slot)
            if isinstance(item, tuple):
                kind, what = item
                (logger.start(None) if kind == "start" else logger.end(what))
                continue
            image = item.tick.frame.data if item.new_frame else None
            if image is not None:  # OpenCV's JPEG: a quarter of the CPU of the logger's (PIL, after a BGR to RGB copy)
                jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 75])[1]
                rec.log(f"{CAMERA}/image", rr.EncodedImage(contents=jpeg.tobytes(), media_type="image/jpeg"))
            logger.step(dataclasses.replace(item, new_frame=False))  # the rest of notebook 08's logging
            r = item.result
            if r is not None and r.mask is not None and geometry is not None and image is not None:
                r0, r1, c0, c1 = geometry.roi
                roi = obstacle_roi_mask(image[r0:r1, c0:c1], geometry, r.mask)
                rec.log(f"{CAMERA}/obstacles", rr.SegmentationImage(np.asarray(geometry.full(roi), dtype=np.uint8)))
            if r is not None and r.plan.debug is not None:
                from omnilab.viz.idwa import log_spa

                log_spa(rec, r.plan.debug, root=ROBOT)
            with sent.get_lock():
                sent.value += 1
            cpu.value = time.process_time()
        rec.flush(timeout_sec=spec["flush"])
    except Exception as exc:  # reported to the run, never raised into it
        errors.put(f"stream stopped: {type(exc).__name__}: {exc}")
        errors.close()
        errors.join_thread()  # written before the exit below (it skips the queue's own flush)
    cpu.value = time.process_time()
    os._exit(0)  # not Rerun's exit flush: a viewer that stopped reading would hold it for ever
