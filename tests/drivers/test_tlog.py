"""The .tlog beside a MAVLink session: every packet both ways, in the format pymavlink
(and QGroundControl, Mission Planner) read back."""

import socket
import struct
import time

from pymavlink import mavutil

from drivers import VelocityCommand, open_vehicle
from drivers.sim.mavlink_peer import MavlinkQuadrotorPeer
from tests.drivers.helpers import free_port, wait_for


def test_the_tlog_holds_both_directions_and_pymavlink_reads_it(tmp_path):
    path = tmp_path / "session.tlog"
    port = free_port(socket.SOCK_DGRAM)
    peer = MavlinkQuadrotorPeer(f"udpout:127.0.0.1:{port}", "ardupilot").start()
    t0 = time.time()
    try:
        with open_vehicle(f"mavlink://udpin:127.0.0.1:{port}") as vehicle:
            vehicle.start_tlog(path)
            vehicle.arm()
            vehicle.takeoff(0.5)
            assert wait_for(lambda: vehicle.telemetry().pose.z_m > 0.3, 10)
            for _ in range(10):
                vehicle.send(VelocityCommand(0.2))
                time.sleep(0.05)
    finally:
        peer.close()
    t1 = time.time()
    raw = path.read_bytes()
    stamp = struct.unpack(">Q", raw[:8])[0] / 1e6
    assert t0 - 1 <= stamp <= t1 + 1  # µs since the epoch, big-endian
    log = mavutil.mavlink_connection(str(path))
    kinds: dict[str, int] = {}
    sources: set[int] = set()
    while True:
        m = log.recv_match()
        if m is None:
            break
        kinds[m.get_type()] = kinds.get(m.get_type(), 0) + 1
        sources.add(m.get_srcSystem())
        assert t0 - 1 <= m._timestamp <= t1 + 1
    assert kinds.get("HEARTBEAT", 0) >= 2
    # ours: the setpoints and the commands; theirs: the vehicle's state
    assert kinds.get("SET_POSITION_TARGET_LOCAL_NED", 0) >= 10
    assert kinds.get("COMMAND_LONG", 0) >= 2
    assert kinds.get("LOCAL_POSITION_NED", 0) + kinds.get("GLOBAL_POSITION_INT", 0) > 0
    assert len(sources) >= 2
