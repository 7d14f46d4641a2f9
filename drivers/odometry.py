"""Planar dead reckoning from wheel travel or body velocities (vehicle frame of the spec)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from tracking.frames import Pose


@dataclass(frozen=True)
class Odometry2D:
    """Pose in the odometry frame (x, y in m, yaw in rad, z up) from the start."""

    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0

    def moved(self, distance_m: float, dyaw_rad: float) -> Odometry2D:
        """Advance by an arc: distance along it, heading change over it (midpoint rule)."""
        mid = self.yaw_rad + 0.5 * dyaw_rad
        yaw = self.yaw_rad + dyaw_rad
        return Odometry2D(
            self.x_m + distance_m * math.cos(mid),
            self.y_m + distance_m * math.sin(mid),
            math.atan2(math.sin(yaw), math.cos(yaw)),
        )

    def wheels(self, d_left_m: float, d_right_m: float, track_m: float) -> Odometry2D:
        """Advance by the travel of the left and right wheels of a differential drive."""
        return self.moved(0.5 * (d_left_m + d_right_m), (d_right_m - d_left_m) / track_m)

    def velocities(self, forward_m_s: float, yaw_rate_rad_s: float, dt_s: float) -> Odometry2D:
        return self.moved(forward_m_s * dt_s, yaw_rate_rad_s * dt_s)

    def pose(self, z_m: float = 0.0) -> Pose:
        return Pose(self.x_m, self.y_m, z_m, 0.0, 0.0, self.yaw_rad)


def wheel_speeds(forward_m_s: float, yaw_rate_rad_s: float, track_m: float) -> tuple[float, float]:
    """(left, right) wheel ground speeds in m/s of a differential drive."""
    half = 0.5 * track_m * yaw_rate_rad_s
    return forward_m_s - half, forward_m_s + half
