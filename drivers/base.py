"""The one vehicle contract every driver follows (in the spirit of python-can's BusABC).

Commands and telemetry are in the vehicle frame of shared/specs/omni-sequence.md:
x forward, y left, z up; yaw rate positive turning left.
"""

from __future__ import annotations

import abc
import math
import threading
from dataclasses import dataclass, field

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


@dataclass(frozen=True)
class Capabilities:
    """What a vehicle is and takes: its kind and its limits."""

    kind: str  # "ground" or "air"
    max_forward_m_s: float
    max_yaw_rate_rad_s: float
    max_lateral_m_s: float = 0.0
    max_vertical_m_s: float = 0.0
    command_timeout_s: float = 0.5
    commands: tuple[str, ...] = ("send", "stop")

    def clamp(self, cmd: VelocityCommand) -> VelocityCommand:
        def c(v: float, m: float) -> float:
            return max(-m, min(m, v))

        return VelocityCommand(
            c(cmd.forward_m_s, self.max_forward_m_s),
            c(cmd.lateral_m_s, self.max_lateral_m_s),
            c(cmd.vertical_m_s, self.max_vertical_m_s),
            c(cmd.yaw_rate_rad_s, self.max_yaw_rate_rad_s),
        )


@dataclass(frozen=True)
class Telemetry:
    """The latest state a vehicle reports. stamp_s is the vehicle's clock."""

    stamp_s: float
    pose: Pose
    forward_m_s: float = 0.0
    yaw_rate_rad_s: float = 0.0
    battery_v: float = math.nan
    link_age_s: float = 0.0
    armed: bool = True
    mode: str = ""
    faults: tuple[str, ...] = field(default_factory=tuple)
    range_ahead_m: float | None = None


class Vehicle(abc.ABC):
    """Abstract vehicle. Public methods are written once here over private hooks."""

    capabilities: Capabilities

    def __init__(self) -> None:
        self._closed = False
        self._lock = threading.Lock()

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
        """Command zero velocity now."""
        with self._lock:
            if not self._closed:
                self._send(STOP)

    @abc.abstractmethod
    def _send(self, cmd: VelocityCommand) -> None: ...

    @abc.abstractmethod
    def telemetry(self) -> Telemetry: ...

    def close(self) -> None:
        """Stop and release the vehicle; safe to call more than once."""
        with self._lock:
            if self._closed:
                return
            try:
                self._send(STOP)
            finally:
                self._closed = True
                self._close()

    def _close(self) -> None:  # noqa: B027 - optional hook
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
