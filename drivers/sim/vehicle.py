"""sim://skid-steer and sim://quadrotor: loopback vehicles that are also their own camera."""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import replace

from drivers.base import STOP, Telemetry, Vehicle, VelocityCommand
from drivers.cameras.source import CameraSource, Frame
from drivers.errors import CommandRejectedError, VehicleNotAvailableError
from drivers.sim import quadrotor as quad
from drivers.sim.scenario import Scenario, load_scenario
from drivers.sim.simulation import Simulation, body_for
from tracking.cameras import PinholeCamera
from tracking.errors import ConfigError
from tracking.frames import Pose

SIM_BODIES = ("skid-steer", "quadrotor")
FORWARD_PINHOLE = PinholeCamera(500.0, 500.0, 319.5, 239.5, 640, 480)


class SimCamera(CameraSource):
    """Frames of a Simulation; each read advances the simulated clock one frame.

    realtime=True paces reads to the wall clock (the app); False runs flat out (tests).
    cpu_s counts the CPU time its reads spent simulating and rendering: a real camera's
    frames cost the host nothing, and a soak tells the console's work from this.
    """

    def __init__(self, sim: Simulation, realtime: bool) -> None:
        self.sim = sim
        self.model = sim.scenario.camera
        self.realtime = realtime
        self.cpu_s = 0.0
        self._t0_wall: float | None = None
        self._first = True

    def read(self) -> Frame:
        first = self._first
        if first:  # the first frame is the start state, before any motion
            self._first = False
            self._t0_wall = time.monotonic()
        elif self.realtime:
            due = self._t0_wall + self.sim.t_s + self.sim.dt_s
            delay = due - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            elif delay < -1.0:  # fell far behind (debugger, load): do not sprint
                self._t0_wall -= delay
        cpu0 = time.thread_time()
        if not first:
            self.sim.step()
        frame = Frame(self.sim.render(), self.sim.t_s, self.sim.frame_index)
        self.sim.scan()  # the frame's range sweep, taken with it (telemetry hands it over)
        self.cpu_s += time.thread_time() - cpu0
        return frame


class SimVehicle(Vehicle):
    """A vehicle in the loopback world (skid-steer or quadrotor) that is also its camera.

    It stops by itself on stale commands (simulated-time deadman).
    """

    def __init__(
        self,
        scenario: str | Scenario = "street",
        realtime: bool = False,
        command_timeout_s: float = 0.5,
        seed: int = 0,
        body: str = "skid-steer",
        camera: str = "omni",
        slip: float = 0.0,
    ) -> None:
        super().__init__()
        sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        if camera == "forward":  # a forward pinhole at the body origin
            sc = replace(sc, camera=FORWARD_PINHOLE, camera_mount=Pose())
        elif camera != "omni":
            raise ConfigError(f"sim://{body}: camera must be omni or forward, got {camera!r}")
        model = body_for(body, sc)
        self.sim = Simulation(
            sc, command_timeout_s=command_timeout_s, seed=seed, body=model, slip=slip
        )
        self.capabilities = model.capabilities(command_timeout_s)
        self.camera = SimCamera(self.sim, realtime)
        self.kind = f"sim://{body}"
        self._refused = 0

    def _send(self, cmd: VelocityCommand) -> None:
        st = self.sim.state
        if not cmd.is_zero and not getattr(st, "flying", True):
            if not (st.armed and cmd.vertical_m_s > 0.1):  # armed + climb lifts off
                self._refused += 1  # otherwise a quadrotor on the ground ignores setpoints
        self.sim.set_command(cmd)

    def telemetry(self) -> Telemetry:
        s = self.sim
        st = s.state
        air = self.capabilities.kind == "air"
        faults = ()
        if air and not st.flying:
            faults = ("on the ground: only an armed climb is taken",)
        return Telemetry(
            stamp_s=s.t_s,
            pose=s.odometry_pose(),
            forward_m_s=st.forward_m_s,
            yaw_rate_rad_s=st.yaw_rate_rad_s,
            lateral_m_s=getattr(st, "lateral_m_s", 0.0),
            vertical_m_s=getattr(st, "vz_m_s", 0.0),
            battery_v=25.2 if not air else 16.4,
            link_age_s=0.0,
            armed=getattr(st, "armed", True),
            mode=getattr(st, "phase", "sim"),
            faults=faults,
            counters={
                "stale_stops": s.timeouts,
                "refused_setpoints": self._refused,
                "collisions": s.collisions,
            },
            scan=s.scan(),
        )

    # flight commands (quadrotor only; the skid-steer refuses them through the base)
    def _flight(self, name: str, action) -> None:
        if self.capabilities.kind != "air":
            self._unsupported(name)
        try:
            self.sim.apply(action)
        except ValueError as exc:
            raise CommandRejectedError(f"{name} refused: {exc}", origin=self.kind) from exc

    def arm(self) -> None:
        self._flight("arm", lambda st: quad.arm(st, True))

    def disarm(self) -> None:
        self._flight("disarm", lambda st: quad.arm(st, False))

    def takeoff(self, alt_m: float) -> None:
        self._flight("takeoff", lambda st: quad.takeoff(st, float(alt_m), self.sim.params))

    def land(self) -> None:
        self._flight("land", quad.land)

    def hold(self) -> None:
        self.sim.set_command(STOP)
        self._flight("hold", quad.hold)


def open_sim(
    kind: str,
    scenario: str = "street",
    realtime: bool | str = False,
    command_timeout_s: float | str = 0.5,
    seed: int | str = 0,
    camera: str = "omni",
    slip: float | str = 0.0,
    rate_hz: float | str | None = None,
) -> SimVehicle:
    """sim://<body>?scenario=NAME&realtime=1&seed=N&camera=omni|forward&slip=S&rate_hz=R
    (rate_hz: the camera's frames per second, the scenario's own by default)."""
    if kind not in SIM_BODIES:
        raise VehicleNotAvailableError(
            f"sim://{kind}: unknown simulated vehicle (available: "
            + ", ".join(f"sim://{b}" for b in SIM_BODIES)
            + ")"
        )
    rt = realtime if isinstance(realtime, bool) else str(realtime).lower() in ("1", "true", "yes")
    try:
        timeout = float(command_timeout_s)
        seed_i = int(seed)
        slip_f = float(slip)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"sim://{kind}: bad option: {exc}") from exc
    if not math.isfinite(timeout) or not 0 < timeout <= 5.0:
        raise ConfigError(f"sim://{kind}: command_timeout_s must be in (0, 5] s, got {timeout}")
    if not math.isfinite(slip_f) or not 0 <= slip_f <= 0.5:
        raise ConfigError(f"sim://{kind}: slip must be in [0, 0.5], got {slip_f}")
    sc = load_scenario(scenario)
    if rate_hz is not None:
        try:
            rate = float(rate_hz)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"sim://{kind}: bad option: {exc}") from exc
        if not math.isfinite(rate) or not 0 < rate <= 120:
            raise ConfigError(f"sim://{kind}: rate_hz must be in (0, 120], got {rate}")
        sc = dataclasses.replace(sc, rate_hz=rate)
    return SimVehicle(sc, rt, timeout, seed_i, body=kind, camera=str(camera), slip=slip_f)
