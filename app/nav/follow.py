"""Path followers: pure pursuit for the skid-steer, a velocity vector at a held altitude
for the quadrotor. Pure functions: a pose, a path, a speed limit -> one command.

Paths are world xy points (m, shared/specs/omni-sequence.md), the last one the goal.
Both followers slow down so as to stop on the goal (v = sqrt(2 a d)), never exceed the
operator's speed limit, and report done within `arrive_m` of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.base import STOP, VelocityCommand
from tracking.frames import Pose


@dataclass(frozen=True)
class FollowParams:
    lookahead_m: float = 0.7
    arrive_m: float = 0.06
    pass_m: float = 0.3  # an intermediate waypoint is passed this close, without stopping
    decel_m_s2: float = 0.4  # the stop is planned at this deceleration
    creep_m_s: float = 0.04  # the least speed short of the goal, so it is reached
    max_yaw_rate_rad_s: float = 1.2
    turn_in_place_rad: float = math.radians(50.0)  # beyond this, turn on the spot first
    yaw_gain_per_s: float = 2.0
    altitude_gain_per_s: float = 1.0  # quadrotor: m/s of climb per metre of altitude error


@dataclass(frozen=True)
class FollowOutput:
    command: VelocityCommand
    done: bool
    remaining_m: float


def remaining_length(xy: np.ndarray, path: np.ndarray) -> tuple[float, int]:
    """Path length (m) left from the point nearest xy on the path; and that segment."""
    if len(path) == 1:
        return float(np.hypot(*(path[0] - xy))), 0
    a, b = path[:-1], path[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", xy - a, ab) / np.maximum((ab**2).sum(1), 1e-12), 0, 1)
    nearest = a + t[:, None] * ab
    k = int(np.argmin(np.hypot(*(nearest - xy).T)))
    seg = np.hypot(*ab.T)
    rest = float(seg[k] * (1 - t[k]) + seg[k + 1 :].sum())
    return float(np.hypot(*(nearest[k] - xy))) + rest, k


def lookahead_point(xy: np.ndarray, path: np.ndarray, lookahead_m: float) -> np.ndarray:
    """The first path point at least lookahead_m from xy, past the nearest segment; the
    goal when none is that far."""
    _, k = remaining_length(xy, path)
    for p in path[k + 1 :]:
        if np.hypot(*(p - xy)) >= lookahead_m:
            return p
    return path[-1]


def stopping_speed(remaining_m: float, limit_m_s: float, p: FollowParams) -> float:
    return min(limit_m_s, max(p.creep_m_s, math.sqrt(2 * p.decel_m_s2 * max(remaining_m, 0.0))))


def pure_pursuit(
    pose: Pose,
    path_xy: np.ndarray,
    speed_limit_m_s: float,
    p: FollowParams = FollowParams(),
    then_m: float = 0.0,
) -> FollowOutput:
    """Skid-steer: drive the arc through the lookahead point; turn on the spot when it is
    far off the nose. pose: the vehicle in the world (odometry); path_xy (N, 2) world m.
    then_m: the path that follows this one's end (m); > 0 passes the end without stopping."""
    path = np.asarray(path_xy, dtype=np.float64).reshape(-1, 2)
    xy = np.array([pose.x_m, pose.y_m])
    remaining, _ = remaining_length(xy, path)
    goal_body = _to_body(pose, path[-1])
    if then_m > 0 and remaining <= p.pass_m:
        return FollowOutput(STOP, True, remaining)
    if remaining <= p.arrive_m or (remaining < 0.25 and goal_body[0] <= 0.0):
        return FollowOutput(STOP, True, remaining)  # there, or just past it: stop, do not circle
    target = lookahead_point(xy, path, p.lookahead_m)
    x, y = _to_body(pose, target)
    bearing = math.atan2(y, x)
    if abs(bearing) > p.turn_in_place_rad:
        w = math.copysign(p.max_yaw_rate_rad_s, bearing)
        return FollowOutput(VelocityCommand(yaw_rate_rad_s=w), False, remaining)
    v = stopping_speed(remaining + then_m, speed_limit_m_s, p)
    curvature = 2.0 * y / max(x * x + y * y, 1e-6)
    w = v * curvature
    if abs(w) > p.max_yaw_rate_rad_s:  # keep the arc, slow down along it
        v *= p.max_yaw_rate_rad_s / abs(w)
        w = math.copysign(p.max_yaw_rate_rad_s, w)
    return FollowOutput(VelocityCommand(forward_m_s=v, yaw_rate_rad_s=w), False, remaining)


