"""The one vehicle contract every driver follows (in the spirit of python-can's BusABC).

Commands and telemetry are in the vehicle frame of shared/specs/omni-sequence.md:
x forward, y left, z up; yaw rate positive turning left.
"""

from __future__ import annotations

import abc
import atexit
import math
import threading
import weakref
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from tracking.frames import Pose


@dataclass(frozen=True)
class VelocityCommand:
    """A velocity setpoint in the vehicle frame (m/s, rad/s)."""

    forward_m_s: float = 0.0
    lateral_m_s: float = 0.0
    vertical_m_s: float = 0.0
    yaw_rate_rad_s: float = 0.0

    def __post_init__(self) -> None:
        for k in ("forward_m_s", "lateral_m_s", "vertical_m_s", "yaw_rate_rad_s"):
            if not math.isfinite(getattr(self, k)):
                raise ValueError(f"VelocityCommand.{k} must be finite")

    @property
    def is_zero(self) -> bool:
        return not (
            self.forward_m_s or self.lateral_m_s or self.vertical_m_s or self.yaw_rate_rad_s
        )


STOP = VelocityCommand()


FLIGHT_COMMANDS = ("arm", "disarm", "takeoff", "land", "hold")  # an air vehicle's own
BASE_COMMANDS = ("send", "stop")  # every vehicle's
AIR_COMMANDS = BASE_COMMANDS + FLIGHT_COMMANDS


@dataclass(frozen=True)
class Capabilities:
    """What a vehicle is and takes: its kind and its limits."""

    kind: str  # "ground" or "air"
    max_forward_m_s: float
    max_yaw_rate_rad_s: float
    max_lateral_m_s: float = 0.0
    max_vertical_m_s: float = 0.0
    command_timeout_s: float = 0.5
    commands: tuple[str, ...] = BASE_COMMANDS

    def clamp(self, cmd: VelocityCommand) -> VelocityCommand:
        def c(v: float, m: float) -> float:
            return max(-m, min(m, v))

        return VelocityCommand(
            c(cmd.forward_m_s, self.max_forward_m_s),
            c(cmd.lateral_m_s, self.max_lateral_m_s),
            c(cmd.vertical_m_s, self.max_vertical_m_s),
            c(cmd.yaw_rate_rad_s, self.max_yaw_rate_rad_s),
        )


@dataclass(frozen=True, eq=False)
class RangeScan:
    """One sweep of a planar range sensor, in the vehicle frame of the spec.

    angles_rad: beam directions from +x toward +y (left positive); ranges_m: distance to
    the first return, inf where there was none within max_range_m. stamp_s on the
    driver's clock. A real scanner (a LaserScan, MAVLink OBSTACLE_DISTANCE) maps to this.
    """

    stamp_s: float
    angles_rad: np.ndarray = field(repr=False)
    ranges_m: np.ndarray = field(repr=False)
    max_range_m: float


@dataclass(frozen=True)
class Telemetry:
    """The latest state a vehicle reports, in the vehicle and world frames of the spec.

    stamp_s is the driver's clock (simulated time for sim://, monotonic s otherwise).
    pose is odometry or the autopilot's local position (world z up); link_age_s is the
    time since anything valid was heard from the vehicle, link_quality the share of its
    packets that arrived (1.0 when unknown). counters holds what was counted and ignored
    (bad frames, unknown ids, rejected commands, stale-command stops...).
    """

    stamp_s: float
    pose: Pose
    forward_m_s: float = 0.0
    yaw_rate_rad_s: float = 0.0
    lateral_m_s: float = 0.0
    vertical_m_s: float = 0.0
    battery_v: float = math.nan
    link_age_s: float = 0.0
    link_quality: float = 1.0
    armed: bool = True
    mode: str = ""
    faults: tuple[str, ...] = field(default_factory=tuple)
    counters: Mapping[str, int] = field(default_factory=dict)
    range_ahead_m: float | None = None
    scan: RangeScan | None = None  # the latest planar range sweep, when the vehicle has one


_OPEN: weakref.WeakSet[Vehicle] = weakref.WeakSet()


@atexit.register
def _close_all_at_exit() -> None:
    # driver threads are daemons: without this a process that exits (or dies of an
    # exception) would leave a bus's last setpoint to the vehicle's own timeout, if any
    for v in list(_OPEN):
        try:
            v.close()
        except Exception:  # exiting anyway: one vehicle must not keep the others moving
            pass


class Vehicle(abc.ABC):
    """Abstract vehicle. Public methods are written once here over private hooks."""

    capabilities: Capabilities

    def __init__(self) -> None:
        self._closed = False
        self._lock = threading.Lock()
        _OPEN.add(self)

    def send(self, cmd: VelocityCommand) -> VelocityCommand:
        """Send a setpoint, clamped to the vehicle's limits; returns what was sent."""
        sent = self.capabilities.clamp(cmd)
        with self._lock:  # never after close()'s final stop
            if self._closed:
                from drivers.errors import VehicleError

                raise VehicleError("vehicle is closed")
            self._send(sent)
        return sent

    def stop(self) -> None:
        """Command zero velocity now. Never raises for a dead link (the E-stop calls it):
        the link's fault shows in telemetry and the vehicle's own deadman takes over."""
        with self._lock:
            if not self._closed:
                try:
                    self._send(STOP)
                except ConnectionError:
                    pass

    @abc.abstractmethod
    def _send(self, cmd: VelocityCommand) -> None: ...

    @abc.abstractmethod
    def telemetry(self) -> Telemetry: ...

    # Optional commands. A vehicle that takes one lists it in capabilities.commands and
    # overrides it; the others refuse with a typed error, never silently.
    def arm(self) -> None:
        """Arm the motors (air vehicles)."""
        self._unsupported("arm")

    def disarm(self) -> None:
        """Disarm the motors (air vehicles)."""
        self._unsupported("disarm")

    def takeoff(self, alt_m: float) -> None:
        """Climb to alt_m above the take-off point and hold there, ready for setpoints."""
        self._unsupported("takeoff")

    def land(self) -> None:
        """Land where the vehicle is."""
        self._unsupported("land")

    def hold(self) -> None:
        """Hold position (the autopilot's loiter)."""
        self._unsupported("hold")

    def clear_faults(self) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Clear latched faults (the operator's deliberate resume); no-op when none."""

    def _unsupported(self, name: str) -> None:
        from drivers.errors import UnsupportedCommandError

        raise UnsupportedCommandError(
            f"{type(self).__name__} does not take {name}()", origin=type(self).__name__
        )

    def close(self) -> None:
        """Stop and release the vehicle; safe to call more than once."""
        with self._lock:
            if self._closed:
                return
            try:
                self._send(STOP)
            except ConnectionError:  # the link is gone: the vehicle's own deadman stops it
                pass
            finally:
                self._closed = True
                self._close()

    def _close(self) -> None:  # noqa: B027 - optional hook
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
