"""The session: one control loop at the camera rate owns the vehicle.

Each cycle: read a frame, apply the operator's intents, track, compute the mode's
command, send it (a stop when there is nothing to do), publish a snapshot for the UI.
The UI never steers the vehicle. The one exception is the E-stop: `emergency_stop()`
may be called from any thread; it latches, stops the vehicle at once, and the loop
sends nothing but stops until a deliberate Resume.
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np

from app.modes import view_towards
from app.modes.map_nav import MapMode, MapParams
from app.modes.servo import ServoParams, servo_command
from app.modes.waypoints import Waypoint, WaypointMode, WaypointParams
from app.session.control import ControlGate
from app.session.intents import (
    MODES,
    AddWaypoint,
    Cancel,
    Designate,
    EStop,
    FlightCommand,
    Inbox,
    MapClick,
    PaintArea,
    Resume,
    SetMode,
    SetSpeedLimit,
)
from drivers.base import FLIGHT_COMMANDS, STOP, Telemetry, Vehicle, VelocityCommand
from drivers.cameras.source import CameraSource, Frame
from tracking.errors import ConfigError, GroundPointError
from tracking.frames import Pose, direction_to_ray, ray_to_direction
from tracking.template import TemplateTracker, TrackerParams, TrackState
from tracking.views import ViewBank, ViewLUT

MAX_TRACK_AGE_S = 0.25  # a track older than this is not steered by
TRAIL_STEP_M = 0.1  # the trail on the map: a point every this far
TRAIL_POINTS = 3000
POSE_HISTORY_S = 3.0  # clicks are back-projected from the pose of the frame they were made on


@dataclass(frozen=True, eq=False)
class NavView:
    """What the map shows, in every mode: all in the map frame (m, rad)."""

    waypoints: tuple[Waypoint, ...]
    pose: Pose  # the vehicle, map frame
    goal_xy_m: np.ndarray | None = field(repr=False)
    path_xy_m: np.ndarray = field(repr=False)
    occupancy: np.ndarray | None = field(repr=False)  # log-odds, (rows along y, cols along x)
    risk: np.ndarray | None = field(repr=False)
    keep_out: np.ndarray | None = field(repr=False)
    grid_origin_m: tuple[float, float] = (0.0, 0.0)
    grid_resolution_m: float = 0.1
    trail_xy_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)), repr=False)
    bearing_rad: float | None = None  # the servo target's azimuth, vehicle frame
    view_azimuth_rad: float | None = None  # the tracker's virtual view, vehicle frame
    view_half_fov_rad: float = 0.0


@dataclass(frozen=True, eq=False)
class Snapshot:
    """What the loop publishes each cycle (read by the UI at its own rate)."""

    frame: Frame = field(repr=False)
    track: TrackState | None
    lut: ViewLUT | None = field(repr=False)
    mode_status: str
    estopped: bool
    command: VelocityCommand
    telemetry: Telemetry | None
    speed_limit_m_s: float
    cycle_s: float
    glass_to_command_s: float  # the frame in hand -> its command handed to the driver
    cycles: int
    notices: tuple[str, ...] = ()  # said during this cycle
    mode: str = "servo"
    nav: NavView | None = None


def check_speed_limit(v: float) -> float:
    v = float(v)
    if not math.isfinite(v) or v < 0:
        raise ConfigError(f"speed limit must be a finite number >= 0 m/s, got {v}")
    return v


class Session:
    def __init__(
        self,
        vehicle: Vehicle,
        camera: CameraSource,
        speed_limit_m_s: float = 0.5,
        servo: ServoParams | None = None,
        tracker: TrackerParams | None = None,
        bank: ViewBank | None = None,
        control: ControlGate | None = None,
        waypoints: WaypointParams | None = None,
        map_params: MapParams | None = None,
        camera_height_m: float = 0.6,
    ) -> None:
        self.vehicle = vehicle
        # with a gate (the console), nothing drives unless its controlling page is heard;
        # without one (headless scripts and tests) the caller is the operator
        self.control = control
        self.camera = camera
        self.inbox = Inbox()
        self.servo_params = servo or ServoParams()
        self.tracker_params = tracker or TrackerParams()
        self.bank = bank if bank is not None else ViewBank(camera.model)
        self.speed_limit_m_s = min(
            check_speed_limit(speed_limit_m_s), vehicle.capabilities.max_forward_m_s
        )
        self.tracker: TemplateTracker | None = None
        self.track: TrackState | None = None
        air = vehicle.capabilities.kind == "air"
        self.mode = "servo"
        self.waypoint_mode = WaypointMode(
            camera.model, air, camera_height_m, waypoints or WaypointParams()
        )
        self.map_mode = MapMode(air, map_params or MapParams())
        self._poses: deque[tuple[float, Pose, Frame]] = deque()  # (stamp, odometry pose, frame)
        self._trail: deque[tuple[float, float]] = deque(maxlen=TRAIL_POINTS)
        self.driving = False
        self.mode_status = "idle"
        self.last_tracked_s = -math.inf
        self.cycles = 0
        self.failure: BaseException | None = None
        self._estop = threading.Event()
        self._send_lock = threading.Lock()  # E-stop and the loop's send never interleave
        self._snapshot: Snapshot | None = None
        self._snap_lock = threading.Lock()
        self._notices: list[str] = []
        self._notice_lock = threading.Lock()
        self._notice_log: list[tuple[int, str]] = []  # (number, text), numbers only grow
        self._notice_count = 0
        self.sent: list[tuple[float, VelocityCommand]] = []  # (stamp, command), bounded
        # flight commands wait for the autopilot's answer (seconds): never in the loop
        self._flight = ThreadPoolExecutor(max_workers=1, thread_name_prefix="flight")
        # a SessionRecorder (app/recorder.py) or None: it is handed each cycle's snapshot
        # and each intent, and queues them; it never blocks the loop
        self.recorder = None

    @property
    def estopped(self) -> bool:
        return self._estop.is_set()

    def emergency_stop(self, source: str = "ui") -> None:
        """Latch the E-stop and stop the vehicle now; safe from any thread."""
        with self._send_lock:
            self._estop.set()
            self.vehicle.stop()

    # ------------------------------------------------------------------ loop
    def step(self) -> Snapshot:
        t0 = time.perf_counter()
        try:
            frame = self.camera.read()
        except StopIteration:
            self.vehicle.stop()
            raise
        t_frame = time.perf_counter()
        telemetry = self.vehicle.telemetry()
        self._poses.append((frame.stamp_s, telemetry.pose, frame))
        while self._poses[0][0] < frame.stamp_s - POSE_HISTORY_S:
            self._poses.popleft()
        for intent in self.inbox.drain():
            self._apply(intent, frame)
        # the pose in the map frame (odometry corrected by scan matching): waypoints and
        # goals live there, so wheel slip does not carry them away
        in_map = replace(telemetry, pose=self.map_mode.map_pose(telemetry.pose))
        self.waypoint_mode.observe(frame, in_map)
        tracker = self.tracker
        if tracker is not None and self.track is not None and self.track.stamp_s < frame.stamp_s:
            self.track = tracker.update(frame.image, frame.stamp_s, telemetry.yaw_rate_rad_s)
            if self.track.tracking:
                self.last_tracked_s = frame.stamp_s
        cmd = STOP
        if self.estopped:
            self.mode_status = "E-STOP"
            self.driving = False
        elif self.driving and self.control is not None and not self.control.live():
            self.driving, self.tracker, self.track = False, None, None
            self.mode_status = "idle"
            self.notice(
                "stopped: the controlling operator's page is not heard "
                f"(no heartbeat for {self.control.deadman_s:.1f} s)"
            )
        elif self.driving and self.mode != "servo":
            active = self.waypoint_mode if self.mode == "waypoints" else self.map_mode
            out = active.command(in_map, self.speed_limit_m_s)
            cmd, self.mode_status = out.command, out.status
            if out.done:
                self.driving = False
        elif self.driving and self.track is not None:
            if frame.stamp_s - self.track.stamp_s > MAX_TRACK_AGE_S:
                cmd, self.mode_status = STOP, "stopped: the track is not being updated"
            else:
                previous = self.sent[-1][1] if self.sent else STOP
                out = servo_command(
                    self.track,
                    telemetry,
                    self.speed_limit_m_s,
                    self.last_tracked_s,
                    frame.stamp_s,
                    self.servo_params,
                    previous,
                )
                cmd, self.mode_status = out.command, out.status
                if out.done:
                    self.driving = False
        with self._send_lock:
            if self.estopped:
                cmd = STOP
            sent = self.vehicle.send(cmd)
        glass_to_command_s = time.perf_counter() - t_frame
        # the map takes the scan after the command is out: mapping and scan matching cost
        # milliseconds no command should wait for (the map mode steers by last cycle's map)
        self.map_mode.observe(telemetry)
        self.sent.append((frame.stamp_s, sent))
        if len(self.sent) > 10000:
            del self.sent[:5000]
        self.cycles += 1
        snap = Snapshot(
            frame,
            self.track,
            self.tracker.lut if self.tracker else None,
            self.mode_status,
            self.estopped,
            sent,
            telemetry,
            self.speed_limit_m_s,
            time.perf_counter() - t0,
            glass_to_command_s,
            self.cycles,
            self._take_notices(),
            self.mode,
            self._nav_view(telemetry),
        )
        with self._snap_lock:
            self._snapshot = snap
        if self.recorder is not None:
            self.recorder.record_cycle(snap)
        return snap

    def _nav_view(self, telemetry: Telemetry) -> NavView:
        m = self.map_mode
        g = m.grid
        pose = m.map_pose(telemetry.pose)  # after this cycle's scan matching
        here = (pose.x_m, pose.y_m)
        if not self._trail or math.dist(self._trail[-1], here) > TRAIL_STEP_M:
            self._trail.append(here)
        track, lut = self.track, self.tracker.lut if self.tracker else None
        return NavView(
            self.waypoint_mode.waypoints,
            pose,
            None if m.goal_xy_m is None else m.goal_xy_m.copy(),
            m.path_xy_m.copy(),
            None if g is None else g.logodds.copy(),
            None if g is None else g.risk.copy(),
            None if g is None else g.keep_out.copy(),
            (0.0, 0.0) if g is None else g.spec.origin_m,
            0.1 if g is None else g.spec.resolution_m,
            np.array(self._trail).reshape(-1, 2),
            track.azimuth_rad if track is not None and track.tracking else None,
            lut.view.azimuth_rad if lut is not None else None,
            math.atan((lut.view.width - 1) / 2 / lut.view.f) if lut is not None else 0.0,
        )

    def seen_at(self, stamp_s: float) -> tuple[Pose, Frame] | None:
        """The odometry pose and the frame of this stamp (kept POSE_HISTORY_S), or None."""
        for t, pose, frame in reversed(self._poses):
            if abs(t - stamp_s) < 1e-6:
                return pose, frame
        return None

    def run(self, stop: threading.Event) -> None:
        """Run cycles until `stop` is set or the camera ends; always leaves the vehicle stopped.

        A fault in a cycle latches the E-stop, is kept in `failure`, and ends the loop.
        """
        try:
            while not stop.is_set():
                self.step()
        except StopIteration:
            pass
        except Exception as exc:  # kept for the caller (the CLI exits non-zero)
            self.failure = exc
            self.notice(f"control loop stopped by a fault: {exc!r}")
        finally:
            if self.failure is not None:
                self._estop.set()
            self.vehicle.stop()

    @property
    def snapshot(self) -> Snapshot | None:
        with self._snap_lock:
            return self._snapshot

    def notice(self, text: str) -> None:
        """Tell the operator something; safe from any thread (the flight worker too)."""
        with self._notice_lock:
            self._notices.append(text)
            self._notice_count += 1
            self._notice_log.append((self._notice_count, text))
            if len(self._notice_log) > 1000:
                del self._notice_log[:500]  # readers keep their own count: trims lose nothing new

    def _take_notices(self) -> tuple[str, ...]:
        with self._notice_lock:
            out = tuple(self._notices)
            self._notices.clear()
        return out

    def notices_since(self, seen: int) -> tuple[int, list[str]]:
        """(newest number, texts numbered above `seen`)."""
        with self._notice_lock:
            log = list(self._notice_log)
        return (log[-1][0] if log else seen), [t for n, t in log if n > seen]

    def stop_driving(self, reason: str) -> None:
        """Ask the loop to end the current drive (not latched, unlike the E-stop)."""
        self.inbox.put(Cancel(reason))

    # --------------------------------------------------------------- intents
    def _apply(self, intent, frame: Frame) -> None:
        if self.recorder is not None:
            self.recorder.record_intent(frame.stamp_s, intent)
        if isinstance(intent, EStop):
            self.emergency_stop(intent.source)
        elif isinstance(intent, Resume):
            self.vehicle.clear_faults()  # the operator's deliberate act clears driver latches
            if self.estopped:
                self._estop.clear()
                self.mode_status = "idle"
                self.notice("E-STOP released: designate a target to drive")
        elif isinstance(intent, Cancel):
            if intent.reason:
                self.notice(f"stopped: {intent.reason}")
            self.driving, self.tracker, self.track = False, None, None
            self.waypoint_mode.clear()
            self.map_mode.clear_goal()
            self.mode_status = "idle"
        elif isinstance(intent, SetSpeedLimit):
            try:
                v = check_speed_limit(intent.speed_m_s)
            except ConfigError as exc:
                self.notice(f"speed limit ignored: {exc}")
                return
            self.speed_limit_m_s = min(v, self.vehicle.capabilities.max_forward_m_s)
        elif isinstance(intent, FlightCommand):
            self._flight_command(intent)
        elif isinstance(intent, SetMode):
            self._set_mode(intent.name)
        elif isinstance(intent, AddWaypoint):
            self._add_waypoint(intent, frame)
        elif isinstance(intent, MapClick):
            self._map_click(intent)
        elif isinstance(intent, PaintArea):
            try:
                n = self.map_mode.paint(
                    intent.kind, (intent.x0_m, intent.y0_m), (intent.x1_m, intent.y1_m)
                )
            except ValueError as exc:
                self.notice(f"painting ignored: {exc}")
                return
            self.notice(f"{intent.kind} area painted ({n} cells)")
        elif isinstance(intent, Designate):
            if self.mode != "servo":
                self.notice(f"designation ignored: the mode is {self.mode} (switch to servo)")
                return
            try:
                self._designate(intent, frame)
            except ValueError as exc:
                if self.driving:  # never keep driving to an old target after a failed one
                    self.driving, self.tracker, self.track = False, None, None
                    self.mode_status = "idle"
                self.notice(f"designation ignored: {exc}")

    def _set_mode(self, name: str) -> None:
        if name not in MODES:
            self.notice(f"unknown mode {name!r} (modes: {', '.join(MODES)})")
            return
        if name != self.mode:
            # a mode change ends the drive in hand: the new mode starts from a click
            self.driving, self.tracker, self.track = False, None, None
            self.waypoint_mode.clear()
            self.map_mode.clear_goal()
            self.mode = name
            self.mode_status = "idle"
            self.notice(f"mode: {name}")

    def _start_driving(self) -> None:
        self.driving = not self.estopped
        self.mode_status = "driving" if self.driving else "E-STOP"

    def _add_waypoint(self, intent: AddWaypoint, frame: Frame) -> None:
        if self.mode != "waypoints":
            self.notice("click ignored: switch to the waypoints mode to click the ground")
            return
        seen = self.seen_at(intent.frame_stamp_s)
        if seen is None:
            self.notice("waypoint ignored: the clicked frame is too old (click again)")
            return
        # back-projected from where the vehicle was when the clicked frame was taken; its
        # ground tracker starts on that frame and catches up from the next one
        pose, clicked = seen
        try:
            wp = self.waypoint_mode.add(
                intent.azimuth_rad, intent.elevation_rad, self.map_mode.map_pose(pose), clicked
            )
        except GroundPointError as exc:
            self.notice(f"waypoint refused: {exc}")
            return
        self.notice(f"waypoint {wp.number} at {wp.range_at_click_m:.1f} m")
        self._start_driving()

    def _map_click(self, intent: MapClick) -> None:
        xy = (intent.x_m, intent.y_m)
        if self.mode == "map":
            try:
                self.map_mode.set_goal(xy)
            except ValueError as exc:
                self.notice(f"goal refused: {exc}")
                return
            self.notice(f"goal set at ({xy[0]:.1f}, {xy[1]:.1f}) m")
            self._start_driving()
        elif self.mode == "waypoints":
            try:
                wp = self.waypoint_mode.add_world(xy)
            except GroundPointError as exc:
                self.notice(f"waypoint refused: {exc}")
                return
            self.notice(f"waypoint {wp.number} on the map")
            self._start_driving()
        else:
            self.notice("map click ignored: switch to the map or waypoints mode")

    def _designate(self, intent: Designate, frame: Frame) -> None:
        corners = np.asarray(intent.corners_rad, dtype=np.float64)
        if corners.shape != (4, 2) or not np.all(np.isfinite(corners)):
            raise ValueError("need four finite corner directions")
        rays = direction_to_ray(corners[:, 0], corners[:, 1])
        centre = rays.sum(axis=0)
        if np.linalg.norm(centre) < 1e-6:
            raise ValueError("degenerate box")
        az, el = ray_to_direction(centre)
        view = view_towards(float(az), float(el))
        px = view.ray_to_pixel(rays)
        if not np.all(np.isfinite(px)):
            raise ValueError("box too wide to fit one view")
        x0, y0 = px.min(axis=0)
        x1, y1 = px.max(axis=0)
        if x0 < 0 or y0 < 0 or x1 > view.width - 1 or y1 > view.height - 1:
            raise ValueError("box too large for one virtual view (at most about 90 x 60 deg)")
        if not bool(np.all(self.camera.model.imaged(rays))):
            raise ValueError("box reaches outside the mirror's field of view")
        lut = ViewLUT.build(self.camera.model, view)
        tracker = TemplateTracker(self.camera.model, self.tracker_params, self.bank)
        self.track = tracker.start(frame.image, lut, (x0, y0, x1 - x0, y1 - y0), frame.stamp_s)
        self.tracker = tracker
        self.last_tracked_s = frame.stamp_s
        self.driving = not self.estopped
        self.mode_status = "driving" if self.driving else "E-STOP"
        self.notice(f"target designated at azimuth {math.degrees(az):.1f} deg")

    def _flight_command(self, intent: FlightCommand) -> None:
        if intent.name not in FLIGHT_COMMANDS:
            self.notice(f"unknown flight command {intent.name!r}")
            return
        if intent.name not in self.vehicle.capabilities.commands:
            self.notice(f"{intent.name}: this vehicle does not take it")
            return
        if self.estopped and intent.name in ("arm", "takeoff"):
            self.notice(f"{intent.name} ignored: release the E-STOP first")
            return

        def run() -> None:
            try:
                fn = getattr(self.vehicle, intent.name)
                fn(intent.alt_m) if intent.name == "takeoff" else fn()
                self.notice(f"{intent.name}: done")
            except Exception as exc:  # refused, timed out: the operator is told
                self.notice(f"{intent.name} failed: {exc}")

        self._flight.submit(run)

    def close(self) -> None:
        self._flight.shutdown(wait=True, cancel_futures=True)
        self.vehicle.close()
        self.camera.close()
