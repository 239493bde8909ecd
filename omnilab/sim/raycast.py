"""Compiled (numba) kernel of the simulator's exact range sensor (:func:`omnilab.sim.field.exact_ranges`).

The numpy form (:func:`omnilab.geometry.ray_edges` and the boundary-line intersections) runs
~30 array operations on (rays x edges) arrays for every scan, 15 times a simulated second. This
kernel does the same floating-point operations, in the same order, element by element (no
fast-math; a division by zero gives inf / NaN as numpy's does), so its ranges are bit for bit
those of the numpy form; the rays' cosines and sines stay numpy's. ``cache=True``: compiled once
per change of this file.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]


@njit(cache=True, nogil=True, error_model="numpy")
def cast_rays(ox: float, oy: float, dx: Array, dy: Array, a: Array, e: Array, k: int, y_edge: float,
              end_x: float, max_range: float) -> tuple[Array, Array]:
    """Obstacle and boundary-line ranges (m) of N rays from ``(ox, oy)`` (m, world frame).

    ``dx``, ``dy`` (N,) the rays' unit directions (cos, sin of the world angles); ``a``, ``e``
    (E, 2) m the obstacle edges' start points and vectors (``k`` edges a polygon,
    :func:`omnilab.geometry.polygon_edges`); the boundary lines at ``y = +-y_edge`` (m) between
    ``x = +-end_x``. Returns (obstacle ranges (N,), boundary ranges (N,)), inf where nothing lies
    within ``max_range``. As :func:`omnilab.geometry.ray_edges`: the nearest edge with
    ``0 <= s <= 1`` and ``t >= 0`` (the first of equal ones), and a start inside a polygon (ray 0
    crosses its half-open edges an odd number of times) gives 0 on every ray."""
    n = dx.shape[0]
    n_e = a.shape[0]
    ranges = np.full(n, np.inf)
    if n_e > 0 and n > 0:
        wx = np.empty(n_e)
        wy = np.empty(n_e)
        for j in range(n_e):
            wx[j] = a[j, 0] - ox
            wy[j] = a[j, 1] - oy
        m = n_e // k
        crossings = np.zeros(m, dtype=np.int64)
        for i in range(n):
            best = np.inf
            for j in range(n_e):
                inv = 1.0 / (dx[i] * e[j, 1] - dy[i] * e[j, 0])
                t = (wx[j] * e[j, 1] - wy[j] * e[j, 0]) * inv
                s = (wx[j] * dy[i] - wy[j] * dx[i]) * inv
                on_edge = s >= 0.0 and s <= 1.0 and t >= 0.0
                if on_edge and t < best:
                    best = t
                if i == 0 and on_edge and s < 1.0:
                    crossings[j // k] += 1
            ranges[i] = best
        for q in range(m):
            if crossings[q] % 2 == 1:
                for i in range(n):
                    ranges[i] = 0.0
                break
        for i in range(n):
            if not ranges[i] <= max_range:
                ranges[i] = np.inf
    boundary = np.full(n, np.inf)
    for side in (-1.0, 1.0):
        for i in range(n):
            t = (side * y_edge - oy) / dy[i]
            x_at = ox + t * dx[i]
            if t >= 0 and np.isfinite(t) and abs(x_at) <= end_x and t < boundary[i]:
                boundary[i] = t
    for i in range(n):
        if not boundary[i] <= max_range:
            boundary[i] = np.inf
    return ranges, boundary
