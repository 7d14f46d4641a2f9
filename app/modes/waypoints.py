"""Visual waypoints (the paper's driving mode 2): the operator clicks the ground in the
panorama or the view; each click is back-projected to the world through the camera on
flat ground (tracking/ground.py) and driven through in order.

A waypoint is kept in the map frame (odometry corrected by scan matching) with a
covariance. A far click is poorly known along its range (the error grows as range^2 /
camera height). With `refine` (off by default: measured, it made the stop worse, see the
README) each click also starts a small template tracker on the ground at the clicked
pixel (the servo tracker, reused);
every frame it still tracks, the point is back-projected again from the vehicle's new
pose, gated at chi^2's 99 % (tracking/ground.py refine_ground_point). The closer the
vehicle, the better the measurement, so the vehicle should stop where the operator
pointed even when the ground under the click was not level or the wheels slipped.
Odometry drift is carried as growth of the covariance, so a fresh close measurement
wins over the stale far click. (Measured in `make waypoints`: see the README.)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from app.modes import ModeOutput, view_towards
from app.nav.follow import FollowParams, guard_command, hover_follow, pure_pursuit
from drivers.base import STOP, Telemetry
from drivers.camera import Frame
from tracking.frames import Pose
from tracking.ground import (
    GroundPointError,
    ground_direction,
    ground_point,
    ground_z_under,
    refine_ground_point,
)
from tracking.omnicam import Camera, ViewBank, ViewLUT, VirtualView
from tracking.template import TemplateTracker, TrackerParams

GROUND_TRACKER = TrackerParams(
    template_px=32,
    recover_for_s=1.0,
    wide_search_for_s=0.5,
    min_correlation=0.6,
    max_residual=2.0,
    max_growth=0.1,
    max_aspect_change=0.1,
)


@dataclass(frozen=True)
class WaypointParams:
    max_range_m: float = 15.0
    click_sigma_rad: float = math.radians(0.35)  # about one panorama pixel
    track_sigma_rad: float = math.radians(0.3)
    odometry_error_per_m: float = 0.05  # dead reckoning's error (m) per metre driven, 1 sigma
    # off by default: measured (make waypoints) it moved the stop further from the click
    # (median 0.13 -> 0.33 m on flat ground): the ground tracker drifts on the texture
    refine: bool = False
    box_px: int = 31  # the ground template's side in the view, at most
    max_trackers: int = 6
    lost_after_s: float = 1.0  # a ground tracker not tracking this long is dropped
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
    tracker: TemplateTracker
    last_tracked_s: float


class WaypointMode:
    """Waypoints in order; one ground tracker per waypoint refines it while it can."""

    def __init__(
        self,
        camera: Camera,
        bank: ViewBank,
        air: bool,
        camera_height_m: float = 0.6,
        params: WaypointParams = WaypointParams(),
    ) -> None:
        self.camera = camera
        self.bank = bank
        self.air = air
        self.camera_height_m = camera_height_m
        self.params = params
        self._points: list[Waypoint] = []
        self._refiners: dict[int, _Refiner] = {}
        self._count = 0
        self._last_pose: Pose | None = None
        self.altitude_m: float | None = None  # the quadrotor holds the altitude of the start

    # ------------------------------------------------------------- points
    @property
    def waypoints(self) -> tuple[Waypoint, ...]:
        return tuple(self._points)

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
        if p.refine and frame is not None and len(self._refiners) < p.max_trackers:
            refiner = self._start_tracker(azimuth_rad, elevation_rad, pose, frame)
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

    def _start_tracker(self, az: float, el: float, pose: Pose, frame: Frame) -> _Refiner | None:
        view = view_towards(az, el)
        lut = ViewLUT.build(self.camera, view)
        cx, cy = view.direction_to_pixel_fast(az, el)
        # the box stays below the horizon: the sky and far walls above a far ground point
        # move differently from it as the vehicle drives
        horizon_rows = self._rows_to_horizon(view, pose, cx, cy)
        half_w = self.params.box_px // 2
        half_h = int(min(half_w, horizon_rows - 2))
        if half_h < 4:
            return None
        box = (cx - half_w, cy - half_h, 2 * half_w, 2 * half_h)
        tracker = TemplateTracker(self.camera, GROUND_TRACKER, self.bank)
        try:
            tracker.start(frame.image, lut, box, frame.stamp_s)
        except ValueError:  # too near the view's edge, or outside the mirror
            return None
        return _Refiner(tracker, frame.stamp_s)

    def _rows_to_horizon(self, view: VirtualView, pose: Pose, cx: float, cy: float) -> float:
        """View rows from (cx, cy) up to where its column meets the level horizon."""
        rows = np.arange(int(cy), -1, -1, dtype=np.float64)
        rays = view.pixel_to_ray(np.stack([np.full_like(rows, cx), rows], axis=-1))
        up = (rays @ pose.rotation.T)[:, 2]  # world z of each ray
        above = np.flatnonzero(up > -math.sin(math.radians(0.5)))
        return float(cy - rows[above[0]]) if len(above) else float(cy)

    # ------------------------------------------------------------- each frame
    def observe(self, frame: Frame | None, telemetry: Telemetry) -> None:
        """Grow uncertainty by the distance driven; refine tracked waypoints.

        Slip is mostly a bias (a wrong wheel radius, a turn that skids one way), so the
        odometry error grows in proportion to the distance, not its square root."""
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
        if frame is None or not self._refiners:
            return
        gz = self.ground_z(pose)
        for i, w in enumerate(self._points):
            r = self._refiners.get(w.number)
            if r is None:
                continue
            st = r.tracker.update(frame.image, frame.stamp_s, telemetry.yaw_rate_rad_s)
            if not st.tracking:
                if frame.stamp_s - r.last_tracked_s > self.params.lost_after_s:
                    del self._refiners[w.number]
                    self._points[i] = replace(w, tracking=False)
                continue
            r.last_tracked_s = frame.stamp_s
            try:
                gp = ground_point(
                    pose,
                    st.azimuth_rad,
                    st.elevation_rad,
                    gz,
                    self.params.max_range_m * 1.5,
                    self.params.track_sigma_rad,
                )
            except GroundPointError:
                continue
            fused = refine_ground_point(w.xy_m, w.cov_m2, gp.xy_m, gp.cov_m2)
            if fused is not None and fused[0] is not w.xy_m:  # the measurement was kept
                self._points[i] = replace(
                    w, xy_m=fused[0], cov_m2=fused[1], refinements=w.refinements + 1, driven_m=0.0
                )

    def command(self, telemetry: Telemetry, speed_limit_m_s: float) -> ModeOutput:
        """Drive to the first waypoint, passing the intermediate ones without stopping;
        stop on the last (the quadrotor keeps holding its altitude)."""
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

    def direction_of(self, waypoint: Waypoint, pose: Pose) -> tuple[float, float]:
        """Where a waypoint is seen now (vehicle frame, rad): for drawing it."""
        return ground_direction(pose, waypoint.xy_m, self.ground_z(pose))
