"""sim://skid-steer: the loopback vehicle, which is also its own camera."""

from __future__ import annotations

import math
import time

from drivers.base import Capabilities, Telemetry, Vehicle, VelocityCommand
from drivers.camera import CameraSource, Frame
from drivers.sim.scenario import load_scenario
from drivers.sim.simulation import Simulation


class SimCamera(CameraSource):
    """Frames of a Simulation; each read advances the simulated clock one frame.

    realtime=True paces reads to the wall clock (the app); False runs flat out (tests).
    """

    def __init__(self, sim: Simulation, realtime: bool) -> None:
        self.sim = sim
        self.model = sim.scenario.camera
        self.realtime = realtime
        self._t0_wall: float | None = None
        self._first = True

    def read(self) -> Frame:
        if self._first:  # the first frame is the start state, before any motion
            self._first = False
            self._t0_wall = time.monotonic()
        else:
            if self.realtime:
                due = self._t0_wall + self.sim.t_s + self.sim.dt_s
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                elif delay < -1.0:  # fell far behind (debugger, load): do not sprint
                    self._t0_wall -= delay
            self.sim.step()
        return Frame(self.sim.render(), self.sim.t_s, self.sim.frame_index)


class SimVehicle(Vehicle):
    """A skid-steer base in the loopback world. It stops by itself on stale commands."""

    def __init__(
        self,
        scenario: str = "street",
        realtime: bool = False,
        command_timeout_s: float = 0.5,
        seed: int = 0,
    ) -> None:
        super().__init__()
        self.sim = Simulation(
            load_scenario(scenario), command_timeout_s=command_timeout_s, seed=seed
        )
        p = self.sim.params
        self.capabilities = Capabilities(
            "ground", p.max_forward_m_s, p.max_yaw_rate_rad_s, command_timeout_s=command_timeout_s
        )
        self.camera = SimCamera(self.sim, realtime)
        self.kind = "sim://skid-steer"

    def _send(self, cmd: VelocityCommand) -> None:
        self.sim.set_command(cmd)

    def telemetry(self) -> Telemetry:
        s = self.sim
        st = s.state
        return Telemetry(
            stamp_s=s.t_s,
            pose=s.pose(),
            forward_m_s=st.forward_m_s,
            yaw_rate_rad_s=st.yaw_rate_rad_s,
            battery_v=25.2,
            link_age_s=0.0,
            armed=True,
            mode="sim",
        )


def open_sim(
    kind: str,
    scenario: str = "street",
    realtime: bool | str = False,
    command_timeout_s: float | str = 0.5,
    seed: int | str = 0,
) -> SimVehicle:
    from drivers.errors import ConfigError, VehicleNotAvailableError

    if kind != "skid-steer":
        raise VehicleNotAvailableError(
            f"sim://{kind}: unknown simulated vehicle (available: sim://skid-steer)"
        )
    rt = realtime if isinstance(realtime, bool) else str(realtime).lower() in ("1", "true", "yes")
    try:
        timeout = float(command_timeout_s)
        seed_i = int(seed)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"sim://{kind}: bad option: {exc}") from exc
    if not math.isfinite(timeout) or not 0 < timeout <= 5.0:
        raise ConfigError(f"sim://{kind}: command_timeout_s must be in (0, 5] s, got {timeout}")
    return SimVehicle(scenario, rt, timeout, seed_i)
