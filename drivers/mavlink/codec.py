"""MAVLink names and frame conversions shared by the driver and its simulated peer.

Frames: the spec's vehicle frame is x forward, y left, z up; MAVLink's body frame is
forward, right, down and its local frame north, east, down. omniteleop's world frame for
a MAVLink vehicle is x north, y west, z up (the local NED frame turned about x by pi),
so roll is unchanged and pitch and yaw change sign.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink picks its wire protocol

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

# ArduCopter custom modes (notes/vehicle-protocols.md)
ARDUPILOT_MODES = {
    0: "STABILIZE",
    2: "ALT_HOLD",
    3: "AUTO",
    4: "GUIDED",
    5: "LOITER",
    6: "RTL",
    9: "LAND",
    17: "BRAKE",
    20: "GUIDED_NOGPS",
    21: "SMART_RTL",
}
ARDUPILOT_MODE_IDS = {v: k for k, v in ARDUPILOT_MODES.items()}

# PX4: custom_mode = main << 16 | sub << 24
PX4_MAIN = {
    1: "MANUAL",
    2: "ALTCTL",
    3: "POSCTL",
    4: "AUTO",
    5: "ACRO",
    6: "OFFBOARD",
    7: "STABILIZED",
}
PX4_AUTO_SUB = {2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND"}


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


def px4_mode_name(custom_mode: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    name = PX4_MAIN.get(main, f"MAIN{main}")
    if main == 4:
        return f"AUTO.{PX4_AUTO_SUB.get(sub, sub)}"
    return name


def mode_name(autopilot: str, custom_mode: int) -> str:
    if autopilot == "px4":
        return px4_mode_name(custom_mode)
    return ARDUPILOT_MODES.get(custom_mode, f"MODE{custom_mode}")


# type_mask "ignore" bits: velocity + yaw rate only (x, y, z, accelerations, yaw ignored)
VELOCITY_YAW_RATE_MASK = 0x05C7
RESULT_NAMES = {
    mavlink.MAV_RESULT_ACCEPTED: "ACCEPTED",
    mavlink.MAV_RESULT_TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED",
    mavlink.MAV_RESULT_DENIED: "DENIED",
    mavlink.MAV_RESULT_UNSUPPORTED: "UNSUPPORTED",
    mavlink.MAV_RESULT_FAILED: "FAILED",
    mavlink.MAV_RESULT_IN_PROGRESS: "IN_PROGRESS",
}


def body_ned_velocity(forward_m_s, left_m_s, up_m_s, yaw_rate_rad_s):
    """Vehicle frame (forward, left, up, yaw rate left-positive) -> body NED (vx, vy, vz, r)."""
    return forward_m_s, -left_m_s, -up_m_s, -yaw_rate_rad_s


def world_from_ned(north_m, east_m, down_m):
    """Local NED position -> omniteleop world (x north, y west, z up)."""
    return north_m, -east_m, -down_m


def ned_from_world(x_m, y_m, z_m):
    return x_m, -y_m, -z_m


def rpy_from_ned(roll_rad, pitch_rad, yaw_rad):
    """MAVLink attitude (FRD body in NED) -> REP-103 (FLU body in the world above)."""
    return roll_rad, -pitch_rad, -yaw_rad


def ned_rpy_from_world(roll_rad, pitch_rad, yaw_rad):
    return roll_rad, -pitch_rad, -yaw_rad
