"""can://<interface>/<channel>?profile=agilex|odrive: a skid-steer base on a CAN bus.

The vehicle side of the contract is written once here; what the frames mean lives in a
profile (drivers/agilex.py, drivers/odrive.py), each described by a DBC file in
static/can and encoded with cantools. The driver streams the command in force at the
profile's rate from its own thread, zeroes it when the app stops sending for
command_timeout_s, and zeroes it while the base is not heard (feedback_timeout_s); a
base that went silent stays stopped until the operator clears the fault.
"""

from __future__ import annotations

import abc
import math
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

from drivers.base import STOP, Capabilities, Telemetry, Vehicle, VelocityCommand
from drivers.can.bus import CanLink, open_bus
from drivers.errors import VehicleConnectionError, VehicleNotAvailableError, VehicleTimeoutError
from drivers.link import LinkMonitor
from drivers.odometry import Odometry2D
from drivers.resources import STATIC_DIR
from drivers.streaming import SetpointStream
from tracking.errors import ConfigError

DBC_DIR = STATIC_DIR / "can"
# (11-bit identifier, data) or (identifier, b"", True) for a remote (RTR) request
Frame = tuple[int, bytes] | tuple[int, bytes, bool]


def load_dbc(name: str):
    try:
        import cantools
    except ImportError as exc:
        raise VehicleNotAvailableError(f"cantools is not installed: {exc}") from exc
    return cantools.database.load_file(str(DBC_DIR / name))


@dataclass(frozen=True)
class BaseState:
    """What a profile decoded from the base so far."""

    forward_m_s: float = 0.0
    yaw_rate_rad_s: float = 0.0
    battery_v: float = math.nan
    enabled: bool = False  # under our control (AgileX CAN mode; ODrive closed loop)
    mode: str = ""
    faults: tuple[str, ...] = ()
    odometry: Odometry2D = field(default_factory=Odometry2D)


class CanProfile(abc.ABC):
    """How one kind of base speaks CAN. Methods return frames; handle() decodes one.

    handle() is called from the reader thread, the others from the stream's thread or
    the caller's; a profile keeps its decoded state behind its own lock.
    """

    name: str
    default_bitrate: int
    rate_hz: float = 50.0
    options: tuple[str, ...] = ()  # the URL options this profile takes

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.counters: Counter[str] = Counter()

    @abc.abstractmethod
    def capabilities(self, command_timeout_s: float) -> Capabilities: ...

    @abc.abstractmethod
    def startup_frames(self) -> list[Frame]: ...

    @abc.abstractmethod
    def motion_frames(self, cmd: VelocityCommand) -> list[Frame]: ...

    def periodic_frames(self, now_s: float) -> list[Frame]:
        """Extra frames to send with this tick (requests, re-enables)."""
        return []

    def ready_to_move(self, now_s: float) -> bool:
        """False while part of the base cannot follow a command (then zero goes out)."""
        return True

    @abc.abstractmethod
    def clear_fault_frames(self) -> list[Frame]: ...

    def shutdown_frames(self) -> list[Frame]:
        return []

    @abc.abstractmethod
    def handle(self, arbitration_id: int, data: bytes, remote: bool, now_s: float) -> bool:
        """Decode one received frame; False when the identifier is not this base's."""

    @abc.abstractmethod
    def state(self) -> BaseState: ...


def _profile(name: str, options: dict) -> CanProfile:
    if name == "agilex":
        from drivers.can.agilex import AgilexProfile as cls
    elif name == "odrive":
        from drivers.can.odrive import ODriveProfile as cls
    else:
        raise ConfigError(f"unknown CAN profile {name!r} (known: agilex, odrive)")
    unknown = sorted(set(options) - set(cls.options))
    if unknown:
        raise ConfigError(
            f"profile {name} does not take {', '.join(unknown)} "
            f"(it takes: {', '.join(cls.options) or 'nothing'})"
        )
    return cls(**options)


