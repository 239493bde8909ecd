"""What one avoidance-challenge trial is judged by, and the paper's words for it.

The paper's Table 2 rates each method by time, distance, success rate and two words,
"stability" and "efficiency", on a five-step scale (Excellent, Great, Good, Bad, Worst) without
saying how. Here they are numbers:

- **efficiency** ``path_efficiency = straight-line distance / distance travelled`` (1 = the
  straight line), where the distance travelled is the path length plus the remaining straight
  line to the destination (the trial ends within ``goal_tolerance`` of it), so it never exceeds 1.
  The paper's own numbers give SPA 4.2/4.75 = 0.88 (Excellent), DWA+APF 4.2/5.25 = 0.80 (Great),
  APF 4.2/6.00 = 0.70 (Good); the thresholds of :data:`EFFICIENCY_WORDS` are chosen so that those
  three land on the paper's words. ``time_efficiency = (straight / max speed) / time`` says the
  same in time. Both are defined for successful trials only (nan otherwise); a failed trial is
  "Worst".
- **stability** is the absence of weaving and hesitation, read off the path as the paper reads
  its Figs. 27-30: ``turning_per_m`` (rad/m) is the total absolute change of the path's direction,
  with the path resampled every :data:`RESAMPLE_STEP` m of arc length (so the speed does not
  matter and wiggles shorter than that are ignored), divided by the path length. A straight run
  scores 0; a path that bends only to pass the boxes (as SPA's in the paper's Fig. 27, about
  4.5 m with five or six bends of 20-45 degrees) 0.6-0.9; a robot that weaves from side to side
  or rocks in front of a box 2 and more. The words follow ``turning_per_m`` through
  :data:`STABILITY_WORDS`: our thresholds, chosen on that scale (the paper gives none). Two time-based companions are reported beside it:
  ``heading_rate_rms`` (rad/s), the RMS rate of change of the direction of travel (world-frame
  velocity, control-rate samples faster than :data:`MOVING_SPEED`), and ``speed_change_rms``
  (m/s^2), the RMS rate of change of the speed (braking and starting again).
- **clearance** ``min_clearance`` (m): the smallest edge-to-edge distance between the robot's
  square footprint and any obstacle footprint over the trial (0 = touching).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from omnilab.geometry import box_corners, points_in_polygons, segment_distance

WORDS = ("Excellent", "Great", "Good", "Bad", "Worst")
# Lower bounds of path_efficiency for Excellent, Great, Good, Bad (below the last: Worst).
EFFICIENCY_WORDS = (0.85, 0.76, 0.65, 0.5)
# Upper bounds of turning_per_m (rad/m) for Excellent, Great, Good, Bad (above: Worst).
STABILITY_WORDS = (0.8, 1.2, 1.6, 2.2)
MOVING_SPEED = 0.05  # m/s, below this the direction of travel is not defined
RESAMPLE_STEP = 0.10  # m, arc-length step of the path for turning_per_m


def efficiency_word(path_efficiency: float, success: bool = True) -> str:
    """The paper's word for a path efficiency (straight / path length); "Worst" on failure."""
    if not success or not np.isfinite(path_efficiency):
        return WORDS[-1]
    for word, lo in zip(WORDS, EFFICIENCY_WORDS):
        if path_efficiency >= lo:
            return word
    return WORDS[-1]


def stability_word(turning_per_m: float, success: bool = True) -> str:
    """The paper's word for the path's turning per metre (rad/m); "Worst" on failure."""
    if not success or not np.isfinite(turning_per_m):
        return WORDS[-1]
    for word, hi in zip(WORDS, STABILITY_WORDS):
        if turning_per_m <= hi:
            return word
    return WORDS[-1]


@dataclass(frozen=True)
class TrialMetrics:
    """Numbers of one trial (see the module docstring for the definitions)."""

    success: bool
    time: float  # s, until the trial ended (reaching the destination when success)
    path_length: float  # m, travelled by the robot centre
    straight_distance: float  # m, start to destination
    path_efficiency: float  # 1, straight_distance / (path_length + final_distance) (nan unless success)
    time_efficiency: float  # 1, (straight_distance / max_speed) / time (nan unless success)
    contacts: int  # number of contacts recorded by the simulator
    max_impulse: float  # N*s, the hardest contact (0 without any)
    min_clearance: float  # m, footprint to nearest obstacle edge over the trial
    turning_per_m: float  # rad/m, total absolute turning of the resampled path / its length
    heading_rate_rms: float  # rad/s, RMS rate of change of the direction of travel
    speed_change_rms: float  # m/s^2, RMS rate of change of the speed
    final_distance: float  # m, robot centre to destination at the end

    @property
    def efficiency_word(self) -> str:
        return efficiency_word(self.path_efficiency, self.success)

    @property
    def stability_word(self) -> str:
        return stability_word(self.turning_per_m, self.success)


