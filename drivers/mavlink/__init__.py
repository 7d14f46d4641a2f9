"""A quadrotor over MAVLink 2 (pymavlink): the vehicle (vehicle.py), modes and frames of
ArduPilot and PX4 (codec.py), the telemetry log (tlog.py).
URL: mavlink://<pymavlink connection>?autopilot=ardupilot|px4"""

from drivers.mavlink.vehicle import MavlinkQuadrotor, open_mavlink

__all__ = ["MavlinkQuadrotor", "open_mavlink"]
