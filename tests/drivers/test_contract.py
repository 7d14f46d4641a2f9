"""One contract, checked on every vehicle the registry can open here (as python-can runs
its back-to-back tests on every interface): the simulators, the CAN profiles against their
simulated bases, MAVLink ArduPilot and PX4 against the simulated autopilot."""

from __future__ import annotations

import math
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import can
import pytest

from drivers import (
    STOP,
    Telemetry,
    UnsupportedCommandError,
    Vehicle,
    VehicleError,
    VelocityCommand,
    open_vehicle,
)
from drivers.sim.can_peers import AgilexBasePeer, ODrivePairPeer
from drivers.sim.mavlink_peer import MavlinkQuadrotorPeer
from tests.drivers.helpers import ROOT, free_port, wait_for


@dataclass
class Rig:
    vehicle: Vehicle
    applied: Callable[[], tuple[float, float]]  # (forward, yaw rate) the vehicle side acts on
    advance: Callable[[float], None]  # let this much vehicle time pass
    close: Callable[[], None]


def sim_rig(kind: str) -> Rig:
    v = open_vehicle(f"sim://{kind}")
    if kind == "quadrotor":
        v.arm()
        v.takeoff(1.0)
        while v.sim.state.phase != "flying":
            v.camera.read()

    def applied():
        c = v.sim.active_command()
        return c.forward_m_s, c.yaw_rate_rad_s

    def advance(s):
        for _ in range(int(math.ceil(s * v.sim.scenario.rate_hz))):
            v.camera.read()

    return Rig(v, applied, advance, lambda: None)


_n = 0


def can_rig(profile: str) -> Rig:
    global _n
    _n += 1
    ch = f"contract-{profile}-{_n}"
    bus = can.Bus(interface="virtual", channel=ch)
    peer = (AgilexBasePeer if profile == "agilex" else ODrivePairPeer)(bus).start()
    v = open_vehicle(f"can://virtual/{ch}?profile={profile}")

    def applied():
        if profile == "agilex":
            f = peer.frames(0x111)
            lin, ang = struct.unpack(">hh", f[-1][:4]) if f else (0, 0)
            return lin / 1000, ang / 1000
        c = peer.plant.cmd
        return c.forward_m_s, c.yaw_rate_rad_s

    def close():
        peer.close()
        bus.shutdown()

    return Rig(v, applied, time.sleep, close)


def mavlink_rig(autopilot: str) -> Rig:
    if autopilot == "ardupilot":
        port = free_port(socket.SOCK_DGRAM)
        peer = MavlinkQuadrotorPeer(f"udpout:127.0.0.1:{port}", autopilot).start()
        v = open_vehicle(f"mavlink://udpin:127.0.0.1:{port}?autopilot={autopilot}")
    else:
        port = free_port()
        peer = MavlinkQuadrotorPeer(f"tcpin:127.0.0.1:{port}", autopilot).start()
        v = open_vehicle(f"mavlink://tcp:127.0.0.1:{port}?autopilot={autopilot}")
    v.takeoff(1.0)
    assert wait_for(lambda: peer.plant.state.phase == "flying", 6.0)
    # the climb is over; setpoints resumed only near the altitude (they end an ArduCopter
    # take-off where it is)
    assert wait_for(lambda: v.telemetry().pose.z_m > 0.9, 6.0)

    def applied():
        s = peer.setpoints[-1]
        return s.vx, -s.yaw_rate

    return Rig(v, applied, time.sleep, peer.close)


RIGS = {
    "sim://skid-steer": lambda: sim_rig("skid-steer"),
    "sim://quadrotor": lambda: sim_rig("quadrotor"),
    "can agilex": lambda: can_rig("agilex"),
    "can odrive": lambda: can_rig("odrive"),
    "mavlink ardupilot udp": lambda: mavlink_rig("ardupilot"),
    "mavlink px4 tcp": lambda: mavlink_rig("px4"),
}


