"""Turn other people's logs into omnilab recordings of frames only.

- :func:`import_bag`: a ROS 2 bag (a directory with ``metadata.yaml`` and its sqlite3 ``.db3``
  or ``.mcap`` files) or a ROS 1 ``.bag``, read with the ``rosbags`` library (no ROS install
  needed). The image topic is named by the user; ``sensor_msgs/msg/Image`` (``bgr8``, ``rgb8``,
  ``mono8``, ``bgra8``, ``rgba8``) and ``sensor_msgs/msg/CompressedImage`` (PNG or JPEG) are read.
  A frame's capture time is its header stamp (the bag's receive time when the stamp is zero),
  relative to the first frame; the absolute start is kept in the recording.
- :func:`import_folder`: a folder of image files (PNG, JPEG, BMP, TIFF). Times come from a
  ``timestamps.csv`` in the folder (lines ``file name,time in s``), else from file names that are
  times (a decimal number of seconds such as ``12.345.png``, or an integer of at least 1e9:
  Unix seconds, nanoseconds when at least 1e12), else from ``fps`` (names like ``0001.png``
  are frame numbers, not times). Files are taken in time order (name order without times);
  every image must have the same size.

The result replays like any recording (``omnilab replay``): a frames-only recording has no
recorded ticks, so each frame becomes one tick (:mod:`omnilab.recording.replay`). JPEG frames
are lossy at the source: the recording keeps exactly the decoded pixels.
"""

from __future__ import annotations

import csv
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from omnilab.loop import RunInfo, RunSummary
from omnilab.recording.schema import raw_to_bgr
from omnilab.recording.writer import Recorder

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")


class ImporterError(ValueError):
    """Input an importer cannot use; the message names the file, topic or frame."""


@dataclass(frozen=True)
class ImportResult:
    out: Path
    frames: int
    duration: float  # s, first to last frame
    size: tuple[int, int]  # (height, width) px
    source: str

    def report(self) -> str:
        return (f"imported {self.frames} frames ({self.size[1]}x{self.size[0]} px, {self.duration:.2f} s) "
                f"from {self.source} into {self.out}")


