"""Rigid-body frames, written once (shared/specs/omni-sequence.md, poses.csv).

World frame: z up. Rotation world <- vehicle = Rz(yaw) . Ry(pitch) . Rx(roll), REP-103
signs: positive pitch is nose down, positive yaw turns left. Angles in radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotation_from_rpy(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """World <- body rotation Rz(yaw) Ry(pitch) Rx(roll)."""
    return rot_z(yaw_rad) @ rot_y(pitch_rad) @ rot_x(roll_rad)


def rpy_from_rotation(R: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    pitch = math.asin(max(-1.0, min(1.0, -float(R[2, 0]))))
    roll = math.atan2(float(R[2, 1]), float(R[2, 2]))
    yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
    return roll, pitch, yaw


@dataclass(frozen=True)
class Pose:
    """Pose of a body frame in the world: position in metres, attitude in radians."""

    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0

    @property
    def position_m(self) -> np.ndarray:
        return np.array([self.x_m, self.y_m, self.z_m])

    @property
    def rotation(self) -> np.ndarray:
        """World <- body."""
        return rotation_from_rpy(self.roll_rad, self.pitch_rad, self.yaw_rad)

    def to_body(self, points_world: np.ndarray) -> np.ndarray:
        """World points (..., 3) expressed in the body frame."""
        return (np.asarray(points_world, dtype=np.float64) - self.position_m) @ self.rotation

    def to_world(self, points_body: np.ndarray) -> np.ndarray:
        return np.asarray(points_body, dtype=np.float64) @ self.rotation.T + self.position_m

    def compose(self, child: Pose) -> Pose:
        """This pose followed by a child pose given in this body's frame."""
        R = self.rotation @ child.rotation
        p = self.to_world(child.position_m)
        r, pi, y = rpy_from_rotation(R)
        return Pose(float(p[0]), float(p[1]), float(p[2]), r, pi, y)
