"""Everything that talks to a vehicle or a camera, behind one contract."""

from drivers.base import STOP, Capabilities, Telemetry, Vehicle, VelocityCommand
from drivers.cameras.source import CameraSource, Frame
from drivers.errors import (
    CommandRejectedError,
    UnsupportedCommandError,
    VehicleConnectionError,
    VehicleError,
    VehicleNotAvailableError,
    VehicleTimeoutError,
)
from drivers.registry import open_vehicle
from tracking.errors import ConfigError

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
