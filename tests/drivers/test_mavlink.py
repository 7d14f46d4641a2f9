"""The MAVLink driver against a simulated autopilot built on pymavlink, over real UDP and
TCP sockets on 127.0.0.1 (in another process, and in a thread where the test must look
inside), and its bytes decoded by an independent implementation (node-mavlink)."""

from __future__ import annotations

import json
import math
import select
import shutil
import socket
import subprocess
import threading
import time

import pytest

from drivers import (
    CommandRejectedError,
    ConfigError,
    VehicleTimeoutError,
    VelocityCommand,
    open_vehicle,
)
from drivers.mavlink.codec import mavlink
from drivers.sim.mavlink_peer import MavlinkQuadrotorPeer
from tests.drivers.helpers import ROOT, PeerProcess, drive_for, free_port, wait_for
from tracking.frames import Pose

NODE_DIR = ROOT / "tests" / "drivers" / "node_mavlink"


def udp_pair():
    port = free_port(socket.SOCK_DGRAM)
    return f"udpout:127.0.0.1:{port}", f"mavlink://udpin:127.0.0.1:{port}"


@pytest.fixture
def ardupilot():
    peer_conn, url = udp_pair()
    peer = MavlinkQuadrotorPeer(peer_conn, "ardupilot").start()
    vehicle = open_vehicle(url + "?autopilot=ardupilot")
    yield vehicle, peer
    vehicle.close()
    peer.close()


def flying(vehicle, peer, alt_m=2.0):
    vehicle.takeoff(alt_m)
    assert wait_for(lambda: peer.plant.state.phase == "flying", 6.0), peer.plant.state
    assert wait_for(lambda: vehicle.telemetry().pose.z_m > alt_m - 0.1, 2.0)


# --------------------------------------------------------------- in a thread, inspected
def test_connects_with_ids_and_mavlink2_and_asks_for_telemetry(ardupilot):
    vehicle, peer = ardupilot
    assert (vehicle.target_system, vehicle.target_component) == (1, 1)
    assert vehicle.conn.mavlink20()
    # the telemetry it asked for arrives at the rates it asked for
    assert peer.intervals[mavlink.MAVLINK_MSG_ID_ATTITUDE] == pytest.approx(0.05)
    assert peer.intervals[mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED] == pytest.approx(0.05)
    assert wait_for(lambda: not math.isnan(vehicle.telemetry().battery_v), 2.0)
    assert vehicle.telemetry().battery_v == pytest.approx(16.4)
    assert wait_for(lambda: peer.gcs_heard >= 2, 2.5)  # GCS heartbeat at 1 Hz


def test_ardupilot_guided_takeoff_body_frame_velocity_and_land(ardupilot):
    vehicle, peer = ardupilot
    flying(vehicle, peer)
    assert vehicle.mode == "GUIDED" and vehicle.armed
    drive_for(vehicle, VelocityCommand(1.0, 0.5, 0.2, 0.3), 1.5)
    sp = peer.setpoints[-1]
    assert sp.coordinate_frame == mavlink.MAV_FRAME_BODY_OFFSET_NED
    assert sp.type_mask == 0x05C7 and (sp.target_system, sp.target_component) == (1, 1)
    assert (sp.vx, sp.vy, sp.vz, sp.yaw_rate) == pytest.approx((1.0, -0.5, -0.2, -0.3), abs=1e-6)
    t = vehicle.telemetry()
    assert t.forward_m_s == pytest.approx(1.0, abs=0.05)
    assert t.lateral_m_s == pytest.approx(0.5, abs=0.05)
    assert t.yaw_rate_rad_s == pytest.approx(0.3, abs=0.02)
    st = peer.plant.state
    assert math.hypot(t.pose.x_m - st.x_m, t.pose.y_m - st.y_m) < 0.2
    assert t.pose.yaw_rad == pytest.approx(st.yaw_rad, abs=0.05)
    vehicle.land()
    assert wait_for(lambda: peer.plant.state.phase == "landed", 8.0)
    assert wait_for(lambda: not vehicle.armed, 2.0)  # disarmed on touch-down


