"""Frames and angles, written once (shared/specs/omni-sequence.md).

- Vehicle frame: x forward, y left, z up (REP-103); origin at the camera's single
  viewpoint. World frame: z up.
- Rotation world <- vehicle = Rz(yaw) . Ry(pitch) . Rx(roll), REP-103 signs: positive
  pitch is nose down, positive yaw turns left.
- A direction (azimuth a, elevation e), radians, azimuth from +x toward +y (to the left
  is positive), elevation from the horizontal plane upward, is the unit ray
  (cos e cos a, cos e sin a, sin e).
- Pixel centres at integer coordinates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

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


# ------------------------------------------------------------------------ directions
TWO_PI = 2.0 * math.pi


def finite(name: str, a: np.ndarray) -> np.ndarray:
    """a, unless it holds a NaN or an infinity (ValueError naming it)."""
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (got NaN or inf)")
    return a


def direction_to_ray(azimuth_rad: Any, elevation_rad: Any) -> np.ndarray:
    """Unit rays (..., 3) in the vehicle frame for directions in radians."""
    a = finite("azimuth_rad", np.asarray(azimuth_rad, dtype=np.float64))
    e = finite("elevation_rad", np.asarray(elevation_rad, dtype=np.float64))
    ce = np.cos(e)
    return np.stack([ce * np.cos(a), ce * np.sin(a), np.sin(e)], axis=-1)


def ray_to_direction(rays: Any) -> tuple[np.ndarray, np.ndarray]:
    """(azimuth_rad in (-pi, pi], elevation_rad) of rays (..., 3); rays need not be unit."""
    r = as_rays(rays)
    az = np.arctan2(r[..., 1], r[..., 0])
    az = np.where(az <= -math.pi, az + TWO_PI, az)
    el = np.arctan2(r[..., 2], np.hypot(r[..., 0], r[..., 1]))
    return az, el


def wrap_angle(a: Any) -> np.ndarray:
    """Angle(s) wrapped to (-pi, pi]."""
    w = np.mod(np.asarray(a, dtype=np.float64) + math.pi, TWO_PI) - math.pi
    return np.where(w <= -math.pi, w + TWO_PI, w)


def wrap_angle_rad(a: float) -> float:
    """One angle wrapped to (-pi, pi], as a float (the per-frame path)."""
    w = math.remainder(a, TWO_PI)  # [-pi, pi]
    return w + TWO_PI if w <= -math.pi else w


def angle_between(rays_a: Any, rays_b: Any) -> np.ndarray:
    """Angle in radians between rays (..., 3), numerically safe near 0 and pi."""
    a = unit_rays(as_rays(rays_a))
    b = unit_rays(as_rays(rays_b))
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    return np.arctan2(cross, np.sum(a * b, axis=-1))


def as_rays(rays: Any) -> np.ndarray:
    """rays as float64 (..., 3), checked finite (ValueError otherwise)."""
    r = np.asarray(rays, dtype=np.float64)
    if r.shape[-1:] != (3,):
        raise ValueError(f"rays must have shape (..., 3), got {r.shape}")
    return finite("rays", r)


def as_pixels(pixels: Any) -> np.ndarray:
    """pixels as float64 (..., 2), checked finite (ValueError otherwise)."""
    p = np.asarray(pixels, dtype=np.float64)
    if p.shape[-1:] != (2,):
        raise ValueError(f"pixels must have shape (..., 2), got {p.shape}")
    return finite("pixels", p)


def unit_rays(r: np.ndarray) -> np.ndarray:
    """Rays (..., 3) scaled to unit length; ValueError for a zero ray."""
    n = np.linalg.norm(r, axis=-1, keepdims=True)
    if np.any(n == 0.0):
        raise ValueError("rays must not be zero vectors")
    return r / n
