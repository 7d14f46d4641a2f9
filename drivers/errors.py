"""The drivers' errors: a camera or a vehicle. They belong to the project's one error
tree, drawn in tracking/errors.py (its root and ConfigError are re-exported here, for
the drivers' users); each also subclasses the builtin a caller would expect."""

from tracking.errors import ConfigError, OmniteleopError

__all__ = [
    "OmniteleopError",
    "ConfigError",
    "CameraError",
    "VehicleError",
    "VehicleNotAvailableError",
    "VehicleConnectionError",
    "VehicleTimeoutError",
    "CommandRejectedError",
    "UnsupportedCommandError",
]


class CameraError(OmniteleopError, OSError):
    """A camera could not be opened, or stopped delivering frames."""


class VehicleError(OmniteleopError):
    """Something went wrong talking to a vehicle."""


class VehicleNotAvailableError(VehicleError, LookupError):
    """No driver for this URL: unknown scheme, bad URL, or a missing optional library."""


class VehicleConnectionError(VehicleError, ConnectionError):
    """The link to the vehicle could not be opened or was lost."""


class VehicleTimeoutError(VehicleError, TimeoutError):
    """The vehicle did not answer in time."""


class CommandRejectedError(VehicleError):
    """The vehicle refused a command; `origin` says who refused and `result` the answer."""

    def __init__(self, message: str, origin: str = "", result: object = None) -> None:
        super().__init__(message)
        self.origin = origin
        self.result = result


class UnsupportedCommandError(CommandRejectedError, NotImplementedError):
    """This vehicle does not take that command at all (e.g. takeoff on a ground base)."""