def _decode(image_bytes: bytes, where: str) -> np.ndarray:
    import cv2

    img = cv2.imdecode(np.frombuffer(image_bytes, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise ImporterError(f"{where}: cannot decode the image data")
    return img


def _ros_image(msg: Any, msgtype: str, where: str) -> np.ndarray:
    if msgtype.endswith("CompressedImage"):
        return _decode(bytes(msg.data), where)
    try:
        return raw_to_bgr(bytes(msg.data), int(msg.width), int(msg.height), int(msg.step), str(msg.encoding))
    except ValueError as exc:
        raise ImporterError(f"{where}: {exc}") from None


def _stamp_ns(msg: Any) -> int:
    h = getattr(msg, "header", None)
    st = getattr(h, "stamp", None)
    if st is None:
        return 0
    return int(st.sec) * 1_000_000_000 + int(getattr(st, "nanosec", getattr(st, "nsec", 0)))


def _bag_paths(path: Path) -> tuple[list[Path], str]:
    if path.suffix == ".bag" and path.is_file():
        return [path], "ROS 1 bag"
    if path.is_file() and path.suffix in (".db3", ".mcap") and (path.parent / "metadata.yaml").exists():
        path = path.parent
    if path.is_dir() and (path / "metadata.yaml").exists():
        return [path], "ROS 2 bag"
    raise ImporterError(f"{path} is not a ROS bag: expected a ROS 1 .bag file or a ROS 2 bag directory "
                       "with a metadata.yaml")


def bag_frames(path: str | Path, topic: str) -> Iterator[tuple[int, np.ndarray]]:
    """(time ns, BGR image) of every message on ``topic`` of the bag at ``path``."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    paths, _ = _bag_paths(Path(path))
    try:
        reader = AnyReader(paths, default_typestore=get_typestore(Stores.ROS2_HUMBLE))
    except Exception as exc:
        raise ImporterError(f"{path}: cannot open the bag: {exc}") from None
    with reader:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            images = sorted({c.topic for c in reader.connections if c.msgtype in IMAGE_TYPES})
            raise ImporterError(f"{path}: no topic {topic!r}; image topics in this bag: "
                               f"{', '.join(images) or 'none'} (all topics: "
                               f"{', '.join(sorted({c.topic for c in reader.connections}))})")
        bad = [c.msgtype for c in conns if c.msgtype not in IMAGE_TYPES]
        if bad:
            raise ImporterError(f"{path}: topic {topic!r} carries {bad[0]}, not an image "
                               f"({' or '.join(IMAGE_TYPES)})")
        for k, (conn, t_bag, raw) in enumerate(reader.messages(connections=conns)):
            msg = reader.deserialize(raw, conn.msgtype)
            t = _stamp_ns(msg) or int(t_bag)
            yield t, _ros_image(msg, conn.msgtype, f"{path} {topic} message {k}")


def folder_frames(folder: str | Path, fps: float = 15.0) -> Iterator[tuple[int, np.ndarray]]:
    """(time ns, BGR image) of every image file in ``folder`` (see the module docstring)."""
    import cv2

    folder = Path(folder)
    if not folder.is_dir():
        raise ImporterError(f"{folder} is not a folder of images")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ImporterError(f"{folder}: no image files ({', '.join(IMAGE_SUFFIXES)})")
    times = _folder_times(folder, files, fps)
    order = sorted(range(len(files)), key=lambda i: (times[i], files[i].name))
    for i in order:
        img = cv2.imread(str(files[i]), cv2.IMREAD_COLOR)
        if img is None:
            raise ImporterError(f"{files[i]}: cannot read the image")
        yield times[i], img


def _folder_times(folder: Path, files: list[Path], fps: float) -> list[int]:
    table = folder / "timestamps.csv"
    if table.exists():
        stamps: dict[str, float] = {}
        with open(table, newline="") as f:
            for n, row in enumerate(csv.reader(f), 1):
                if not row or row[0].startswith("#"):
                    continue
                try:
                    stamps[row[0].strip()] = float(row[1])
                except (IndexError, ValueError):
                    if n == 1:
                        continue  # a header line
                    raise ImporterError(f"{table}: line {n}: expected 'file name,time in s', got {row}") from None
        missing = [p.name for p in files if p.name not in stamps]
        if missing:
            raise ImporterError(f"{table}: no time for {missing[0]} ({len(missing)} files without one)")
        return [int(round(stamps[p.name] * 1e9)) for p in files]
    def as_time(stem: str) -> int | None:
        try:
            v = float(stem)
        except ValueError:
            return None
        if "." in stem:
            return int(round(v * 1e9))
        return int(v) if v >= 1e12 else (int(v) * 1_000_000_000 if v >= 1e9 else None)

    times = [as_time(p.stem) for p in files]
    if all(t is not None for t in times):
        return times  # type: ignore[return-value]
    if not fps > 0:
        raise ImporterError(f"fps must be > 0, got {fps}")
    return [int(round(i / fps * 1e9)) for i in range(len(files))]


def write_frames(frames: Iterator[tuple[int, np.ndarray]], out: str | Path, source: str, *,
                 calibration: Any = None, overwrite: bool = False, limit: int | None = None,
                 notes: dict[str, Any] | None = None) -> ImportResult:
    """Write (time ns, BGR image) pairs into a frames-only recording at ``out``."""
    import time as _time

    t_wall = _time.perf_counter()
    rec = Recorder(out, overwrite=overwrite, fsync=False, notes={"imported_from": source, **(notes or {})})
    t0: int | None = None
    size = None
    n = 0
    last = 0.0
    try:
        for t_ns, img in frames:
            if limit is not None and n >= limit:
                break
            if size is None:
                size = img.shape[:2]
                rec.start(RunInfo(source=f"import: {source}", calibration=calibration))
            elif img.shape[:2] != size:
                raise ImporterError(f"{source}: frame {n} is {img.shape[1]}x{img.shape[0]} px, the first was "
                                   f"{size[1]}x{size[0]} px")
            t0 = t_ns if t0 is None else t0
            last = (t_ns - t0) / 1e9
            if last < 0:
                raise ImporterError(f"{source}: frame {n} is older than the first frame ({last:.3f} s)")
            rec.add_frame(img, n, last)
            n += 1
        if size is None:
            raise ImporterError(f"{source}: no frames")
    finally:
        if size is not None:
            rec.end(RunSummary("imported", 0, n, _time.perf_counter() - t_wall))
    return ImportResult(Path(out), n, last, (int(size[0]), int(size[1])), source)


def import_bag(path: str | Path, topic: str, out: str | Path, **kw: Any) -> ImportResult:
    """A ROS 1 or ROS 2 bag's image ``topic`` into a frames-only recording."""
    _, kind = _bag_paths(Path(path))
    return write_frames(bag_frames(path, topic), out, f"{kind} {path} {topic}",
                        notes={"topic": topic, "bag": str(path)}, **kw)


def import_folder(folder: str | Path, out: str | Path, fps: float = 15.0, **kw: Any) -> ImportResult:
    """A folder of images into a frames-only recording."""
    return write_frames(folder_frames(folder, fps), out, f"image folder {folder}",
                        notes={"folder": str(folder)}, **kw)


def import_any(path: str | Path, out: str | Path, topic: str | None = None, fps: float = 15.0,
               **kw: Any) -> ImportResult:
    """A bag (with ``topic``) or a folder of images, whichever ``path`` is."""
    p = Path(path)
    if not p.exists():
        raise ImporterError(f"{p} not found")
    is_bag = p.suffix == ".bag" or (p / "metadata.yaml").exists() or (p.parent / "metadata.yaml").exists()
    if is_bag:
        if not topic:
            raise ImporterError(f"{p} is a bag: name the image topic (--topic)")
        return import_bag(p, topic, out, **kw)
    return import_folder(p, out, fps=fps, **kw)