def test_stops_well_before_guid_timeout_when_the_app_goes_quiet(ardupilot):
    vehicle, peer = ardupilot
    flying(vehicle, peer)
    drive_for(vehicle, VelocityCommand(1.5), 1.0)
    quiet = time.monotonic()
    assert wait_for(lambda: peer.setpoints[-1].vx == 0.0, 1.0)
    assert time.monotonic() - quiet < 0.5 + 0.3  # the driver's 0.5 s, not ArduPilot's 3 s
    time.sleep(0.3)
    assert all(s.vx == 0.0 for s in peer.setpoints[-5:])  # and it keeps streaming zeros
    assert peer.counters["guid_timeouts"] == 0  # ArduPilot's own 3 s never came into it
    assert vehicle.telemetry().counters["stale_stops"] == 1


def test_denied_arming_is_a_typed_error_with_its_origin():
    peer_conn, url = udp_pair()
    peer = MavlinkQuadrotorPeer(peer_conn, "ardupilot", deny_arm=True).start()
    try:
        with open_vehicle(url) as vehicle:
            with pytest.raises(CommandRejectedError) as err:
                vehicle.takeoff(2.0)
            assert err.value.result == "DENIED" and err.value.origin == "ardupilot 1/1"
            assert "COMPONENT_ARM_DISARM" in str(err.value)
            assert wait_for(lambda: any("PreArm" in f for f in vehicle.telemetry().faults), 1.0)
            with pytest.raises(CommandRejectedError, match="UNSUPPORTED"):
                vehicle._command(mavlink.MAV_CMD_DO_FENCE_ENABLE, 1)
    finally:
        peer.close()


def test_no_vehicle_is_a_timeout_and_bad_urls_are_config_errors():
    _, url = udp_pair()
    with pytest.raises(VehicleTimeoutError, match="no vehicle heartbeat"):
        open_vehicle(url + "?heartbeat_timeout_s=0.6")
    with pytest.raises(ConfigError, match="does not take"):
        open_vehicle(url + "?speed=3")
    with pytest.raises(ConfigError, match="link_timeout_s"):
        open_vehicle(url + "?link_timeout_s=1")
    with pytest.raises(ConfigError, match="rate_hz"):
        open_vehicle(url + "?rate_hz=2")
    with pytest.raises(ConfigError, match="autopilot"):
        open_vehicle(url + "?autopilot=betaflight")


# ------------------------------------------------------------ peers in another process
def px4_peer_over_tcp(duration_s: float):
    """A simulated PX4 in another process, serving TCP on a free port."""
    port = free_port()
    peer = PeerProcess(
        "drivers.sim.mavlink_peer",
        "--connect",
        f"tcpin:127.0.0.1:{port}",
        "--autopilot",
        "px4",
        "--duration",
        str(duration_s),
        ready="mavlink peer",
    )
    return peer, port


def test_px4_offboard_over_tcp_with_a_peer_in_another_process():
    peer, port = px4_peer_over_tcp(duration_s=12)
    try:
        with open_vehicle(f"mavlink://tcp:127.0.0.1:{port}?autopilot=px4") as vehicle:
            vehicle.takeoff(1.5)  # pre-streams, OFFBOARD (the peer refuses it without), arms
            assert wait_for(lambda: vehicle.telemetry().pose.z_m > 1.4, 6.0)
            assert vehicle.mode == "OFFBOARD"
            drive_for(vehicle, VelocityCommand(0.8, yaw_rate_rad_s=-0.4), 1.5)
            t = vehicle.telemetry()
            assert t.forward_m_s == pytest.approx(0.8, abs=0.05)
            assert t.yaw_rate_rad_s == pytest.approx(-0.4, abs=0.03)
            vehicle.hold()
            assert wait_for(lambda: vehicle.mode == "AUTO.LOITER", 2.0)
            vehicle.land()
            assert wait_for(lambda: not vehicle.telemetry().armed, 8.0)
        out = peer.finish(15)
    finally:
        peer.kill()
    assert "mode AUTO.LAND armed False phase landed" in out, out


