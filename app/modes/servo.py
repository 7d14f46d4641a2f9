"""Visual servoing to a tracked template (the paper's driving mode 1).

Yaw rate from the target's azimuth error (saturated); forward speed scheduled down as
the error grows; both capped by the operator's speed limit. Arrival without a range
sensor: the template subtends more than `arrive_subtended_rad`; with a range reading,
the range is under `arrive_range_m`. The mode stops on arrival or when the target has
not been tracked for `lost_stop_s`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from app.modes import ModeOutput
from drivers.base import STOP, Telemetry, VelocityCommand
from tracking.template import TrackState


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
