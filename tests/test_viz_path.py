"""The path logged in pieces: at every frame the recording shows exactly the path driven until
then, each tick logging at most one piece."""

from __future__ import annotations

import numpy as np
import pytest
from rerun.chunk import RrdReader

from omnilab import viz


def _rows(path) -> dict[str, list[tuple[int, np.ndarray]]]:
    """entity -> [(frame, strip points)] as read back from the .rrd."""
    out: dict[str, list[tuple[int, np.ndarray]]] = {}
    for ch in RrdReader(str(path)).stream():
        rb = ch.to_record_batch()
        if "LineStrips2D:strips" not in rb.schema.names:
            continue
        for frame, strips in zip(rb.column("frame").to_pylist(), rb.column("LineStrips2D:strips").to_pylist()):
            (strip,) = strips
            out.setdefault(str(ch.entity_path), []).append((frame, np.array(strip)))
    return out


@pytest.mark.parametrize("piece", [2, 4, 100])
def test_the_recording_shows_the_path_driven_until_each_frame(tmp_path, piece) -> None:
    pts = np.random.default_rng(piece).uniform(-3, 3, (23, 2)).astype(np.float32)
    path = tmp_path / "p.rrd"
    rec = viz.new_recording("t", path)
    log = viz.PathLog(rec, "field/path", piece=piece)
    for i, (x, y) in enumerate(pts):
        viz.set_frame(rec, i, 0.02 * i)
        log.add(x, y)
    viz.close(rec)
    rows = _rows(path)
    assert all(e.startswith("/field/path/") for e in rows)
    assert max(len(p) for r in rows.values() for _, p in r) <= piece  # linear: no row holds the whole path
    pieces = sorted(rows, key=lambda e: int(e.rsplit("/", 1)[1]))
    for t in range(1, len(pts)):
        # what a viewer shows at frame t: each piece's latest row at or before t
        shown = [max((r for r in rows[e] if r[0] <= t), key=lambda r: r[0], default=None) for e in pieces]
        shown = [p for r in shown if r is not None for p in [r[1]]]
        drawn = np.vstack([shown[0], *(s[1:] for s in shown[1:])])  # each piece starts at the last one's end
        np.testing.assert_array_equal(drawn, pts[: t + 1])


def test_a_piece_of_one_point_is_refused() -> None:
    with pytest.raises(ValueError, match="piece"):
        viz.PathLog(None, "field/path", piece=1)  # type: ignore[arg-type]