def hover_follow(
    pose: Pose,
    path_xy: np.ndarray,
    speed_limit_m_s: float,
    altitude_m: float,
    p: FollowParams = FollowParams(),
) -> FollowOutput:
    """Quadrotor: horizontal velocity toward the lookahead point (body frame), climb rate
    holding altitude_m (world z, m), yaw turning the nose (and its camera) along the way."""
    path = np.asarray(path_xy, dtype=np.float64).reshape(-1, 2)
    xy = np.array([pose.x_m, pose.y_m])
    remaining, _ = remaining_length(xy, path)
    climb = p.altitude_gain_per_s * (altitude_m - pose.z_m)
    if remaining <= p.arrive_m:
        return FollowOutput(VelocityCommand(vertical_m_s=climb), True, remaining)
    x, y = _to_body(pose, lookahead_point(xy, path, p.lookahead_m))
    d = math.hypot(x, y)
    v = stopping_speed(remaining, speed_limit_m_s, p)
    w = 0.0
    if d > 0.5:  # near the goal, hold the heading: yawing there only spins the vehicle
        w = max(
            -p.max_yaw_rate_rad_s, min(p.max_yaw_rate_rad_s, p.yaw_gain_per_s * math.atan2(y, x))
        )
    return FollowOutput(
        VelocityCommand(
            forward_m_s=v * x / d, lateral_m_s=v * y / d, vertical_m_s=climb, yaw_rate_rad_s=w
        ),
        False,
        remaining,
    )


def _to_body(pose: Pose, xy: np.ndarray) -> tuple[float, float]:
    """A world xy point in the vehicle's level frame (x forward, y left), m."""
    dx, dy = float(xy[0]) - pose.x_m, float(xy[1]) - pose.y_m
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    return c * dx + s * dy, -s * dx + c * dy


def nearest_ahead_m(scan, half_width_m: float, look_m: float) -> float:
    """Distance (m) to the nearest scan return in the corridor the vehicle drives into:
    ahead of it, within half_width_m of its centre line, up to look_m; inf if none.
    scan: a drivers.base.RangeScan (vehicle frame)."""
    if scan is None:
        return math.inf
    r = np.asarray(scan.ranges_m)
    a = np.asarray(scan.angles_rad)
    ok = np.isfinite(r)
    x, y = r[ok] * np.cos(a[ok]), r[ok] * np.sin(a[ok])
    inside = (x > 0) & (x < look_m) & (np.abs(y) < half_width_m)
    return float(x[inside].min()) if np.any(inside) else math.inf


def guard_command(cmd: VelocityCommand, scan, footprint_m: float, stop_m: float):
    """The command, or a stop when driving forward would bring a scan return within
    stop_m of the footprint's front (a wall the plan did not know, or a waypoint whose
    straight way is blocked). The turn is kept: turning on the spot may clear the way.
    Returns (command, distance to the nearest return ahead)."""
    if cmd.forward_m_s <= 0:
        return cmd, math.inf
    d = nearest_ahead_m(scan, footprint_m, footprint_m + stop_m + 1.0)
    if d < footprint_m + stop_m:
        return VelocityCommand(yaw_rate_rad_s=cmd.yaw_rate_rad_s), d
    return cmd, d
