"""Flat-ground geometry: a direction seen from the vehicle <-> a point on the ground.

Frames of shared/specs/omni-sequence.md: directions are in the vehicle frame (x forward,
y left, z up, origin at the camera's viewpoint); the world is z up. The ground is taken
as the level plane z = ground_z_m under the vehicle, so a pitched or rolled vehicle's
rays are first turned into the world by its attitude: a nose-down pitch does not throw a
clicked point far away.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tracking.errors import GroundPointError
from tracking.frames import Pose, direction_to_ray, ray_to_direction

MIN_DEPRESSION_RAD = math.radians(0.5)  # rays flatter than this meet the ground nowhere useful


@dataclass(frozen=True, eq=False)
class GroundPoint:
    """Where a ray meets the ground, with how well the ray's angle pins it down.

    xy_m: world (m). range_m: horizontal distance from the camera (m). cov_m2: 2x2 world
    covariance (m^2) of xy_m for an angular error of `angle_sigma_rad` on the ray; the
    along-range term grows as range^2 / height, which is why far clicks need refining.
    """

    xy_m: np.ndarray = field(repr=False)
    range_m: float
    cov_m2: np.ndarray = field(repr=False)


def along_range_m_per_rad(height_m: float, depression_rad: float) -> float:
    """How far (m) a ground point moves along its range per radian of depression of the
    ray to it: range = height / tan(depression), so height / sin(depression)^2."""
    return height_m / math.sin(depression_rad) ** 2


def ground_z_under(pose: Pose, camera_height_m: float) -> float:
    """World height (m) of the ground under a ground vehicle whose camera sits
    camera_height_m above its wheels' plane (the vehicle frame's z axis)."""
    return float(pose.z_m - camera_height_m * pose.rotation[2, 2])


def ground_point(
    pose: Pose,
    azimuth_rad: float,
    elevation_rad: float,
    ground_z_m: float,
    max_range_m: float = 15.0,
    angle_sigma_rad: float = math.radians(0.2),
) -> GroundPoint:
    """Back-project a vehicle-frame direction onto the level ground z = ground_z_m.

    pose: the vehicle frame (camera viewpoint) in the world when the direction was seen.
    Raises GroundPointError for a direction at or above the horizon, or one that meets
    the ground beyond max_range_m (horizontal, m).
    """
    if not (math.isfinite(azimuth_rad) and math.isfinite(elevation_rad)):
        raise GroundPointError("the direction must be finite")
    height = pose.z_m - ground_z_m
    if not height > 0:
        raise GroundPointError(f"the camera is not above the ground (height {height:.2f} m)")
    ray = pose.rotation @ direction_to_ray(azimuth_rad, elevation_rad)
    depression = -math.asin(max(-1.0, min(1.0, float(ray[2]))))
    if depression < MIN_DEPRESSION_RAD:
        raise GroundPointError(
            f"the point is above the horizon (it is {math.degrees(-depression):+.1f} deg "
            "from level): click on the ground"
        )
    t = height / -float(ray[2])
    p = pose.position_m + t * ray
    horizontal = p[:2] - pose.position_m[:2]
    rng = float(np.hypot(*horizontal))
    if rng > max_range_m:
        raise GroundPointError(
            f"the point is {rng:.1f} m away, beyond the {max_range_m:.0f} m waypoint range"
        )
    # error propagation: along the range r = h / tan(d) moves by h / sin(d)^2 per radian of
    # depression; across it by the slant distance per radian of bearing
    along = along_range_m_per_rad(height, depression) * angle_sigma_rad
    across = max(t * angle_sigma_rad, 1e-4)
    u = horizontal / rng if rng > 1e-9 else np.array([1.0, 0.0])
    basis = np.array([u, [-u[1], u[0]]]).T
    cov = basis @ np.diag([along**2 + 1e-8, across**2]) @ basis.T
    return GroundPoint(p[:2].copy(), rng, cov)


def ground_direction(pose: Pose, xy_m: np.ndarray, ground_z_m: float) -> tuple[float, float]:
    """(azimuth, elevation) in radians, vehicle frame, of the ground point xy_m (world)."""
    q = np.array([float(xy_m[0]), float(xy_m[1]), ground_z_m])
    az, el = ray_to_direction(pose.to_body(q))
    return float(az), float(el)


CHI2_2DOF_99 = 9.21


def refine_ground_point(
    mean_m: np.ndarray,
    cov_m2: np.ndarray,
    meas_m: np.ndarray,
    meas_cov_m2: np.ndarray,
    precision_gain: float = 2.0,
) -> tuple[np.ndarray, np.ndarray] | None:
    """A new measurement of a ground point (world xy, m) against its estimate.

    Returns the new (mean, covariance), or None when the measurement is not the same
    point (beyond the 99 % gate of chi^2 with 2 degrees of freedom: a tracker that slid
    onto something else must not move a waypoint). Successive measurements by one
    tracker share its errors, so they are not averaged as if independent (that makes the
    estimate overconfident in a bias): the more precise of the two is kept, which is the
    newer one as the vehicle closes in, since precision grows as range^-2. A measurement
    replaces the estimate only when its variance (trace) is under 1 / precision_gain of
    the estimate's: one about as good would swap one error for another, and at long
    range a wrong match can be that good.
    """
    innovation = meas_m - mean_m
    d2 = float(innovation @ np.linalg.solve(cov_m2 + meas_cov_m2, innovation))
    if d2 > CHI2_2DOF_99:
        return None
    if np.trace(meas_cov_m2) * precision_gain < np.trace(cov_m2):
        return meas_m.copy(), meas_cov_m2.copy()
    return mean_m, cov_m2