class CanSkidSteer(Vehicle):
    """A skid-steer base behind a python-can bus and a CanProfile."""

    def __init__(
        self,
        bus,
        profile: CanProfile,
        url: str,
        command_timeout_s: float = 0.5,
        feedback_timeout_s: float = 1.0,
        connect_timeout_s: float = 2.0,
        clock=time.monotonic,
    ) -> None:
        super().__init__()
        self.kind = url
        self.profile = profile
        self.capabilities = profile.capabilities(command_timeout_s)
        self._clock = clock
        self.monitor = LinkMonitor(feedback_timeout_s, clock)
        self.counters: Counter[str] = Counter()
        self._bus_offs_cleared = 0  # bus-off error frames seen up to the last resume
        self.link = CanLink(bus, self._on_frame, name=f"can-{profile.name}")
        try:
            for f in profile.startup_frames():
                self.link.send(*f)
            deadline = clock() + connect_timeout_s
            while not self.monitor.ever_heard:
                if self.link.dead is not None:
                    raise VehicleConnectionError(f"{url}: CAN bus failed: {self.link.dead}")
                if clock() > deadline:
                    raise VehicleTimeoutError(
                        f"{url}: no {profile.name} base answered within {connect_timeout_s} s"
                    )
                time.sleep(0.01)
        except BaseException:
            self.link.close()
            raise
        self.stream = SetpointStream(
            self._emit,
            profile.rate_hz,
            self.capabilities.command_timeout_s,  # the profile may cap it (AgileX: 0.5 s)
            name=f"can-{profile.name}-tx",
        )
        self.stream.start()

    def _on_frame(self, msg) -> bool:
        known = self.profile.handle(
            msg.arbitration_id, bytes(msg.data), msg.is_remote_frame, self._clock()
        )
        if known:
            self.monitor.heard()
        return known

    def bus_off_latched(self) -> bool:
        """The controller reported it left the bus (bus-off) since the last resume: frames
        may have been lost both ways, so nothing moves until the operator resumes."""
        return self.link.counters["bus_off"] > self._bus_offs_cleared

    def _emit(self, cmd: VelocityCommand) -> None:
        if not cmd.is_zero and (
            self.bus_off_latched()
            or not (self.monitor.ok_to_move() and self.profile.ready_to_move(self._clock()))
        ):
            self.counters["held_no_feedback"] += 1
            cmd = STOP
        for f in self.profile.motion_frames(cmd) + self.profile.periodic_frames(self._clock()):
            self.link.send(*f)

    def _send(self, cmd: VelocityCommand) -> None:
        if self.link.dead is not None and not cmd.is_zero:
            raise VehicleConnectionError(f"{self.kind}: CAN bus is down: {self.link.dead}")
        self.stream.set(cmd)  # a changed command (a stop too) goes out at once

    def telemetry(self) -> Telemetry:
        st = self.profile.state()
        up = self.monitor.up()
        faults = list(st.faults)
        if self.link.dead is not None:
            faults.append(f"CAN bus down: {self.link.dead}")
        elif not up:
            faults.append(f"no feedback from the base for {self.monitor.age_s():.1f} s")
        elif self.monitor.lost_latched:
            faults.append("feedback was lost: resume to drive again")
        if self.bus_off_latched():
            faults.append("CAN bus off (the controller left the bus): resume to drive again")
        counters = Counter(dict(self.link.counters))  # copies: other threads add keys
        counters.update(dict(self.profile.counters))
        counters.update(dict(self.counters))
        counters["emit_errors"] = self.stream.emit_errors
        counters["stale_stops"] = self.stream.stale_stops
        counters["send_errors"] = self.link.counters["send_errors"]
        counters["link_losses"] = self.monitor.losses
        return Telemetry(
            stamp_s=self._clock(),
            pose=st.odometry.pose(),
            forward_m_s=st.forward_m_s,
            yaw_rate_rad_s=st.yaw_rate_rad_s,
            battery_v=st.battery_v,
            link_age_s=self.monitor.age_s(),
            link_quality=self.monitor.quality(),
            armed=st.enabled,
            mode=st.mode,
            faults=tuple(faults),
            counters=dict(counters),
        )

    def clear_faults(self) -> None:
        self.monitor.clear()
        if self.monitor.up():  # the bus carries the base's frames again
            self._bus_offs_cleared = self.link.counters["bus_off"]
        for f in self.profile.clear_fault_frames():
            try:
                self.link.send(*f)
            except VehicleConnectionError:
                pass  # telemetry shows the dead bus

    def _close(self) -> None:
        self.stream.close(final=STOP if self.link.dead is None else None)
        for f in self.profile.shutdown_frames():
            try:
                self.link.send(*f)
            except VehicleConnectionError:
                break
        self.link.close()


def open_can(
    where: str,
    profile: str = "agilex",
    bitrate: int | str | None = None,
    command_timeout_s: float | str = 0.5,
    feedback_timeout_s: float | str = 1.0,
    connect_timeout_s: float | str = 2.0,
    **profile_options,
) -> CanSkidSteer:
    """can://<interface>/<channel>?profile=...; the channel may itself contain '/' or ':'."""
    interface, _, channel = where.partition("/")
    if not interface or not channel:
        raise ConfigError(f"can://{where}: expected can://<interface>/<channel>")
    prof = _profile(str(profile), profile_options)
    timeouts = {}
    for key, value in (
        ("command_timeout_s", command_timeout_s),
        ("feedback_timeout_s", feedback_timeout_s),
        ("connect_timeout_s", connect_timeout_s),
    ):
        v = float(value)
        if not (math.isfinite(v) and 0 < v <= 30):
            raise ConfigError(f"can://{where}: {key} must be in (0, 30] s, got {value}")
        timeouts[key] = v
    rate = prof.default_bitrate if bitrate in (None, "") else int(bitrate)
    bus = open_bus(interface, channel, rate)
    return CanSkidSteer(bus, prof, f"can://{where}?profile={prof.name}", **timeouts)
