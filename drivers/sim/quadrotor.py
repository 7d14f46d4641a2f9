"""A kinematic quadrotor: body-frame velocity and yaw-rate setpoints with limits.

Not an aerodynamic model: velocities approach their setpoints under acceleration limits,
and the body tilts, with its attitude loop's lag, the way a multirotor must to produce
that acceleration (accelerating forward pitches the nose down, REP-103 positive pitch).
It takes off, lands (and disarms on touch-down, as autopilots do) and refuses velocity
setpoints on the ground.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from drivers.base import AIR_COMMANDS, Capabilities, VelocityCommand
from drivers.sim.kinematics import approach
from tracking.frames import Pose

GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class QuadrotorParams:
    max_horizontal_m_s: float = 3.0
    max_vertical_m_s: float = 1.0
    max_yaw_rate_rad_s: float = 1.5
    max_accel_m_s2: float = 3.0
    max_yaw_accel_rad_s2: float = 4.0
    rest_height_m: float = 0.15  # body origin (camera) above the ground when landed
    max_altitude_m: float = 50.0
    # the attitude loop's lag: the tilt follows the one its acceleration needs, first order
    # (a velocity step does not flip the body in one frame)
    attitude_time_constant_s: float = 0.2

    def capabilities(self, command_timeout_s: float) -> Capabilities:
        return Capabilities(
            "air",
            self.max_horizontal_m_s,
            self.max_yaw_rate_rad_s,
            max_lateral_m_s=self.max_horizontal_m_s,
            max_vertical_m_s=self.max_vertical_m_s,
            command_timeout_s=command_timeout_s,
            commands=AIR_COMMANDS,
        )


@dataclass(frozen=True)
class QuadrotorState:
    """World position (m, z up), yaw (rad), world velocity (m/s), flight phase."""

    x_m: float = 0.0
    y_m: float = 0.0
    z_m: float = 0.0  # above the ground under it
    yaw_rad: float = 0.0
    vx_m_s: float = 0.0
    vy_m_s: float = 0.0
    vz_m_s: float = 0.0
    yaw_rate_rad_s: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    armed: bool = False
    phase: str = "landed"  # landed | takeoff | flying | landing
    target_alt_m: float = 0.0

    @property
    def forward_m_s(self) -> float:
        return self.vx_m_s * math.cos(self.yaw_rad) + self.vy_m_s * math.sin(self.yaw_rad)

    @property
    def lateral_m_s(self) -> float:
        return -self.vx_m_s * math.sin(self.yaw_rad) + self.vy_m_s * math.cos(self.yaw_rad)

    @property
    def flying(self) -> bool:
        return self.phase != "landed"


def arm(s: QuadrotorState, on: bool) -> QuadrotorState:
    if not on and s.phase != "landed":
        raise ValueError("refusing to disarm in flight")
    return replace(s, armed=on)


def takeoff(s: QuadrotorState, alt_m: float, p: QuadrotorParams) -> QuadrotorState:
    if not s.armed:
        raise ValueError("not armed")
    if not (math.isfinite(alt_m) and 0.3 <= alt_m <= p.max_altitude_m):
        raise ValueError(f"takeoff altitude must be in [0.3, {p.max_altitude_m}] m")
    return replace(s, phase="takeoff", target_alt_m=float(alt_m))


def airborne(s: QuadrotorState, alt_m: float) -> QuadrotorState:
    """Armed and holding alt_m above the ground: a recording that starts in flight."""
    return replace(s, z_m=float(alt_m), armed=True, phase="flying", target_alt_m=float(alt_m))


def land(s: QuadrotorState) -> QuadrotorState:
    return s if s.phase == "landed" else replace(s, phase="landing")


def hold(s: QuadrotorState) -> QuadrotorState:
    return replace(s, phase="flying") if s.phase in ("takeoff", "landing") else s


def step_quadrotor(
    s: QuadrotorState, cmd: VelocityCommand, dt_s: float, p: QuadrotorParams
) -> QuadrotorState:
    """Advance by dt_s. cmd is body-frame (forward, left, up, yaw rate); used when flying."""
    c, sn = math.cos(s.yaw_rad), math.sin(s.yaw_rad)
    fwd = left = up = w = 0.0
    if s.phase == "landed" and s.armed and cmd.vertical_m_s > 0.1:
        s = replace(s, phase="flying")  # armed and told to climb: lift off (PX4 offboard)
    if s.phase == "flying":
        h = p.max_horizontal_m_s
        fwd = max(-h, min(h, cmd.forward_m_s))
        left = max(-h, min(h, cmd.lateral_m_s))
        up = max(-p.max_vertical_m_s, min(p.max_vertical_m_s, cmd.vertical_m_s))
        w = max(-p.max_yaw_rate_rad_s, min(p.max_yaw_rate_rad_s, cmd.yaw_rate_rad_s))
    elif s.phase == "takeoff":
        up = min(p.max_vertical_m_s, 1.5 * (s.target_alt_m - s.z_m))
    elif s.phase == "landing":
        up = -min(p.max_vertical_m_s, 0.5 + s.z_m)
    if s.phase == "landed":
        return replace(
            s, vx_m_s=0.0, vy_m_s=0.0, vz_m_s=0.0, yaw_rate_rad_s=0.0, roll_rad=0.0, pitch_rad=0.0
        )
    a = p.max_accel_m_s2 * dt_s
    vx = approach(s.vx_m_s, fwd * c - left * sn, a)
    vy = approach(s.vy_m_s, fwd * sn + left * c, a)
    vz = approach(s.vz_m_s, up, a)
    wr = approach(s.yaw_rate_rad_s, w, p.max_yaw_accel_rad_s2 * dt_s)
    # tilt for the horizontal acceleration, in the body's axes
    ax, ay = (vx - s.vx_m_s) / dt_s, (vy - s.vy_m_s) / dt_s
    a_fwd, a_left = ax * c + ay * sn, -ax * sn + ay * c
    z = min(p.max_altitude_m, s.z_m + vz * dt_s)
    phase, armed = s.phase, s.armed
    if phase == "takeoff" and abs(s.target_alt_m - z) < 0.02:
        phase = "flying"
    if z <= p.rest_height_m:
        z = p.rest_height_m
        if phase == "landing" or vz < 0:  # touched down: motors off, as autopilots do
            return replace(
                s,
                z_m=z,
                vx_m_s=0.0,
                vy_m_s=0.0,
                vz_m_s=0.0,
                yaw_rate_rad_s=0.0,
                roll_rad=0.0,
                pitch_rad=0.0,
                phase="landed",
                armed=False,
            )
    yaw = s.yaw_rad + wr * dt_s
    tc = p.attitude_time_constant_s
    follow = 1.0 if tc <= 0 else 1.0 - math.exp(-dt_s / tc)  # 0: the tilt at once
    roll = s.roll_rad + follow * (-math.atan2(a_left, GRAVITY_M_S2) - s.roll_rad)
    pitch = s.pitch_rad + follow * (math.atan2(a_fwd, GRAVITY_M_S2) - s.pitch_rad)
    return QuadrotorState(
        s.x_m + 0.5 * (s.vx_m_s + vx) * dt_s,
        s.y_m + 0.5 * (s.vy_m_s + vy) * dt_s,
        z,
        math.atan2(math.sin(yaw), math.cos(yaw)),
        vx,
        vy,
        vz,
        wr,
        roll,
        pitch,
        armed,
        phase,
        s.target_alt_m,
    )


def quadrotor_pose(s: QuadrotorState, ground_height_m: float = 0.0) -> Pose:
    """World pose of the body frame (origin at the camera viewpoint)."""
    return Pose(s.x_m, s.y_m, ground_height_m + s.z_m, s.roll_rad, s.pitch_rad, s.yaw_rad)


class QuadrotorBody:
    """The quadrotor as a Simulation body."""

    kind = "quadrotor"

    def __init__(self, params: QuadrotorParams) -> None:
        self.params = params

    def initial(self, x_m: float, y_m: float, yaw_rad: float) -> QuadrotorState:
        return QuadrotorState(x_m, y_m, self.params.rest_height_m, yaw_rad)

    def step(self, state: QuadrotorState, cmd: VelocityCommand, dt_s: float) -> QuadrotorState:
        return step_quadrotor(state, cmd, dt_s, self.params)

    def pose(self, state: QuadrotorState, height_fn) -> Pose:
        ground = float(height_fn(np.array([[state.x_m, state.y_m]]))[0])
        return quadrotor_pose(state, ground)

    def capabilities(self, command_timeout_s: float) -> Capabilities:
        return self.params.capabilities(command_timeout_s)