def test_garbage_and_a_silent_link_over_udp_with_a_peer_in_another_process():
    peer_conn, url = udp_pair()
    peer = PeerProcess(
        "drivers.sim.mavlink_peer",
        "--connect",
        peer_conn,
        "--garbage-every",
        "0.2",
        "--silent-after",
        "6",
        "--silent-for",
        "3.5",
        "--duration",
        "18",
        ready="mavlink peer",
    )
    try:
        with open_vehicle(url + "?link_timeout_s=2.0") as vehicle:
            flying_t0 = time.monotonic()
            vehicle.takeoff(1.0)
            assert wait_for(lambda: vehicle.telemetry().pose.z_m > 0.9, 5.0)
            drive_for(vehicle, VelocityCommand(0.5), 6.0 - (time.monotonic() - flying_t0) - 0.5)
            c = vehicle.telemetry().counters
            assert c["bad_packets"] + c["receive_errors_pymavlink"] > 5  # counted and ignored
            assert vehicle.telemetry().forward_m_s == pytest.approx(0.5, abs=0.05)
            # the peer goes silent: the alarm within the link timeout, motion held at zero
            assert wait_for(lambda: any("link lost" in f for f in vehicle.telemetry().faults), 3.5)
            drive_for(vehicle, VelocityCommand(0.5), 0.5)
            assert vehicle.telemetry().counters["held_link_lost"] > 0
            # it comes back: still stopped until the operator resumes
            assert wait_for(lambda: vehicle.telemetry().link_age_s < 0.5, 4.0)
            drive_for(vehicle, VelocityCommand(0.5), 1.0)
            t = vehicle.telemetry()
            assert abs(t.forward_m_s) < 0.05 and "link was lost: resume to fly on" in t.faults
            vehicle.clear_faults()
            drive_for(vehicle, VelocityCommand(0.5), 1.0)
            assert vehicle.telemetry().forward_m_s == pytest.approx(0.5, abs=0.05)
            assert vehicle.telemetry().counters["link_losses"] == 1
        out = peer.finish(15)
    finally:
        peer.kill()
    assert "done:" in out


# ------------------------------------------------- cross-check with node-mavlink's decoder
class UdpTap:
    """Sits between a vehicle (udpout to the tap) and the driver (udpin), recording what the
    driver sends."""

    def __init__(self, driver_port: int) -> None:
        self.vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_side.bind(("127.0.0.1", 0))
        self.port = self.vehicle_side.getsockname()[1]
        self.driver_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.driver_side.bind(("127.0.0.1", 0))
        self.driver = ("127.0.0.1", driver_port)
        self.vehicle = None
        self.from_driver = bytearray()
        self._stop = False
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop:
            ready, _, _ = select.select([self.vehicle_side, self.driver_side], [], [], 0.05)
            for s in ready:
                data, addr = s.recvfrom(65535)
                if s is self.vehicle_side:
                    self.vehicle = addr
                    self.driver_side.sendto(data, self.driver)
                else:
                    self.from_driver += data
                    if self.vehicle:
                        self.vehicle_side.sendto(data, self.vehicle)

    def close(self) -> None:
        self._stop = True
        self._t.join()
        self.vehicle_side.close()
        self.driver_side.close()


def node_decode(raw: bytes) -> list[dict]:
    if shutil.which("node") is None or not (NODE_DIR / "node_modules").exists():
        pytest.fail("node-mavlink is not installed: run `make test` (it runs npm ci)")
    out = subprocess.run(
        ["node", str(NODE_DIR / "decode.mjs")],
        input=raw,
        capture_output=True,
        check=True,
        timeout=60,
    ).stdout
    return [json.loads(line) for line in out.decode().splitlines()]


def test_node_mavlink_decodes_what_we_send():
    driver_port = free_port(socket.SOCK_DGRAM)
    tap = UdpTap(driver_port)
    peer = MavlinkQuadrotorPeer(f"udpout:127.0.0.1:{tap.port}", "ardupilot").start()
    try:
        with open_vehicle(f"mavlink://udpin:127.0.0.1:{driver_port}") as vehicle:
            flying(vehicle, peer, 1.0)
            drive_for(vehicle, VelocityCommand(0.75, -0.25, 0.125, -0.5), 0.5)
            vehicle.send_vision_pose(
                Pose(1.5, -2.0, 0.5, 0.01, -0.02, 1.2),
                covariance=[0.01 * (i + 1) for i in range(21)],
                stamp_us=123456789,
                reset_counter=3,
            )
            time.sleep(0.2)
    finally:
        peer.close()
        tap.close()
    packets = node_decode(bytes(tap.from_driver))
    summary = packets.pop()["summary"]
    assert summary["bad_crc"] == 0 and summary["unknown"] == 0 and summary["packets"] > 20
    assert all(p["version"] == 2 and p["crc_ok"] for p in packets)
    assert all((p["sysid"], p["compid"]) == (255, 190) for p in packets)
    by = {}
    for p in packets:
        by.setdefault(p["name"], []).append(p["fields"])
    hb = by["HEARTBEAT"][0]
    assert (hb["type"], hb["autopilot"]) == (mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID)
    driving = [f for f in by["SET_POSITION_TARGET_LOCAL_NED"] if f["vx"] != 0]
    assert driving
    sp = driving[-1]
    assert (
        sp["target_system"],
        sp["target_component"],
        sp["coordinate_frame"],
        sp["type_mask"],
    ) == (1, 1, 9, 1479)
    assert (sp["vx"], sp["vy"], sp["vz"], sp["yaw_rate"]) == (0.75, 0.25, -0.125, 0.5)
    commands = {f["command"]: f for f in by["COMMAND_LONG"]}
    assert commands[400]["param1"] == 1 and commands[400]["target_component"] == 1
    modes = [f["param2"] for f in by["COMMAND_LONG"] if f["command"] == 176]
    assert all(f["param1"] == 1 for f in by["COMMAND_LONG"] if f["command"] == 176)
    assert modes[0] == 4 and modes[-1] == 5  # GUIDED to fly; LOITER when closed in the air
    assert commands[22]["param7"] == 1.0
    assert commands[511]["param1"] in (1, 30, 32, 147)
    (vp,) = by["VISION_POSITION_ESTIMATE"]
    assert vp["usec"] == 123456789 and vp["reset_counter"] == 3
    # world (x north, y west, z up) -> NED: y and z flip, pitch and yaw flip
    assert (vp["x"], vp["y"], vp["z"]) == pytest.approx((1.5, 2.0, -0.5))
    assert (vp["roll"], vp["pitch"], vp["yaw"]) == pytest.approx((0.01, 0.02, -1.2))
    assert vp["covariance"] == pytest.approx([0.01 * (i + 1) for i in range(21)])


