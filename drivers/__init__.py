"""Everything that talks to a vehicle or a camera, behind one contract."""

from drivers.base import STOP, Capabilities, Telemetry, Vehicle, VelocityCommand
from drivers.camera import CameraSource, Frame
from drivers.errors import (
    CommandRejectedError,
    ConfigError,
    UnsupportedCommandError,
    VehicleConnectionError,
    VehicleError,
    VehicleNotAvailableError,
    VehicleTimeoutError,
)
from drivers.registry import open_vehicle

__all__ = [
    "STOP",
    "Capabilities",
    "Telemetry",
    "Vehicle",
    "VelocityCommand",
    "CameraSource",
    "Frame",
    "CommandRejectedError",
    "ConfigError",
    "VehicleConnectionError",
    "VehicleError",
    "VehicleNotAvailableError",
    "VehicleTimeoutError",
    "UnsupportedCommandError",
    "open_vehicle",
]
