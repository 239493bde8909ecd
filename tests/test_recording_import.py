"""Importers: tiny ROS 1 and ROS 2 bags written here with rosbags' own writers, and image folders;
the imported frames must be the pixels and times that were put in."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from omnilab.recording import read_recording
from omnilab.recording.importers import ImporterError, import_any, import_bag, import_folder


def _images(n: int = 4, h: int = 24, w: int = 32) -> list[np.ndarray]:
    rng = np.random.default_rng(5)
    return [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in range(n)]


T0 = 1_700_000_000_000_000_000  # ns


def _ros_msgs(store, images, kind):
    Image = store.types["sensor_msgs/msg/Image"]
    Compressed = store.types["sensor_msgs/msg/CompressedImage"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    out = []
    for k, img in enumerate(images):
        t = T0 + k * 66_000_000
        stamp = Time(sec=t // 10**9, nanosec=t % 10**9)
        if "seq" in Header.__dataclass_fields__:  # ROS 1 headers carry a sequence number
            header = Header(seq=k, stamp=stamp, frame_id="cam")
        else:
            header = Header(stamp=stamp, frame_id="cam")
        if kind == "rgb8":
            data = img[:, :, ::-1].copy()
        else:
            data = img
        if kind == "png":
            ok, png = cv2.imencode(".png", img)
            msg = Compressed(header=header, format="png", data=np.frombuffer(png.tobytes(), np.uint8))
            out.append((t, msg, Compressed.__msgtype__))
        else:
            h, w = img.shape[:2]
            msg = Image(header=header, height=h, width=w, encoding=kind, is_bigendian=0, step=3 * w,
                        data=np.ascontiguousarray(data).reshape(-1))
            out.append((t, msg, Image.__msgtype__))
    return out


@pytest.mark.parametrize("storage,kind", [("sqlite3", "bgr8"), ("mcap", "rgb8"), ("sqlite3", "png")])
def test_ros2_bag(tmp_path, storage, kind):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    images = _images()
    bag = tmp_path / "bag2"
    plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
    with Writer(bag, version=9, storage_plugin=plugin) as w:
        msgs = _ros_msgs(store, images, kind)
        conn = w.add_connection("/omni/image", msgs[0][2], typestore=store)
        other = w.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        for t, msg, typ in msgs:
            w.write(conn, t + 5_000_000, store.serialize_cdr(msg, typ))  # received 5 ms after the stamp
        w.write(other, T0, store.serialize_cdr(store.types["std_msgs/msg/String"](data="hi"), "std_msgs/msg/String"))
    out = tmp_path / "imported.mcap"
    res = import_any(bag, out, topic="/omni/image")
    assert res.frames == 4 and res.size == (24, 32)
    rec = read_recording(out)
    assert rec.complete and rec.kind == "camera" and not rec.ticks
    assert all(np.array_equal(rec.image(i), images[i]) for i in range(4))
    times = [rec.frames[i]["capture_time"] for i in range(4)]
    assert times == pytest.approx([0.0, 0.066, 0.132, 0.198], abs=1e-9)  # header stamps, not receive times
    assert "ROS 2 bag" in rec.source
    with pytest.raises(ImporterError, match=r"no topic '/camera'.*image topics in this bag: /omni/image"):
        import_bag(bag, "/camera", tmp_path / "x.mcap")
    with pytest.raises(ImporterError, match="carries std_msgs/msg/String, not an image"):
        import_bag(bag, "/chatter", tmp_path / "y.mcap")


def test_ros1_bag(tmp_path):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    images = _images(3)
    bag = tmp_path / "run.bag"
    with Writer(bag) as w:
        msgs = _ros_msgs(store, images, "bgr8")
        conn = w.add_connection("/camera/image_raw", msgs[0][2], typestore=store)
        for t, msg, typ in msgs:
            w.write(conn, t, store.serialize_ros1(msg, typ))
    out = tmp_path / "imported.mcap"
    res = import_bag(bag, "/camera/image_raw", out)
    rec = read_recording(out)
    assert res.frames == 3 and "ROS 1 bag" in rec.source
    assert all(np.array_equal(rec.image(i), images[i]) for i in range(3))


def test_image_folder(tmp_path):
    images = _images(5)
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, img in enumerate(images):
        cv2.imwrite(str(folder / f"f{k:03d}.png"), img)
    (folder / "timestamps.csv").write_text("file,time\n" + "".join(f"f{k:03d}.png,{10 + 0.1 * k}\n" for k in range(5)))
    rec = read_recording(import_folder(folder, tmp_path / "a.mcap").out)
    assert [rec.frames[i]["capture_time"] for i in range(5)] == pytest.approx([0, 0.1, 0.2, 0.3, 0.4])
    assert all(np.array_equal(rec.image(i), images[i]) for i in range(5))
    # no table, names that are times in s: ordered by time, not by name
    (folder / "timestamps.csv").unlink()
    for k in range(5):
        (folder / f"f{k:03d}.png").rename(folder / f"{[3.0, 1.0, 2.0, 5.0, 4.0][k]}.png")
    rec = read_recording(import_folder(folder, tmp_path / "b.mcap").out)
    order = [1, 2, 0, 4, 3]
    assert all(np.array_equal(rec.image(i), images[order[i]]) for i in range(5))
    # another size in the middle is refused with the frame named
    cv2.imwrite(str(folder / "4.5.png"), np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(ImporterError, match="frame 4 is 10x10 px, the first was 32x24 px"):
        import_folder(folder, tmp_path / "c.mcap")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ImporterError, match="no image files"):
        import_folder(tmp_path / "empty", tmp_path / "d.mcap")
