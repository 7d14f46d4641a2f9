"""Map mode (the paper's driving mode 3): the operator clicks a goal on the map; the
vehicle gets there around what its range sensor finds.

Each cycle: the cost map (footprint inflated, a soft margin, the operator's risk and
keep-out areas) follows the localiser's grid (app/session/localiser.py), D* Lite
repairs its plan from the vehicle's cell, and the follower drives it. Everything here
is in the map frame: the goal, the plan, and the pose the mode is given.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from app.modes.base import Applied, Cycle, IntentContext, IntentRefused, ModeOutput, ModeServices
from app.nav.follow import FollowParams, guard_command, hover_follow, pure_pursuit
from app.nav.grid import BLOCKED, Inflation, cost_map
from app.nav.planner import DStarLite
from app.session.intents import MapClick
from app.session.localiser import Localiser
from drivers.base import STOP
from tracking.frames import Pose


@dataclass(frozen=True)
class MapParams:
    inflation: Inflation = Inflation()
    # a short lookahead: pure pursuit cuts the corners of the planned path by about it
    follow: FollowParams = FollowParams(arrive_m=0.1, lookahead_m=0.4)
    escape_m: float = 1.0  # a start inside the inflated zone plans from a free cell this near
    max_scan_age_s: float = 1.0  # driving on a map no longer being updated is driving blind


@dataclass(frozen=True, eq=False)
class MapView:
    """The map mode for a snapshot: the goal and the planned path (map frame, m)."""

    goal_xy_m: np.ndarray | None = field(repr=False)
    path_xy_m: np.ndarray = field(repr=False)


class MapMode:
    """The goal and the plan on the localiser's map; state that lives across cycles."""

    name: ClassVar[str] = "map"
    intents: ClassVar[tuple[type, ...]] = (MapClick,)

    def __init__(self, air: bool, localiser: Localiser, params: MapParams = MapParams()) -> None:
        self.air = air
        self.localiser = localiser
        self.params = params
        self.goal_xy_m: np.ndarray | None = None
        self.planner: DStarLite | None = None
        self.path_xy_m: np.ndarray = np.zeros((0, 2))
        self.plan_s: list[float] = []  # time of each replanning, s
        self._cost: np.ndarray | None = None
        self._cost_revision = -1
        self.altitude_m: float | None = None

    @classmethod
    def build(cls, services: ModeServices) -> MapMode:
        params = services.params.get(cls.name) or MapParams()
        return cls(services.air, services.localiser, params)

    @property
    def grid(self):
        return self.localiser.grid

    # --------------------------------------------------------------- operator
    def apply(self, intent: MapClick, ctx: IntentContext) -> Applied:
        xy = (intent.x_m, intent.y_m)
        try:
            self.set_goal(xy)
        except ValueError as exc:
            raise IntentRefused(f"goal refused: {exc}") from exc
        return Applied(f"goal set at ({xy[0]:.1f}, {xy[1]:.1f}) m")

    def set_goal(self, xy_m) -> None:
        """A goal in the map frame (m); ValueError when it cannot be one."""
        xy = np.asarray(xy_m, dtype=np.float64).reshape(2)
        grid = self.grid
        if grid is None or self.localiser.scans_seen == 0:
            raise ValueError("no range scans from this vehicle: the map mode needs a range sensor")
        if not np.all(np.isfinite(xy)) or not grid.spec.inside(grid.spec.cell_of(xy)):
            raise ValueError("the goal is outside the map")
        cell = grid.spec.cell_of(xy)
        if grid.keep_out[cell]:
            raise ValueError("the goal is inside a keep-out area")
        if self.cost()[cell] == BLOCKED:
            raise ValueError("the goal is on or too near an obstacle")
        self.goal_xy_m = xy
        self.planner = None
        self.altitude_m = None

    def clear(self) -> None:
        self.goal_xy_m, self.planner = None, None
        self.path_xy_m = np.zeros((0, 2))

    def cost(self) -> np.ndarray:
        """The cost map of the localiser's grid now (rebuilt when the grid changed)."""
        if self._cost is None or self._cost_revision != self.localiser.revision:
            g = self.grid
            self._cost = cost_map(
                g.occupied, g.spec.resolution_m, self.params.inflation, g.risk, g.keep_out
            )
            self._cost_revision = self.localiser.revision
        return self._cost

    def observe(self, cycle: Cycle) -> None:
        pass  # the localiser takes the scans; the plan is repaired when driving

    def view(self, pose: Pose) -> MapView:
        return MapView(
            None if self.goal_xy_m is None else self.goal_xy_m.copy(), self.path_xy_m.copy()
        )

    # --------------------------------------------------------------- driving
    def command(self, cycle: Cycle) -> ModeOutput:
        """Follow the plan to the goal; the telemetry's pose is in the map frame."""
        telemetry, speed_limit_m_s = cycle.telemetry, cycle.speed_limit_m_s
        if self.goal_xy_m is None or self.grid is None:
            return ModeOutput(STOP, "no goal", True)
        if telemetry.stamp_s - self.localiser.last_scan_stamp_s > self.params.max_scan_age_s:
            return ModeOutput(STOP, "stopped: no fresh range scan", False)
        pose = telemetry.pose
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
