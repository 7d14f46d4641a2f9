"""Skid-steer kinematics with acceleration limits, on terrain that pitches and rolls it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.base import Capabilities, VelocityCommand
from tracking.frames import Pose


@dataclass(frozen=True)
class SkidSteerParams:
    """Defaults after the paper's Urbie: 0.8 m/s top speed."""

    max_forward_m_s: float = 0.8
    max_yaw_rate_rad_s: float = 2.0
    max_accel_m_s2: float = 1.0
    max_yaw_accel_rad_s2: float = 6.0
    wheelbase_m: float = 0.5
    track_m: float = 0.45
    camera_height_m: float = 0.6


@dataclass
class SkidSteerState:
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0
    forward_m_s: float = 0.0
    yaw_rate_rad_s: float = 0.0


def approach(value: float, target: float, max_step: float) -> float:
    """value moved toward target by at most max_step (a rate limit)."""
    return value + max(-max_step, min(max_step, target - value))


def step_skid_steer(
    state: SkidSteerState, cmd: VelocityCommand, dt_s: float, p: SkidSteerParams
) -> SkidSteerState:
    """Advance the planar state by dt_s under a command (clamped, rate-limited)."""
    v_goal = max(-p.max_forward_m_s, min(p.max_forward_m_s, cmd.forward_m_s))
    w_goal = max(-p.max_yaw_rate_rad_s, min(p.max_yaw_rate_rad_s, cmd.yaw_rate_rad_s))
    v = approach(state.forward_m_s, v_goal, p.max_accel_m_s2 * dt_s)
    w = approach(state.yaw_rate_rad_s, w_goal, p.max_yaw_accel_rad_s2 * dt_s)
    yaw_mid = state.yaw_rad + 0.5 * w * dt_s
    return SkidSteerState(
        state.x_m + v * math.cos(yaw_mid) * dt_s,
        state.y_m + v * math.sin(yaw_mid) * dt_s,
        math.atan2(math.sin(state.yaw_rad + w * dt_s), math.cos(state.yaw_rad + w * dt_s)),
        v,
        w,
    )


def body_pose_on_terrain(state: SkidSteerState, height_fn, p: SkidSteerParams) -> Pose:
    """Pose of the vehicle frame (origin at the camera viewpoint) resting on the terrain.

    Pitch and roll follow the ground heights under the four wheel contacts (REP-103:
    nose down is positive pitch, left side up is positive roll).
    """
    c, s = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
    fwd, left = np.array([c, s]), np.array([-s, c])
    ctr = np.array([state.x_m, state.y_m])
    hl, ht = p.wheelbase_m / 2, p.track_m / 2
    wheels = np.array(
        [
            ctr + hl * fwd + ht * left,
            ctr + hl * fwd - ht * left,
            ctr - hl * fwd + ht * left,
            ctr - hl * fwd - ht * left,
        ]
    )
    z = height_fn(wheels)  # front-left, front-right, rear-left, rear-right
    pitch = math.atan2((z[2] + z[3]) / 2 - (z[0] + z[1]) / 2, p.wheelbase_m)
    roll = math.atan2((z[0] + z[2]) / 2 - (z[1] + z[3]) / 2, p.track_m)
    base = Pose(state.x_m, state.y_m, float(np.mean(z)), roll, pitch, state.yaw_rad)
    cam = base.to_world(np.array([0.0, 0.0, p.camera_height_m]))
    return Pose(float(cam[0]), float(cam[1]), float(cam[2]), roll, pitch, state.yaw_rad)


class SkidSteerBody:
    """The skid-steer as a Simulation body: its state, step and pose."""

    kind = "skid-steer"

    def __init__(self, params: SkidSteerParams) -> None:
        self.params = params

    def initial(self, x_m: float, y_m: float, yaw_rad: float) -> SkidSteerState:
        return SkidSteerState(x_m, y_m, yaw_rad)

    def step(self, state: SkidSteerState, cmd: VelocityCommand, dt_s: float) -> SkidSteerState:
        return step_skid_steer(state, cmd, dt_s, self.params)

    def pose(self, state: SkidSteerState, height_fn) -> Pose:
        return body_pose_on_terrain(state, height_fn, self.params)

    def capabilities(self, command_timeout_s: float) -> Capabilities:
        p = self.params
        return Capabilities(
            "ground", p.max_forward_m_s, p.max_yaw_rate_rad_s, command_timeout_s=command_timeout_s
        )
