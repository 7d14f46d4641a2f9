"""The project's error tree; each also subclasses the builtin a caller would expect."""


class OmniteleopError(Exception):
    """Base of every error omniteleop raises on purpose."""


class ConfigError(OmniteleopError, ValueError):
    """A configuration, scenario, world or sequence file or argument is wrong."""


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
