"""omniteleop's one error tree. Every error the project raises on purpose is an
OmniteleopError; each also subclasses the builtin a caller would expect to catch.

The root and the vision and estimation errors are defined here (the lowest layer: the
drivers and the app import this module, never the other way); the drivers' errors in
drivers/errors.py, the app's two beside what raises them.

    OmniteleopError
     +-- ConfigError (ValueError)             a configuration, file or argument is wrong
     |    +-- CameraModelError                a camera model or calibration file
     |    +-- SequenceError                   a sequence folder (shared/specs/*-sequence.md)
     |    +-- ArmModelError                   an arm model file
     |    +-- InstallationError               a watched arm's installation file
     |    +-- TargetError                     a known target's file
     |    +-- WorldError                      a simulator world or scenario (drivers/errors.py)
     |    +-- ReplayError                     a recording given to replay (app/recording/replay.py)
     +-- EstimationError (ValueError)         the data hold no answer
     |    +-- PoseError                       no pose from these points
     |    +-- GroundPointError                a click that meets no ground in range
     |    +-- CalibrationError                no chessboard, or one that fits badly
     |    +-- CornersNotFound                 no corners of the known box in the image
     |    +-- TrackingError                   a template that cannot be tracked
     +-- IntentRefused                        a mode will not act on an operator's intent
     |                                          (app/modes/base.py)
     +-- VehicleUnreachable (TimeoutError)    no fleet agent answered for a vehicle
     |                                          (app/fleet/remote.py)
     +-- CameraError (OSError)                a camera could not be opened or went silent
     |                                          (drivers/errors.py)
     +-- VehicleError                         talking to a vehicle went wrong (drivers/errors.py)
          +-- VehicleNotAvailableError (LookupError)     no driver for this URL
          +-- VehicleConnectionError (ConnectionError)   the link could not be opened or was lost
          +-- VehicleTimeoutError (TimeoutError)         the vehicle did not answer in time
          +-- CommandRejectedError                       the vehicle refused a command
               +-- UnsupportedCommandError (NotImplementedError)

tests/test_layout.py checks that every exception class in app/, drivers/ and tracking/
is in this drawing and under OmniteleopError.
"""


class OmniteleopError(Exception):
    """Base of every error omniteleop raises on purpose."""


class ConfigError(OmniteleopError, ValueError):
    """A configuration, scenario, world or sequence file or argument is wrong."""


class CameraModelError(ConfigError):
    """A camera model or calibration file is malformed, unknown, or does not fit the frames."""


class SequenceError(ConfigError):
    """A sequence folder is missing something or holds something malformed."""


class ArmModelError(ConfigError):
    """An arm file that is missing or does not describe a jointed chain of solids."""


class InstallationError(ConfigError):
    """An installation file that is missing or does not describe a camera and a board."""


class TargetError(ConfigError):
    """A target file that is missing or does not describe a box."""


class EstimationError(OmniteleopError, ValueError):
    """The data hold no answer: too few or degenerate points, nothing found."""


class PoseError(EstimationError):
    """The points cannot give a pose (too few, degenerate, behind the camera...)."""


class GroundPointError(EstimationError):
    """The direction does not meet the ground where a waypoint may be (above the horizon,
    too far, or the camera is not above the ground)."""


class CalibrationError(EstimationError):
    """The calibration target was not found in the image, or fits badly."""


class CornersNotFound(EstimationError):
    """No object silhouette in the image, or none that the model explains."""


class TrackingError(EstimationError):
    """A template that cannot be tracked (too little texture, outside the view...)."""