@pytest.fixture(params=sorted(RIGS))
def rig(request):
    threads = threading.active_count()
    r = RIGS[request.param]()
    yield r
    r.vehicle.close()
    r.close()
    # nothing left running: every driver and peer thread ends with close()
    assert wait_for(lambda: threading.active_count() <= threads, 3.0), threading.enumerate()


def test_contract(rig):
    v = rig.vehicle
    caps = v.capabilities
    assert caps.kind in ("ground", "air")
    assert caps.max_forward_m_s > 0 and caps.max_yaw_rate_rad_s > 0
    assert 0 < caps.command_timeout_s <= 1.0
    assert {"send", "stop"} <= set(caps.commands)

    # limits: what is sent is clamped, and returned
    sent = v.send(VelocityCommand(99.0, yaw_rate_rad_s=-99.0))
    assert sent.forward_m_s == caps.max_forward_m_s
    assert sent.yaw_rate_rad_s == -caps.max_yaw_rate_rad_s

    # a command reaches the vehicle side
    cmd = VelocityCommand(min(0.4, caps.max_forward_m_s), yaw_rate_rad_s=0.25)
    for _ in range(5):
        v.send(cmd)
        rig.advance(0.05)
    got = rig.applied()
    assert got == pytest.approx((cmd.forward_m_s, cmd.yaw_rate_rad_s), abs=0.002)

    # stop means stop
    v.stop()
    rig.advance(0.1)
    assert rig.applied() == pytest.approx((0.0, 0.0), abs=1e-6)

    # stale commands: the driver stops the vehicle by itself within its timeout
    v.send(cmd)
    rig.advance(0.05)
    assert rig.applied()[0] > 0
    rig.advance(caps.command_timeout_s + 0.3)
    assert rig.applied() == pytest.approx((0.0, 0.0), abs=1e-6)

    t = v.telemetry()
    assert isinstance(t, Telemetry)
    assert math.isfinite(t.stamp_s) and all(
        math.isfinite(getattr(t.pose, k)) for k in ("x_m", "y_m", "z_m", "yaw_rad")
    )
    assert math.isfinite(t.link_age_s) and t.link_age_s >= 0 and 0 <= t.link_quality <= 1
    assert all(isinstance(n, int) for n in t.counters.values())
    assert t.counters["stale_stops"] >= 1

    # optional commands: taken when listed, refused with a typed error otherwise
    if caps.kind == "ground":
        for call in (v.arm, v.land, v.hold, lambda: v.takeoff(1.0)):
            with pytest.raises(UnsupportedCommandError):
                call()
    else:
        assert {"arm", "takeoff", "land", "hold"} <= set(caps.commands)
    v.clear_faults()  # always allowed


def test_close_is_final_and_idempotent(rig):
    v = rig.vehicle
    with v:
        v.send(VelocityCommand(0.2))
    rig.advance(0.1)
    assert rig.applied() == pytest.approx((0.0, 0.0), abs=1e-6)  # close() stopped it
    v.close()
    with pytest.raises(VehicleError, match="closed"):
        v.send(STOP)


@pytest.mark.parametrize(
    "library, url",
    [
        ("pymavlink", "mavlink://udpin:127.0.0.1:14550"),
        ("cantools", "can://virtual/x?profile=agilex"),
        ("can", "can://virtual/x?profile=agilex"),
    ],
)
def test_a_missing_library_is_a_clear_error_not_an_import_traceback(library, url):
    import subprocess
    import sys

    code = (
        f"import sys; sys.modules[{library!r}] = None\n"
        "from drivers import open_vehicle, VehicleNotAvailableError\n"
        "try:\n"
        f"    open_vehicle({url!r})\n"
        "except VehicleNotAvailableError as e:\n"
        "    print('NOT AVAILABLE:', e)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=str(ROOT)
    )
    assert out.returncode == 0, out.stderr
    assert "NOT AVAILABLE:" in out.stdout
