"""Map mode (the paper's driving mode 3): the operator clicks a goal on the map; the
vehicle gets there around what its range sensor finds.

Each cycle: the latest scan goes into the occupancy grid at the vehicle's map pose, the
cost map (footprint inflated, a soft margin, the operator's risk and keep-out areas) is
rebuilt, D* Lite repairs its plan from the vehicle's cell, and the follower drives it.
Dead reckoning drifts; the map pose is the odometry pose corrected by matching each
scan against the map (app/nav/scan_match.py), so the map and the goal stay put while
the wheels slip. The map frame is the odometry frame at the start.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from app.modes import ModeOutput
from app.nav.follow import FollowParams, guard_command, hover_follow, pure_pursuit
from app.nav.grid import BLOCKED, GridSpec, Inflation, OccupancyGrid, cost_map, scan_in_world
from app.nav.planner import DStarLite
from app.nav.scan_match import MatchParams, compose, inverse, likelihood_field, match_scan
from drivers.base import STOP, RangeScan, Telemetry
from tracking.frames import Pose


@dataclass(frozen=True)
class MapParams:
    size_m: float = 30.0
    resolution_m: float = 0.15  # 200 x 200 cells
    centre_m: tuple[float, float] | None = None  # None: where the vehicle starts
    inflation: Inflation = Inflation()
    # a short lookahead: pure pursuit cuts the corners of the planned path by about it
    follow: FollowParams = FollowParams(arrive_m=0.1, lookahead_m=0.4)
    scan_match: bool = True
    match: MatchParams = MatchParams()
    match_every: int = 1  # scans between matches
    min_scans_to_match: int = 5
    escape_m: float = 1.0  # a start inside the inflated zone plans from a free cell this near
    max_scan_age_s: float = 1.0  # driving on a map no longer being updated is driving blind


class MapMode:
    """The map, the goal, the plan; state that lives across cycles."""

    def __init__(self, air: bool, params: MapParams = MapParams()) -> None:
        self.air = air
        self.params = params
        self.grid: OccupancyGrid | None = None
        self.goal_xy_m: np.ndarray | None = None
        self.planner: DStarLite | None = None
        self.correction = (0.0, 0.0, 0.0)  # map <- odometry
        self.path_xy_m: np.ndarray = np.zeros((0, 2))
        self.plan_s: list[float] = []  # time of each replanning, s
        self.matches = 0
        self._last_scan_stamp = -math.inf
        self._scans_seen = 0
        self._cost: np.ndarray | None = None
        self.altitude_m: float | None = None

    # --------------------------------------------------------------- frames
    def map_pose(self, odometry_pose: Pose) -> Pose:
        """The vehicle in the map frame: the odometry pose, corrected."""
        o = odometry_pose
        x, y, yaw = compose(self.correction, (o.x_m, o.y_m, o.yaw_rad))
        return Pose(x, y, o.z_m, o.roll_rad, o.pitch_rad, yaw)

    def observe(self, telemetry: Telemetry) -> None:
        """Take the telemetry's scan into the map (once per scan)."""
        scan = telemetry.scan
        if self.grid is None:
            p = self.params
            centre = p.centre_m or (telemetry.pose.x_m, telemetry.pose.y_m)
            spec = GridSpec.around(centre, p.size_m, p.resolution_m)
            self.grid = OccupancyGrid(spec)
        if scan is None or scan.stamp_s <= self._last_scan_stamp:
            return
        self._last_scan_stamp = scan.stamp_s
        self._scans_seen += 1
        pose = self.map_pose(telemetry.pose)
        p = self.params
        if (
            p.scan_match
            and self.grid.scans >= p.min_scans_to_match
            and self._scans_seen % p.match_every == 0
        ):
            pose = self._match(scan, pose, telemetry.pose)
        s = scan_in_world(
            pose.x_m, pose.y_m, pose.yaw_rad, scan.angles_rad, scan.ranges_m, scan.max_range_m
        )
        self.grid.integrate(s)
        self._cost = None

    def _match(self, scan: RangeScan, pose: Pose, odometry: Pose) -> Pose:
        hit = np.isfinite(scan.ranges_m) & (scan.ranges_m < scan.max_range_m)
        a, r = scan.angles_rad[hit], scan.ranges_m[hit]
        pts = np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
        g = self.grid
        field = likelihood_field(g.occupied, g.spec.resolution_m, self.params.match.sigma_m)
        best, _, moved = match_scan(
            field, g.spec, (pose.x_m, pose.y_m, pose.yaw_rad), pts, self.params.match
        )
        if not moved:
            return pose
        self.matches += 1
        self.correction = compose(best, inverse((odometry.x_m, odometry.y_m, odometry.yaw_rad)))
        return self.map_pose(odometry)

    # --------------------------------------------------------------- operator
    def set_goal(self, xy_m) -> None:
        """A goal in the map frame (m); ValueError when it cannot be one."""
        xy = np.asarray(xy_m, dtype=np.float64).reshape(2)
        if self.grid is None or self._scans_seen == 0:
            raise ValueError("no range scans from this vehicle: the map mode needs a range sensor")
        if not np.all(np.isfinite(xy)) or not self.grid.spec.inside(self.grid.spec.cell_of(xy)):
            raise ValueError("the goal is outside the map")
        cell = self.grid.spec.cell_of(xy)
        if self.grid.keep_out[cell]:
            raise ValueError("the goal is inside a keep-out area")
        if self.cost()[cell] == BLOCKED:
            raise ValueError("the goal is on or too near an obstacle")
        self.goal_xy_m = xy
        self.planner = None
        self.altitude_m = None

    def clear_goal(self) -> None:
        self.goal_xy_m, self.planner = None, None
        self.path_xy_m = np.zeros((0, 2))

    def paint(self, kind: str, a_m, b_m) -> int:
        if self.grid is None:
            raise ValueError("no map yet")
        n = self.grid.paint(kind, a_m, b_m)
        self._cost = None
        return n

    def cost(self) -> np.ndarray:
        if self._cost is None:
            g = self.grid
            self._cost = cost_map(
                g.occupied, g.spec.resolution_m, self.params.inflation, g.risk, g.keep_out
            )
        return self._cost

    # --------------------------------------------------------------- driving
    def command(self, telemetry: Telemetry, speed_limit_m_s: float) -> ModeOutput:
        if self.goal_xy_m is None or self.grid is None:
            return ModeOutput(STOP, "no goal", True)
        if telemetry.stamp_s - self._last_scan_stamp > self.params.max_scan_age_s:
            return ModeOutput(STOP, "stopped: no fresh range scan", False)
        pose = self.map_pose(telemetry.pose)
        if self.air and self.altitude_m is None:
            self.altitude_m = pose.z_m
        spec = self.grid.spec
        cost = self.cost()
        goal_cell = spec.cell_of(self.goal_xy_m)
        if cost[goal_cell] == BLOCKED:
            return ModeOutput(STOP, "stopped: the goal is blocked", True)
        here = np.array([pose.x_m, pose.y_m])
        start = self._free_start(cost, spec.cell_of(here))
        if start is None:
            return ModeOutput(STOP, "stopped: boxed in by obstacles", False)
        t0 = time.perf_counter()
        if self.planner is None:
            self.planner = DStarLite(cost, start, goal_cell)
        else:
            self.planner.update_costs(cost)
            self.planner.move_to(start)
        plan = self.planner.plan()
        self.plan_s.append(time.perf_counter() - t0)
        if len(self.plan_s) > 5000:
            del self.plan_s[:2500]
        if not plan.found:
            self.path_xy_m = np.zeros((0, 2))
            return ModeOutput(STOP, "stopped: no way to the goal", False)
        pts = np.array([spec.centre_of(c) for c in plan.cells[1:-1]]).reshape(-1, 2)
        path = np.vstack([here, pts, self.goal_xy_m])
        self.path_xy_m = path
        f = self.params.follow
        level = Pose(pose.x_m, pose.y_m, pose.z_m, 0.0, 0.0, pose.yaw_rad)
        if self.air:
            out = hover_follow(level, path, speed_limit_m_s, self.altitude_m, f)
        else:
            out = pure_pursuit(level, path, speed_limit_m_s, f)
        if out.done:
            return ModeOutput(out.command if self.air else STOP, "arrived", True)
        status = f"to the goal: {out.remaining_m:.1f} m"
        cmd = out.command
        if not self.air:  # the last line of defence: what the map does not have yet
            g = self.params.inflation
            cmd, ahead = guard_command(cmd, telemetry.scan, g.radius_m - 0.1, 0.15)
            if cmd is not out.command:
                status = f"waiting: obstacle {ahead:.2f} m ahead"
        return ModeOutput(cmd, status, False)

    def _free_start(self, cost: np.ndarray, cell) -> tuple[int, int] | None:
        spec = self.grid.spec
        if not spec.inside(cell):
            return None
        if cost[cell] != BLOCKED:
            return cell
        # the nearest free cell within escape_m (the first in row order among equals)
        k = int(math.ceil(self.params.escape_m / spec.resolution_m))
        r0, c0 = max(0, cell[0] - k), max(0, cell[1] - k)
        free = np.argwhere(cost[r0 : cell[0] + k + 1, c0 : cell[1] + k + 1] != BLOCKED)
        if len(free) == 0:
            return None
        free += (r0, c0)
        r, c = free[np.argmin(((free - cell) ** 2).sum(axis=1))]
        return int(r), int(c)
