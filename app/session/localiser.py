"""The map frame every mode drives in: an occupancy grid built from the range scanner,
and the vehicle's pose in it.

Dead reckoning drifts; the map pose is the odometry pose corrected by matching each scan
against the map (app/nav/scan_match.py), so that the map, a goal and clicked waypoints
stay put while the wheels slip. The map frame is the odometry frame at the start. The
operator's risk and keep-out areas are painted on the same grid. A vehicle without a
scanner keeps an empty grid and its odometry pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from app.nav.grid import GridSpec, OccupancyGrid, scan_in_world
from app.nav.scan_match import MatchParams, compose, inverse, likelihood_field, match_scan
from drivers.base import RangeScan, Telemetry
from tracking.errors import ConfigError
from tracking.frames import Pose


@dataclass(frozen=True)
class LocaliserParams:
    size_m: float = 30.0
    resolution_m: float = 0.15  # 200 x 200 cells
    centre_m: tuple[float, float] | None = None  # None: where the vehicle starts
    scan_match: bool = True
    match: MatchParams = field(default_factory=MatchParams)
    match_every: int = 1  # scans between matches
    min_scans_to_match: int = 5


@dataclass(frozen=True, eq=False)
class MapState:
    """A copy of the map for a snapshot: log-odds occupancy and the operator's areas
    (rows along y, columns along x, from origin_m), and the map <- odometry correction."""

    occupancy: np.ndarray = field(repr=False)
    risk: np.ndarray = field(repr=False)
    keep_out: np.ndarray = field(repr=False)
    origin_m: tuple[float, float]
    resolution_m: float
    scans: int


class Localiser:
    """The grid and the map <- odometry correction; state that lives across cycles."""

    def __init__(self, params: LocaliserParams = LocaliserParams()) -> None:
        self.params = params
        self.grid: OccupancyGrid | None = None
        self.correction = (0.0, 0.0, 0.0)  # map <- odometry: x, y (m), yaw (rad)
        self.matches = 0
        self.revision = 0  # counts changes of the grid (scans, paint): cost maps follow it
        self.last_scan_stamp_s = -math.inf
        self.scans_seen = 0

    def map_pose(self, odometry_pose: Pose) -> Pose:
        """The vehicle in the map frame: the odometry pose, corrected."""
        o = odometry_pose
        x, y, yaw = compose(self.correction, (o.x_m, o.y_m, o.yaw_rad))
        return Pose(x, y, o.z_m, o.roll_rad, o.pitch_rad, yaw)

    def observe(self, telemetry: Telemetry) -> None:
        """Take the telemetry's scan into the map (once per scan); odometry pose."""
        scan = telemetry.scan
        if self.grid is None:
            p = self.params
            centre = p.centre_m or (telemetry.pose.x_m, telemetry.pose.y_m)
            self.grid = OccupancyGrid(GridSpec.around(centre, p.size_m, p.resolution_m))
        if scan is None or scan.stamp_s <= self.last_scan_stamp_s:
            return
        self.last_scan_stamp_s = scan.stamp_s
        self.scans_seen += 1
        pose = self.map_pose(telemetry.pose)
        p = self.params
        if (
            p.scan_match
            and self.grid.scans >= p.min_scans_to_match
            and self.scans_seen % p.match_every == 0
        ):
            pose = self._match(scan, pose, telemetry.pose)
        s = scan_in_world(
            pose.x_m, pose.y_m, pose.yaw_rad, scan.angles_rad, scan.ranges_m, scan.max_range_m
        )
        self.grid.integrate(s)
        self.revision += 1

    def _match(self, scan: RangeScan, pose: Pose, odometry: Pose) -> Pose:
        hit = np.isfinite(scan.ranges_m) & (scan.ranges_m < scan.max_range_m)
        a, r = scan.angles_rad[hit], scan.ranges_m[hit]
        pts = np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
        g = self.grid
        field_ = likelihood_field(g.occupied, g.spec.resolution_m, self.params.match.sigma_m)
        best, _, moved = match_scan(
            field_, g.spec, (pose.x_m, pose.y_m, pose.yaw_rad), pts, self.params.match
        )
        if not moved:
            return pose
        self.matches += 1
        self.correction = compose(best, inverse((odometry.x_m, odometry.y_m, odometry.yaw_rad)))
        return self.map_pose(odometry)

    def paint(self, kind: str, a_m, b_m) -> int:
        """Paint the map rectangle between two corners (map frame, m): "risk",
        "keep-out" or "clear"; the number of cells painted. ConfigError without a map."""
        if self.grid is None:
            raise ConfigError("no map yet")
        corners = np.asarray([a_m, b_m], dtype=np.float64)
        if corners.shape != (2, 2) or not np.all(np.isfinite(corners)):
            raise ConfigError("the painted rectangle's corners must be finite map points (m)")
        n = self.grid.paint(kind, a_m, b_m)
        self.revision += 1
        return n

    def state(self) -> MapState | None:
        """A copy of the map for the snapshot, or None before the first telemetry."""
        g = self.grid
        if g is None:
            return None
        return MapState(
            g.logodds.copy(),
            g.risk.copy(),
            g.keep_out.copy(),
            g.spec.origin_m,
            g.spec.resolution_m,
            self.scans_seen,
        )