def test_px4_takeoff_is_refused_without_a_position_to_climb_by():
    port = free_port()
    peer = MavlinkQuadrotorPeer(f"tcpin:127.0.0.1:{port}", "px4", no_position=True).start()
    try:
        with open_vehicle(f"mavlink://tcp:127.0.0.1:{port}?autopilot=px4") as vehicle:
            assert vehicle.telemetry().counters["interval_refused"] == 1
            with pytest.raises(CommandRejectedError, match="no fresh LOCAL_POSITION_NED"):
                vehicle.takeoff(1.0)
            time.sleep(0.5)
            assert all(s.vz == 0 for s in peer.setpoints[-5:])  # it never climbed blind
    finally:
        peer.close()


def test_a_tcp_link_that_drops_mid_flight_stops_fast_and_says_so():
    peer, port = px4_peer_over_tcp(duration_s=30)
    try:
        vehicle = open_vehicle(f"mavlink://tcp:127.0.0.1:{port}?autopilot=px4")
        vehicle.takeoff(1.0)
        assert wait_for(lambda: vehicle.telemetry().pose.z_m > 0.9, 6.0)
        drive_for(vehicle, VelocityCommand(0.5), 0.5)
        peer.kill()  # the vehicle's end of the link is gone
        time.sleep(0.3)
        for _ in range(10):  # the app keeps sending for a while: never blocks
            t0 = time.monotonic()
            vehicle.send(VelocityCommand(0.5))
            assert time.monotonic() - t0 < 0.1
            time.sleep(0.05)
        t0 = time.monotonic()
        vehicle.stop()
        assert time.monotonic() - t0 < 0.1
        assert wait_for(lambda: any("link lost" in f for f in vehicle.telemetry().faults), 4.0)
        t0 = time.monotonic()
        vehicle.close()  # no hold is tried on a dead link; nothing raises
        assert time.monotonic() - t0 < 2.0
    finally:
        peer.kill()


def test_out_of_range_telemetry_is_counted_and_not_used(ardupilot):
    vehicle, peer = ardupilot
    assert wait_for(lambda: vehicle.telemetry().counters.get("packets_missed", 0) >= 0, 1.0)
    nan = float("nan")

    def counted() -> bool:
        # sent between the peer's own messages (one sender numbers them), and again while
        # none is counted: a loaded machine's socket may drop a datagram (packets_missed)
        for _ in range(3):
            peer.inject(lambda mav: mav.local_position_ned_send(0, nan, 1.0, -2.0, 0.0, nan, 0.0))
            peer.inject(lambda mav: mav.attitude_send(0, 0.1, nan, 0.0, 0.0, 0.0, 0.0))
        return wait_for(lambda: vehicle.telemetry().counters.get("non_finite_values", 0) >= 6, 2.0)

    assert any(counted() for _ in range(4))
    p = vehicle.telemetry().pose
    assert all(math.isfinite(v) for v in (p.x_m, p.y_m, p.z_m, p.roll_rad, p.pitch_rad))