def path_length(xy: NDArray[np.float64]) -> float:
    """Length (m) of the polyline (T, 2)."""
    xy = np.asarray(xy, dtype=float)
    if len(xy) < 2:
        return 0.0
    return float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))


def footprint_clearance(poses: NDArray[np.float64], robot_size: float,
                        obstacle_corners: NDArray[np.float64]) -> NDArray[np.float64]:
    """(T,) edge-to-edge distance (m) from the robot's square footprint at each pose (T, 3)
    (x m, y m, theta rad) to the nearest obstacle footprint (M, 4, 2); 0 where they overlap,
    inf without obstacles."""
    return _clearance(poses, robot_size, obstacle_corners, each_pose=True)


def min_footprint_clearance(poses: NDArray[np.float64], robot_size: float,
                            obstacle_corners: NDArray[np.float64]) -> float:
    """The smallest of :func:`footprint_clearance` (m; inf without poses or obstacles), the
    same float, measuring only the pairs that can hold it (a trial's ``min_clearance``)."""
    clearance = _clearance(poses, robot_size, obstacle_corners, each_pose=False)
    return float(clearance.min()) if clearance.size else float("inf")


def _clearance(poses: NDArray[np.float64], robot_size: float, obstacle_corners: NDArray[np.float64],
               each_pose: bool) -> NDArray[np.float64]:
    """:func:`footprint_clearance` (``each_pose``), or an array whose minimum is its minimum."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 3)
    t, m = poses.shape[0], len(obstacle_corners)
    if m == 0 or t == 0:
        return np.full(t, np.inf)
    robot = box_corners(poses[:, :2], np.array([robot_size, robot_size]), poses[:, 2])  # (T, 4, 2)
    obs = np.asarray(obstacle_corners, dtype=float)
    # Only the pairs (pose, obstacle) that can be the nearest are measured edge to edge. A pair's
    # distance is at most their centres', so the obstacle whose centre is nearest bounds a pose's
    # clearance from above (``each_pose``); the smallest clearance is at most any one pair's
    # distance, that of the pair whose centres are nearest. A pair whose circumscribed circles
    # lie farther apart than the bound is farther (1e-9 m of margin for the rounding of these
    # bounds). The edge-to-edge distances of the pairs kept are those of all pairs, so the
    # minimum is the same float.
    c_r, c_o = robot.mean(axis=1), obs.mean(axis=1)  # (T, 2), (M, 2) centres
    rad_r = np.sqrt(((robot - c_r[:, None]) ** 2).sum(axis=-1)).max(axis=1)  # (T,) circumradii
    rad_o = np.sqrt(((obs - c_o[:, None]) ** 2).sum(axis=-1)).max(axis=1)  # (M,)
    centres = np.hypot(c_r[:, None, 0] - c_o[None, :, 0], c_r[:, None, 1] - c_o[None, :, 1])  # (T, M)
    lower = centres - rad_r[:, None] - rad_o[None, :]
    if each_pose:
        bound = centres.min(axis=1, keepdims=True)
    else:
        nearest = np.unravel_index(np.argmin(centres), centres.shape)
        bound = _edge_distances(robot, obs, *(np.array([i]) for i in nearest))[0]
    ti, mi = np.nonzero(lower <= bound + 1e-9)
    out = np.full(t, np.inf)
    np.minimum.at(out, ti, _edge_distances(robot, obs, ti, mi))
    # A footprint entirely inside the other has no crossing edges: test one vertex each way.
    inside = points_in_polygons(robot[:, 0], obs) | points_in_polygons(obs[:, 0], robot).T
    return np.where(inside.any(axis=1), 0.0, out)


def _edge_distances(robot: NDArray[np.float64], obs: NDArray[np.float64], ti: NDArray[np.intp],
                    mi: NDArray[np.intp]) -> NDArray[np.float64]:
    """(K,) m, the smallest distance between an edge of footprint ``robot[ti[k]]`` and one of
    obstacle ``obs[mi[k]]`` (footprints (T, 4, 2) and (M, 4, 2))."""
    r0, r1 = robot[ti], np.roll(robot, -1, axis=1)[ti]  # (K, 4, 2)
    o0, o1 = obs[mi], np.roll(obs, -1, axis=1)[mi]
    return segment_distance(r0[:, :, None], r1[:, :, None], o0[:, None], o1[:, None]).min(axis=(1, 2))


def turning_per_metre(xy: NDArray[np.float64], step: float = RESAMPLE_STEP) -> float:
    """Total absolute change of direction (rad) of the polyline (T, 2) m resampled every ``step``
    m of arc length, divided by its length (rad/m); 0 for a path shorter than two steps."""
    xy = np.asarray(xy, dtype=float)
    if len(xy) < 2:
        return 0.0
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    if s[-1] < 2 * step:
        return 0.0
    q = np.arange(0.0, s[-1], step)
    pts = np.column_stack([np.interp(q, s, xy[:, 0]), np.interp(q, s, xy[:, 1])])
    d = np.diff(pts, axis=0)
    heading = np.arctan2(d[:, 1], d[:, 0])
    turn = np.abs((np.diff(heading) + np.pi) % (2 * np.pi) - np.pi)
    return float(turn.sum() / s[-1])


def oscillation(times: NDArray[np.float64], v_world: NDArray[np.float64]) -> tuple[float, float]:
    """(heading_rate_rms rad/s, speed_change_rms m/s^2) from samples of the world velocity
    (T, 2) m/s at ``times`` (T,) s."""
    times = np.asarray(times, dtype=float)
    v = np.asarray(v_world, dtype=float)[:, :2]
    if len(times) < 3:
        return 0.0, 0.0
    dt = np.diff(times)
    speed = np.hypot(v[:, 0], v[:, 1])
    dspeed = np.diff(speed) / dt
    moving = (speed[1:] > MOVING_SPEED) & (speed[:-1] > MOVING_SPEED)
    heading = np.arctan2(v[:, 1], v[:, 0])
    dh = (np.diff(heading) + np.pi) % (2 * np.pi) - np.pi
    rate = dh[moving] / dt[moving]
    h_rms = float(np.sqrt(np.mean(rate**2))) if rate.size else 0.0
    return h_rms, float(np.sqrt(np.mean(dspeed**2)))


def trial_metrics(*, success: bool, times: NDArray[np.float64], poses: NDArray[np.float64],
                  v_world: NDArray[np.float64], start: NDArray[np.float64],
                  destination: NDArray[np.float64], max_speed: float, robot_size: float,
                  obstacle_corners: NDArray[np.float64], contact_impulses: NDArray[np.float64]
                  ) -> TrialMetrics:
    """All metrics of one trial from its samples: ``times`` (T,) s, ``poses`` (T, 3) world
    (x, y, theta), ``v_world`` (T, 2+) m/s, start and destination (2,) m, the commanded
    ``max_speed`` m/s, the robot's side m, obstacles (M, 4, 2) m and the contacts' impulses N*s."""
    poses = np.asarray(poses, dtype=float)
    length = path_length(poses[:, :2])
    straight = float(np.hypot(*(np.asarray(destination) - np.asarray(start))))
    t_end = float(times[-1] - times[0]) if len(times) else 0.0
    h_rms, s_rms = oscillation(times, v_world)
    final = float(np.hypot(*(poses[-1, :2] - np.asarray(destination)))) if len(poses) else float("nan")
    travelled = length + final
    imp = np.asarray(contact_impulses, dtype=float).reshape(-1)
    return TrialMetrics(
        success=bool(success),
        time=t_end,
        path_length=length,
        straight_distance=straight,
        path_efficiency=straight / travelled if success and travelled > 0 else float("nan"),
        time_efficiency=(straight / max_speed) / t_end if success and t_end > 0 else float("nan"),
        contacts=int(imp.size),
        max_impulse=float(imp.max()) if imp.size else 0.0,
        min_clearance=min_footprint_clearance(poses, robot_size, obstacle_corners),
        turning_per_m=turning_per_metre(poses[:, :2]),
        heading_rate_rms=h_rms,
        speed_change_rms=s_rms,
        final_distance=final,
    )
