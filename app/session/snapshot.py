"""What the session tells its readers: a frozen Snapshot every cycle, and a SessionInfo
once. The UI, the recorder and the fleet's agent read only these (and post intents):
nothing in them is a live object of the loop, so a reader may be another thread or,
over the fleet's link, another process.

Frames as shared/specs/omni-sequence.md (vehicle frame x forward, y left, z up; the map
frame is the odometry frame at the start, corrected by the localiser). Radians, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from app.modes.map_nav import MapView
from app.modes.servo import ServoView
from app.modes.waypoints import WaypointMark, WaypointsView
from app.session.control import NO_CONTROL_GATE, ControlView
from app.session.localiser import MapState
from drivers.base import Telemetry, VelocityCommand
from drivers.cameras import Frame
from tracking.cameras import Camera
from tracking.frames import Pose
from tracking.template import TrackState
from tracking.views import VirtualView


@dataclass(frozen=True)
class Notice:
    """Something said to the operators: numbered (numbers only grow), and addressed to
    one operator (`to`) or to all ("")."""

    number: int
    text: str
    to: str = ""


@dataclass(frozen=True, eq=False)
class NavView:
    """What the map shows, in every mode: all in the map frame (m, rad)."""

    waypoints: tuple[WaypointMark, ...]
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
    ground_z_m: float = 0.0  # the level ground the waypoints lie on (world z)

    @classmethod
    def of(
        cls,
        pose: Pose,
        servo: ServoView,
        waypoints: WaypointsView,
        goal: MapView,
        grid: MapState | None,
        trail_xy_m: np.ndarray,
    ) -> NavView:
        track, view = servo.track, servo.view
        return cls(
            waypoints.waypoints,
            pose,
            goal.goal_xy_m,
            goal.path_xy_m,
            None if grid is None else grid.occupancy,
            None if grid is None else grid.risk,
            None if grid is None else grid.keep_out,
            (0.0, 0.0) if grid is None else grid.origin_m,
            0.1 if grid is None else grid.resolution_m,
            trail_xy_m,
            track.azimuth_rad if track is not None and track.tracking else None,
            view.azimuth_rad if view is not None else None,
            math.atan((view.width - 1) / 2 / view.f) if view is not None else 0.0,
            waypoints.ground_z_m,
        )


@dataclass(frozen=True, eq=False)
class Snapshot:
    """What the loop publishes each cycle (read by the UI at its own rate).

    `frame` is the camera image the cycle worked on (in one process; over the fleet the
    console gets the panorama as JPEG instead, and `frame` is None; `stamp_s` and
    `frame_index` are the frame's). `view` is the virtual view the tracker
    works in (None when not tracking). `notices` are this cycle's texts; `recent` the
    last few numbered notices, so that a reader drawing at its own rate misses none."""

    frame: Frame | None = field(repr=False)
    track: TrackState | None
    view: VirtualView | None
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
    driving: bool = False
    control: ControlView = NO_CONTROL_GATE
    recent: tuple[Notice, ...] = ()
    stamp_s: float = 0.0  # the frame's capture time (the driver's clock, s)
    frame_index: int = 0


@dataclass(frozen=True, eq=False)
class SessionInfo:
    """What does not change during a session: the vehicle's kind ("ground" or "air"), its
    name and limits, the flight commands it takes, the camera model (pixel <-> ray),
    the camera's height over the ground (m), the modes, and the tracker's loss
    thresholds (for the plots)."""

    vehicle: str
    kind: str
    max_forward_m_s: float
    commands: tuple[str, ...]
    camera: Camera = field(repr=False)
    camera_height_m: float
    modes: tuple[str, ...]
    max_residual: float
    min_correlation: float
