"""Visual servoing to a tracked template (the paper's driving mode 1).

The operator drags a box around a target; the template tracker (tracking/template/)
follows it in virtual views of the omnicam image. Yaw rate from the target's azimuth
error (saturated); forward speed scheduled down as the error grows; both capped by the
operator's speed limit. Arrival without a range sensor: the template subtends more than
`arrive_subtended_rad`; with a range reading, the range is under `arrive_range_m`. The
mode stops on arrival or when the target has not been tracked for `lost_stop_s`, and
never steers by a track older than MAX_TRACK_AGE_S.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from app.modes.base import (
    Applied,
    Cycle,
    IntentContext,
    IntentRefused,
    ModeOutput,
    ModeServices,
    view_towards,
)
from app.session.intents import Designate
from drivers.base import STOP, Telemetry, VelocityCommand
from tracking.cameras import Camera
from tracking.frames import Pose, direction_to_ray, ray_to_direction
from tracking.template import TemplateTracker, TrackerParams, TrackState
from tracking.views import ViewBank, ViewLUT, VirtualView

MAX_TRACK_AGE_S = 0.25  # a track older than this is not steered by


@dataclass(frozen=True)
class ServoParams:
    yaw_gain_per_s: float = 1.5  # yaw rate (rad/s) per radian of azimuth error
    max_yaw_rate_rad_s: float = 1.0
    slow_down_error_rad: float = math.radians(30.0)  # no forward motion beyond this error
    arrive_subtended_rad: float = math.radians(40.0)
    arrive_range_m: float = 2.0
    lost_stop_s: float = 2.0


def servo_command(
    track: TrackState,
    telemetry: Telemetry | None,
    speed_limit_m_s: float,
    last_tracked_s: float,
    now_s: float,
    params: ServoParams = ServoParams(),
    previous: VelocityCommand = STOP,
) -> ModeOutput:
    """One servo step. Angles in radians; azimuth error is the target's azimuth itself.

    While the tracker recovers (up to lost_stop_s) the vehicle keeps its way at no more
    than half the speed limit and without turning, as the paper's robot did; after that it
    stops while the tracker searches all around, and the mode ends when the tracker gives up.
    """
    if track.status == "lost":
        return ModeOutput(STOP, "target lost", True)
    if not track.tracking:
        if now_s - last_tracked_s > params.lost_stop_s or track.status == "wide search":
            return ModeOutput(STOP, "target lost: searching (stopped)", False)
        fwd = max(0.0, min(previous.forward_m_s, 0.5 * speed_limit_m_s))
        return ModeOutput(VelocityCommand(forward_m_s=fwd), "recovering", False)
    rng = telemetry.range_ahead_m if telemetry is not None else None
    if (
        rng is not None
        and abs(track.azimuth_rad) < math.radians(10)
        and rng < params.arrive_range_m
    ):
        return ModeOutput(STOP, "arrived", True)
    if rng is None and track.subtended_rad >= params.arrive_subtended_rad:
        return ModeOutput(STOP, "arrived", True)
    err = track.azimuth_rad
    yaw = max(
        -params.max_yaw_rate_rad_s, min(params.max_yaw_rate_rad_s, params.yaw_gain_per_s * err)
    )
    fwd = speed_limit_m_s * max(0.0, 1.0 - abs(err) / params.slow_down_error_rad)
    return ModeOutput(VelocityCommand(forward_m_s=fwd, yaw_rate_rad_s=yaw), "driving", False)


@dataclass(frozen=True, eq=False)
class ServoView:
    """The servo mode for a snapshot: the track (None before a designation) and the
    virtual view the tracker works in."""

    track: TrackState | None
    view: VirtualView | None = field(default=None)


class ServoMode:
    """A designated template, its tracker, and the servo law."""

    name: ClassVar[str] = "servo"
    intents: ClassVar[tuple[type, ...]] = (Designate,)

    def __init__(
        self,
        camera: Camera,
        bank: ViewBank,
        tracker: TrackerParams | None = None,
        servo: ServoParams | None = None,
    ) -> None:
        self.camera = camera
        self.bank = bank
        self.tracker_params = tracker or TrackerParams()
        self.params = servo or ServoParams()
        self.tracker: TemplateTracker | None = None
        self.track: TrackState | None = None
        self.last_tracked_s = -math.inf

    @classmethod
    def build(cls, services: ModeServices) -> ServoMode:
        p = services.params
        return cls(services.camera, services.bank, p.get("tracker"), p.get(cls.name))

    def apply(self, intent: Designate, ctx: IntentContext) -> Applied:
        """Start tracking the designated box on the frame in hand. A failed designation
        also forgets the old target: never keep driving to it after a new one failed."""
        try:
            az = self._designate(intent, ctx.frame)
        except ValueError as exc:
            self.clear()
            raise IntentRefused(f"designation ignored: {exc}", ends_drive=True) from exc
        return Applied(f"target designated at azimuth {math.degrees(az):.1f} deg")

    def _designate(self, intent: Designate, frame) -> float:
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
        if not bool(np.all(self.camera.imaged(rays))):
            raise ValueError("box reaches outside the mirror's field of view")
        lut = ViewLUT.build(self.camera, view)
        tracker = TemplateTracker(self.camera, self.tracker_params, self.bank)
        self.track = tracker.start(frame.image, lut, (x0, y0, x1 - x0, y1 - y0), frame.stamp_s)
        self.tracker = tracker
        self.last_tracked_s = frame.stamp_s
        return float(az)

    def observe(self, cycle: Cycle) -> None:
        """Track into the new frame (driving or not: the operator sees the track)."""
        frame = cycle.frame
        tracker = self.tracker
        if tracker is None or self.track is None or frame is None:
            return
        if self.track.stamp_s < frame.stamp_s:
            self.track = tracker.update(frame.image, frame.stamp_s, cycle.telemetry.yaw_rate_rad_s)
            if self.track.tracking:
                self.last_tracked_s = frame.stamp_s

    def command(self, cycle: Cycle) -> ModeOutput:
        if self.track is None:
            return ModeOutput(STOP, "no target", True)
        now = cycle.frame.stamp_s if cycle.frame is not None else cycle.telemetry.stamp_s
        if now - self.track.stamp_s > MAX_TRACK_AGE_S:
            return ModeOutput(STOP, "stopped: the track is not being updated", False)
        return servo_command(
            self.track,
            cycle.telemetry,
            cycle.speed_limit_m_s,
            self.last_tracked_s,
            now,
            self.params,
            cycle.previous_command,
        )

    def clear(self) -> None:
        self.tracker, self.track = None, None

    def view(self, pose: Pose) -> ServoView:
        return ServoView(self.track, self.tracker.lut.view if self.tracker else None)
