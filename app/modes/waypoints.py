"""Visual waypoints (the paper's driving mode 2): the operator clicks the ground in the
panorama or the view; each click is back-projected to the world through the camera on
flat ground (tracking/ground.py) and driven through in order.

A waypoint is kept in the map frame (odometry corrected by scan matching) with a
covariance. A far click is poorly known along its range (the error grows as range^2 /
camera height), and the wheels slip on the way. With `refine` the ground around the
click is resampled from the click's own image onto a grid on the ground
(tracking/ground_patch.py); every frame the same ground is resampled about the
waypoint's estimate from the vehicle's new pose and the click's patch is found in it by
normalised correlation. Where it is found is a new measurement of the clicked point,
relative to the vehicle now, gated at chi^2's 99 % (refine_ground_point): the closer the
vehicle, the better the measurement, so the vehicle stops where the operator pointed
even when the wheels slipped. The reference is always the click's image, so errors do
not accumulate. Odometry drift is carried as growth of the covariance, so a fresh close
measurement wins over the stale far click. (Measured in `make waypoints`: see docs/navigation.md.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import ClassVar

import numpy as np

from app.modes.base import Applied, Cycle, IntentContext, IntentRefused, ModeOutput, ModeServices
from app.nav.follow import FollowParams, guard_command, hover_follow, pure_pursuit
from app.session.intents import AddWaypoint, MapClick
from drivers.base import STOP
from drivers.cameras.source import Frame
from tracking.cameras import Camera
from tracking.errors import GroundPointError
from tracking.frames import Pose
from tracking.ground.patch import (
    GroundGrid,
    blur_along,
    find_patch,
    footprint_along_m,
    sample_ground,
)
from tracking.ground.point import (
    ground_direction,
    ground_point,
    ground_z_under,
    refine_ground_point,
)

LEVEL_TAU_S = 1.0  # smoothing of the ground level: a washboard's wave passes in under that


@dataclass(frozen=True)
class WaypointParams:
    max_range_m: float = 15.0
    click_sigma_rad: float = math.radians(0.35)  # about one panorama pixel
    match_sigma_rad: float = math.radians(0.3)  # of a direction found by the ground match
    odometry_error_per_m: float = 0.05  # dead reckoning's error (m) per metre driven, 1 sigma
    refine: bool = True
    cell_m: float = 0.02  # the ground grid's cell
    template_half_m: float = 0.5  # the clicked ground patch: 1 m square
    search_m: tuple[float, float] = (0.15, 0.5)  # searched about the estimate: 3 sigma, clamped
    min_score: float = 0.6  # normalised correlation of a match
    max_refined: int = 6  # waypoints refined at once
    lost_after_s: float = 1.0  # not found again this long: shown untracked (still searched)
    footprint_m: float = 0.35  # the ground vehicle's half width and nose, from its centre
    stop_m: float = 0.25  # a scan return this close before the nose stops the drive
    follow: FollowParams = FollowParams()


@dataclass(frozen=True, eq=False)
class Waypoint:
    """One clicked ground point: its estimate in the odometry frame (m) and covariance
    (m^2), where the click first put it, and how often it was refined since."""

    number: int
    xy_m: np.ndarray = field(repr=False)
    cov_m2: np.ndarray = field(repr=False)
    clicked_xy_m: np.ndarray = field(repr=False)
    range_at_click_m: float
    refinements: int = 0
    tracking: bool = False
    driven_m: float = 0.0  # since the estimate was last measured: its odometry error grows

    @property
    def sigma_m(self) -> float:
        """The larger 1-sigma axis of the position uncertainty, m."""
        return float(math.sqrt(max(np.linalg.eigvalsh(self.cov_m2))))


@dataclass
class _Refiner:
    template: np.ndarray  # the click's ground patch, as the click's image saw it
    grid: GroundGrid  # where it lies
    click_footprint_m: float  # ground one pixel covered along the range at the click
    last_found_s: float


@dataclass(frozen=True, eq=False)
class WaypointMark:
    """A waypoint for a snapshot: where it is (map frame, m, 1-sigma m), whether its
    ground is being found again, and where it is seen from the vehicle now (vehicle
    frame, rad; below the horizon when it is on the ground ahead)."""

    number: int
    xy_m: np.ndarray = field(repr=False)
    sigma_m: float
    tracking: bool
    refinements: int
    azimuth_rad: float
    elevation_rad: float


@dataclass(frozen=True, eq=False)
class WaypointsView:
    """The waypoint mode for a snapshot: its waypoints in order, and the level ground's
    height (world m) they are drawn on."""

    waypoints: tuple[WaypointMark, ...]
    ground_z_m: float


class WaypointMode:
    """Waypoints in order; one ground tracker per waypoint refines it while it can."""

    name: ClassVar[str] = "waypoints"
    intents: ClassVar[tuple[type, ...]] = (AddWaypoint, MapClick)

    def __init__(
        self,
        camera: Camera,
        air: bool,
        camera_height_m: float = 0.6,
        params: WaypointParams = WaypointParams(),
    ) -> None:
        self.camera = camera
        self.air = air
        self.camera_height_m = camera_height_m
        self.params = params
        self._points: list[Waypoint] = []
        self._refiners: dict[int, _Refiner] = {}
        self._count = 0
        self._last_pose: Pose | None = None
        self.altitude_m: float | None = None  # the quadrotor holds the altitude of the start
        self._level_m: float | None = None  # smoothed ground level under the vehicle (m)
        self._level_stamp_s: float | None = None

    @classmethod
    def build(cls, services: ModeServices) -> WaypointMode:
        params = services.params.get(cls.name) or WaypointParams()
        return cls(services.camera, services.air, services.camera_height_m, params)

    # ------------------------------------------------------------- points
    @property
    def waypoints(self) -> tuple[Waypoint, ...]:
        return tuple(self._points)

    def apply(self, intent, ctx: IntentContext) -> Applied:
        """A click on the ground (AddWaypoint: back-projected from where the vehicle was
        when the clicked frame was taken; its ground tracker starts on that frame and
        catches up from the next one) or on the map (MapClick: taken as exact)."""
        if isinstance(intent, MapClick):
            try:
                wp = self.add_world((intent.x_m, intent.y_m))
            except GroundPointError as exc:
                raise IntentRefused(f"waypoint refused: {exc}") from exc
            return Applied(f"waypoint {wp.number} on the map")
        seen = ctx.seen_at(intent.frame_stamp_s)
        if seen is None:
            raise IntentRefused("waypoint ignored: the clicked frame is too old (click again)")
        pose, clicked = seen
        try:
            wp = self.add(intent.azimuth_rad, intent.elevation_rad, ctx.in_map(pose), clicked)
        except GroundPointError as exc:
            raise IntentRefused(f"waypoint refused: {exc}") from exc
        return Applied(f"waypoint {wp.number} at {wp.range_at_click_m:.1f} m")

    def view(self, pose: Pose) -> WaypointsView:
        gz = self.ground_z(pose)
        marks = []
        for w in self._points:
            az, el = ground_direction(pose, w.xy_m, gz)
            marks.append(
                WaypointMark(w.number, w.xy_m.copy(), w.sigma_m, w.tracking, w.refinements, az, el)
            )
        return WaypointsView(tuple(marks), gz)

    def ground_z(self, pose: Pose) -> float:
        """The level ground's height (world m): under the wheels, or the take-off ground."""
        return 0.0 if self.air else ground_z_under(pose, self.camera_height_m)

    def add(
        self, azimuth_rad: float, elevation_rad: float, pose: Pose, frame: Frame | None
    ) -> Waypoint:
        """A click in direction (az, el) (vehicle frame, rad) seen from `pose`; with the
        frame it was seen in, a ground tracker starts on it. GroundPointError if refused."""
        p = self.params
        gp = ground_point(
            pose, azimuth_rad, elevation_rad, self.ground_z(pose), p.max_range_m, p.click_sigma_rad
        )
        self._count += 1
        wp = Waypoint(self._count, gp.xy_m, gp.cov_m2, gp.xy_m.copy(), gp.range_m)
        self._points.append(wp)
        if p.refine and frame is not None and len(self._refiners) < p.max_refined:
            refiner = self._start_refiner(gp.xy_m, pose, frame)
            if refiner is not None:
                self._refiners[wp.number] = refiner
                self._points[-1] = replace(wp, tracking=True)
        return self._points[-1]

    def add_world(self, xy_m) -> Waypoint:
        """A waypoint given in the odometry frame (a click on the map), taken as exact."""
        xy = np.asarray(xy_m, dtype=np.float64).reshape(2)
        if not np.all(np.isfinite(xy)):
            raise GroundPointError("the map point must be finite")
        self._count += 1
        wp = Waypoint(self._count, xy.copy(), np.eye(2) * 1e-4, xy.copy(), math.nan)
        self._points.append(wp)
        return wp

    def clear(self) -> None:
        self._points.clear()
        self._refiners.clear()
        self.altitude_m = None

    def _start_refiner(self, xy_m: np.ndarray, pose: Pose, frame: Frame) -> _Refiner | None:
        p = self.params
        along = xy_m - pose.position_m[:2]
        along = along / max(float(np.hypot(*along)), 1e-9)
        grid = GroundGrid(xy_m.copy(), along, round(p.template_half_m / p.cell_m), p.cell_m)
        gz = self.ground_z(pose)
        template = sample_ground(frame.image, self.camera, pose, gz, grid)
        if template is None or float(template.std()) < 1.0:  # not all seen, or featureless
            return None
        fp = footprint_along_m(pose, xy_m, gz, self.camera.nominal_pixel_angle_rad())
        return _Refiner(template, grid, fp, frame.stamp_s)

    def _find_again(self, r: _Refiner, w: Waypoint, image: np.ndarray, pose: Pose):
        """The clicked ground found about the waypoint's estimate in a new image: its world
        xy (m), or None when it is not fully in view or not found."""
        p = self.params
        if not pose.z_m - self._level_m > 0:  # landed, or the camera is not above the ground
            return None
        margin_m = min(max(3.0 * w.sigma_m, p.search_m[0]), p.search_m[1])
        margin = round(margin_m / p.cell_m)
        grid = r.grid.moved(w.xy_m, r.grid.half_cells + margin)
        gz = self._level_m
        search = sample_ground(image, self.camera, pose, gz, grid)
        if search is None:
            return None
        # the far click saw the ground smeared along the range: smear the nearer view alike
        fp = footprint_along_m(pose, w.xy_m, gz, self.camera.nominal_pixel_angle_rad())
        smear = math.sqrt(max(r.click_footprint_m**2 - fp**2, 0.0))
        search = blur_along(search, 0.4 * smear / p.cell_m)
        offset, score = find_patch(r.template, search)
        if score < p.min_score or np.max(np.abs(offset)) > margin - 1:  # weak, or at the edge
            return None
        return grid.to_world(offset)

    # ------------------------------------------------------------- each frame
    def observe(self, cycle: Cycle) -> None:
        """Grow uncertainty by the distance driven; refine tracked waypoints.

        Slip is mostly a bias (a wrong wheel radius, a turn that skids one way), so the
        odometry error grows in proportion to the distance, not its square root."""
        frame, telemetry = cycle.frame, cycle.telemetry
        pose = telemetry.pose
        if self._last_pose is not None and self._points:
            moved = math.hypot(pose.x_m - self._last_pose.x_m, pose.y_m - self._last_pose.y_m)
            k = self.params.odometry_error_per_m
            grown = []
            for w in self._points:
                d = w.driven_m + moved
                var = (k * d) ** 2 - (k * w.driven_m) ** 2
                grown.append(replace(w, cov_m2=w.cov_m2 + np.eye(2) * var, driven_m=d))
            self._points = grown
        self._last_pose = pose
        # the ground level the refinement assumes: the ground under the vehicle, smoothed.
        # Its own bounce on rough ground would move a far point along its range (at 8 m,
        # 5 cm of level is 0.6 m), while near the point the ground under the vehicle is
        # the best guess of the ground under the point
        z = self.ground_z(pose)
        if self._level_m is None or self._level_stamp_s is None:
            self._level_m = z
        else:
            a = 1.0 - math.exp(-max(telemetry.stamp_s - self._level_stamp_s, 0.0) / LEVEL_TAU_S)
            self._level_m += a * (z - self._level_m)
        self._level_stamp_s = telemetry.stamp_s
        if frame is None or not self._refiners:
            return
        for i, w in enumerate(self._points):
            r = self._refiners.get(w.number)
            if r is None:
                continue
            xy = self._find_again(r, w, frame.image, pose)
            if xy is None:
                seen = frame.stamp_s - r.last_found_s <= self.params.lost_after_s
                if w.tracking != seen:
                    self._points[i] = replace(w, tracking=seen)
                continue
            r.last_found_s = frame.stamp_s
            if not w.tracking:
                w = self._points[i] = replace(w, tracking=True)
            gz = self._level_m
            try:
                az, el = ground_direction(pose, xy, gz)
                gp = ground_point(
                    pose, az, el, gz, self.params.max_range_m * 1.5, self.params.match_sigma_rad
                )
            except GroundPointError:
                continue
            # the click's patch is only as sharp along its range as the click's pixel was
            # there: a match finds its place along that axis to about half a pixel
            along = r.grid.along
            cov = gp.cov_m2 + np.outer(along, along) * (0.5 * r.click_footprint_m) ** 2
            fused = refine_ground_point(w.xy_m, w.cov_m2, gp.xy_m, cov)
            if fused is not None and fused[0] is not w.xy_m:  # the measurement was kept
                self._points[i] = replace(
                    w, xy_m=fused[0], cov_m2=fused[1], refinements=w.refinements + 1, driven_m=0.0
                )

    def command(self, cycle: Cycle) -> ModeOutput:
        """Drive to the first waypoint, passing the intermediate ones without stopping;
        stop on the last (the quadrotor keeps holding its altitude)."""
        telemetry, speed_limit_m_s = cycle.telemetry, cycle.speed_limit_m_s
        pose = telemetry.pose
        if self.air and self.altitude_m is None:
            self.altitude_m = pose.z_m
        f = self.params.follow
        reached = []
        while self._points:
            path = np.array([w.xy_m for w in self._points])
            then_m = float(np.hypot(*np.diff(path, axis=0).T).sum()) if len(path) > 1 else 0.0
            if self.air:
                out = hover_follow(pose, path[:1], speed_limit_m_s, self.altitude_m, f)
            else:
                out = pure_pursuit(pose, path[:1], speed_limit_m_s, f, then_m)
            if not out.done:
                n = len(self._points)
                status = f"to waypoint {self._points[0].number}: {out.remaining_m:.1f} m"
                cmd = out.command
                if not self.air:
                    p = self.params
                    cmd, ahead = guard_command(cmd, telemetry.scan, p.footprint_m, p.stop_m)
                    if cmd is not out.command:
                        status = f"stopped: obstacle {ahead:.2f} m ahead"
                return ModeOutput(cmd, status + (f", {n - 1} after" if n > 1 else ""), False)
            w = self._points.pop(0)
            self._refiners.pop(w.number, None)
            reached.append(w.number)
        hold = STOP if not self.air else out.command
        return ModeOutput(hold, "arrived" if reached else "no waypoints", True)
