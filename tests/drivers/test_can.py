"""The CAN skid-steer driver against simulated AgileX and ODrive bases on real python-can
buses: the virtual bus between threads, and the serial interface over a TCP socket to a
peer in another process."""

from __future__ import annotations

import math
import struct
import time

import can
import pytest

from drivers import (
    ConfigError,
    VehicleConnectionError,
    VehicleNotAvailableError,
    VehicleTimeoutError,
    VelocityCommand,
    open_vehicle,
)
from drivers.can.agilex import AgilexProfile
from drivers.can.odrive import ODriveProfile
from drivers.sim.can_peers import AgilexBasePeer, ODrivePairPeer
from tests.drivers.helpers import PeerProcess, drive_for, wait_for

_n = 0


def channel() -> str:
    global _n
    _n += 1
    return f"omniteleop-test-{_n}"


@pytest.fixture
def agilex():
    ch = channel()
    bus = can.Bus(interface="virtual", channel=ch)
    peer = AgilexBasePeer(bus).start()
    vehicle = open_vehicle(f"can://virtual/{ch}?profile=agilex")
    yield vehicle, peer
    vehicle.close()
    peer.close()
    bus.shutdown()


@pytest.fixture
def odrive():
    ch = channel()
    bus = can.Bus(interface="virtual", channel=ch)
    peer = ODrivePairPeer(bus, watchdog_s=0.3).start()
    vehicle = open_vehicle(f"can://virtual/{ch}?profile=odrive&track_m=0.45&wheel_radius_m=0.08")
    yield vehicle, peer
    vehicle.close()
    peer.close()
    bus.shutdown()


# ------------------------------------------------------------- byte-exact frames
def test_agilex_motion_frame_matches_the_worked_example():
    ((arb, data),) = AgilexProfile().motion_frames(VelocityCommand(0.15, yaw_rate_rad_s=-0.1))
    assert arb == 0x111 and data == bytes.fromhex("0096ff9c00000000")
    ((_, data),) = AgilexProfile().motion_frames(VelocityCommand(-1.234, yaw_rate_rad_s=0.5))
    assert struct.unpack(">hhhh", data) == (-1234, 500, 0, 0)


def test_odrive_set_input_vel_matches_the_worked_example():
    # axis 1 Set_Input_Vel(-2.5 rev/s, 0.25 Nm) is id 0x2D, data 00 00 20 c0 00 00 80 3e
    prof = ODriveProfile(left_node=0, right_node=1, wheel_radius_m=1 / (2 * math.pi), track_m=1.0)
    frames = dict(prof.motion_frames(VelocityCommand(-2.5)))
    assert frames[0x2D][:4] == bytes.fromhex("000020c0")
    msg = prof.db.get_message_by_frame_id(0x0D)
    assert msg.encode({"input_vel": -2.5, "input_torque_ff": 0.25}) == bytes.fromhex(
        "000020c00000803e"
    )
    # turning left: the right wheel runs faster by track * yaw rate
    frames = dict(prof.motion_frames(VelocityCommand(0.0, yaw_rate_rad_s=1.0)))
    left, right = (struct.unpack("<ff", frames[i])[0] for i in (0x0D, 0x2D))
    assert left == pytest.approx(-0.5) and right == pytest.approx(0.5)


# ------------------------------------------------------------------- AgileX base
def test_agilex_enables_can_control_then_drives_and_reports(agilex):
    vehicle, peer = agilex
    assert peer.frames(0x421)[0][0] == 0x01  # CAN control asked for before any motion
    assert wait_for(lambda: vehicle.telemetry().mode == "can", 1.0)
    drive_for(vehicle, VelocityCommand(0.5, yaw_rate_rad_s=0.2), 1.0)
    t = vehicle.telemetry()
    assert t.forward_m_s == pytest.approx(0.5, abs=0.01)
    assert t.yaw_rate_rad_s == pytest.approx(0.2, abs=0.01)
    assert t.battery_v == pytest.approx(25.6)
    assert t.armed and not t.faults and t.link_age_s < 0.1
    # odometry integrates the reported motion: compare with the base's pose at rest
    vehicle.stop()
    assert wait_for(
        lambda: peer.plant.state.forward_m_s == 0 and vehicle.telemetry().forward_m_s == 0, 2.0
    )
    time.sleep(0.1)
    t = vehicle.telemetry()
    st = peer.plant.state
    assert math.hypot(t.pose.x_m - st.x_m, t.pose.y_m - st.y_m) < 0.05
    assert abs(t.pose.yaw_rad - st.yaw_rad) < 0.02
    assert peer.counters["ignored_commands"] == 0
    assert t.counters.get("unknown_ids", 0) == 0 and t.counters.get("undecodable_frames", 0) == 0
    sent = peer.frames(0x111)
    assert len(sent) > 40  # streamed at 50 Hz while driving
    assert all(len(d) == 8 for d in sent)


def test_agilex_stops_by_itself_when_the_app_goes_quiet(agilex):
    vehicle, peer = agilex
    drive_for(vehicle, VelocityCommand(0.6), 0.5)
    quiet = time.monotonic()
    assert wait_for(lambda: peer.frames(0x111)[-1] == bytes(8), 1.5)
    stopped_after = time.monotonic() - quiet
    assert stopped_after <= 0.5 + 0.3  # the driver's own 0.5 s timeout
    assert vehicle.telemetry().counters["stale_stops"] == 1
    assert peer.counters["timeouts"] == 0  # the base never needed its own deadman


def test_agilex_base_in_standby_gets_reenabled_and_remote_control_is_respected(agilex):
    vehicle, peer = agilex
    peer.control_mode = 0  # the base rebooted into standby
    assert wait_for(lambda: peer.control_mode == 1, 2.0)
    assert vehicle.telemetry().counters["reenables"] >= 1
    peer.control_mode = 3  # the operator took the RC transmitter
    time.sleep(1.3)
    assert peer.control_mode == 3
    t = vehicle.telemetry()
    assert "remote control has the base" in t.faults and not t.armed


def test_agilex_unknown_and_malformed_frames_are_counted_not_fatal(agilex):
    vehicle, peer = agilex
    for arb, data in [(0x7FF, b"\x01"), (0x221, b"\x00\x01"), (0x123, bytes(8)), (0x241, bytes(8))]:
        peer.bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
    # an error frame (controller problems, not bus-off) is counted; the drive goes on
    peer.bus.send(can.Message(is_error_frame=True, arbitration_id=0x04, data=bytes(8)))
    assert wait_for(lambda: vehicle.telemetry().counters.get("error_frames", 0) == 1, 1.0)
    c = vehicle.telemetry().counters
    assert c["unknown_ids"] == 2 and c["undecodable_frames"] == 1 and c.get("bus_off", 0) == 0
    drive_for(vehicle, VelocityCommand(0.3), 0.5)
    assert vehicle.telemetry().forward_m_s == pytest.approx(0.3, abs=0.01)


def test_agilex_bus_off_stops_the_drive_until_resumed(agilex):
    """A bus-off error frame: the controller left the bus, frames may be lost both ways.
    The driver zeroes what it sends at once and stays stopped after the bus recovers,
    until the operator's deliberate resume."""
    vehicle, peer = agilex
    drive_for(vehicle, VelocityCommand(0.4), 0.3)
    assert struct.unpack(">h", peer.frames(0x111)[-1][:2])[0] == 400
    peer.bus.send(can.Message(is_error_frame=True, arbitration_id=0x40, data=bytes(8)))
    assert wait_for(lambda: vehicle.telemetry().counters.get("bus_off", 0) >= 1, 1.0)
    drive_for(vehicle, VelocityCommand(0.4), 0.2)
    assert peer.frames(0x111)[-1] == bytes(8)
    assert any("bus off" in f for f in vehicle.telemetry().faults)
    drive_for(vehicle, VelocityCommand(0.4), 0.5)  # the base answers all along: still stopped
    assert peer.frames(0x111)[-1] == bytes(8)
    vehicle.clear_faults()
    drive_for(vehicle, VelocityCommand(0.4), 0.3)
    assert struct.unpack(">h", peer.frames(0x111)[-1][:2])[0] == 400
    assert not any("bus off" in f for f in vehicle.telemetry().faults)


def test_agilex_silent_base_stops_the_driver_and_latches_until_cleared(agilex):
    vehicle, peer = agilex
    drive_for(vehicle, VelocityCommand(0.5), 0.4)
    peer.silent = True
    t_silent = time.monotonic()
    # the driver keeps being told to drive, but zeroes what it sends once feedback is stale
    while time.monotonic() - t_silent < 1.6:  # the feedback timeout is 1 s
        vehicle.send(VelocityCommand(0.5))
        time.sleep(0.02)
    assert peer.frames(0x111)[-1] == bytes(8)
    t = vehicle.telemetry()
    assert any("no feedback" in f for f in t.faults)
    peer.silent = False
    assert wait_for(lambda: vehicle.telemetry().link_age_s < 0.1, 1.0)
    drive_for(vehicle, VelocityCommand(0.5), 0.3)
    assert peer.frames(0x111)[-1] == bytes(8)  # back, but still stopped
    assert "feedback was lost: resume to drive again" in vehicle.telemetry().faults
    vehicle.clear_faults()
    assert wait_for(lambda: peer.frames(0x441), 0.5)  # the base's errors cleared too
    drive_for(vehicle, VelocityCommand(0.5), 0.3)
    assert struct.unpack(">h", peer.frames(0x111)[-1][:2])[0] == 500


def test_agilex_limits_are_enforced_in_the_frames(agilex):
    vehicle, peer = agilex
    sent = vehicle.send(VelocityCommand(9.0, yaw_rate_rad_s=-9.0))
    assert sent.forward_m_s == 1.5 and sent.yaw_rate_rad_s == -1.0
    want = struct.pack(">hhhh", 1500, -1000, 0, 0)
    assert wait_for(lambda: peer.frames(0x111)[-1:] == [want], 0.5)


# ------------------------------------------------------------------ ODrive pair
def test_odrive_closed_loop_velocity_odometry_and_idle_on_close():
    ch = channel()
    bus = can.Bus(interface="virtual", channel=ch)
    peer = ODrivePairPeer(bus).start()
    try:
        vehicle = open_vehicle(f"can://virtual/{ch}?profile=odrive")
        assert wait_for(lambda: vehicle.telemetry().armed, 1.0)
        assert peer.axis_state == [8, 8] and peer.control_mode == [2, 2]
        drive_for(vehicle, VelocityCommand(0.4, yaw_rate_rad_s=-0.5), 1.5)
        t = vehicle.telemetry()
        assert t.forward_m_s == pytest.approx(0.4, abs=0.02)
        assert t.yaw_rate_rad_s == pytest.approx(-0.5, abs=0.03)
        vehicle.stop()

        # compare once the plant is at rest: while it still rolls, the odometry lags it by
        # a feedback period (0.2 m/s x a few tens of ms), which is not what is tested here
        def at_rest() -> bool:
            st = peer.plant.state
            return st.yaw_rate_rad_s == 0 and st.forward_m_s == 0

        assert wait_for(at_rest, 2.0)
        time.sleep(0.1)
        t = vehicle.telemetry()
        st = peer.plant.state
        assert math.hypot(t.pose.x_m - st.x_m, t.pose.y_m - st.y_m) < 0.03
        assert abs(t.pose.yaw_rad - st.yaw_rad) < 0.03
        assert wait_for(lambda: vehicle.telemetry().battery_v == pytest.approx(24.0), 1.5)
        vehicle.close()
        assert wait_for(lambda: peer.axis_state == [1, 1], 0.5)  # left in idle
        assert peer.input_vel == [0.0, 0.0]
    finally:
        peer.close()
        bus.shutdown()


def test_odrive_watchdog_trips_when_the_host_dies_and_clears_on_resume(odrive):
    vehicle, peer = odrive
    drive_for(vehicle, VelocityCommand(0.3), 0.3)
    vehicle.stream._stop.set()  # the host process hangs: nothing reaches the axes
    assert wait_for(lambda: peer.counters["watchdog_trips"] == 2, 1.0)
    assert wait_for(lambda: any("watchdog" in f for f in vehicle.telemetry().faults), 1.0)
    assert not vehicle.telemetry().armed
    vehicle.clear_faults()
    assert wait_for(lambda: peer.axis_state == [8, 8], 1.0)


# ------------------------------------------------------- another process, serial over TCP
def test_serial_socket_peer_in_another_process_with_garbage_on_the_wire():
    peer = PeerProcess(
        "drivers.sim.can_peers",
        "agilex",
        "--listen",
        "127.0.0.1:0",
        "--garbage-every",
        "7",
        ready="listening on",
    )
    port = peer.first_line.strip().rsplit(":", 1)[1]
    try:
        vehicle = open_vehicle(f"can://serial/socket://127.0.0.1:{port}?profile=agilex")
        drive_for(vehicle, VelocityCommand(0.4, yaw_rate_rad_s=0.3), 1.5)
        t = vehicle.telemetry()
        assert t.forward_m_s == pytest.approx(0.4, abs=0.01)
        assert t.counters["malformed_frames"] > 3  # counted, ignored
        assert not t.faults
        vehicle.send(VelocityCommand())
        time.sleep(0.2)
        vehicle.close()
        out = peer.finish()
    finally:
        peer.kill()
    assert "host gone" in out
    x = float(out.split("pose x=")[1].split()[0])
    assert 0.3 < x < 0.7  # it drove about 0.4 m/s for 1.5 s less the start and the ramp


def test_dead_socket_stops_the_driver_with_a_clear_error():
    peer = PeerProcess(
        "drivers.sim.can_peers", "agilex", "--listen", "127.0.0.1:0", ready="listening on"
    )
    port = peer.first_line.strip().rsplit(":", 1)[1]
    vehicle = open_vehicle(f"can://serial/socket://127.0.0.1:{port}?profile=agilex")
    drive_for(vehicle, VelocityCommand(0.4), 0.3)
    peer.kill()  # the cable is pulled
    assert wait_for(lambda: vehicle.link.dead is not None, 2.0)
    with pytest.raises(VehicleConnectionError):
        vehicle.send(VelocityCommand(0.4))
    assert any("CAN bus down" in f for f in vehicle.telemetry().faults)
    vehicle.close()
    vehicle.close()


# ------------------------------------------------------------------ URLs and errors
def test_urls_and_options_fail_clearly():
    with pytest.raises(VehicleNotAvailableError, match="not available"):
        open_vehicle("can://nosuchinterface/can0?profile=agilex")
    with pytest.raises(ConfigError, match="unknown CAN profile"):
        open_vehicle("can://virtual/x?profile=tesla")
    with pytest.raises(ConfigError, match="does not take"):
        open_vehicle("can://virtual/x?profile=agilex&wheel_radius_m=0.1")
    with pytest.raises(ConfigError, match="interface>/<channel>"):
        open_vehicle("can://virtual")
    with pytest.raises(ConfigError):
        open_vehicle("can://virtual/x?profile=odrive&left_node=3&right_node=3")
    with pytest.raises(VehicleTimeoutError, match="no agilex base answered"):
        open_vehicle(f"can://virtual/{channel()}?profile=agilex&connect_timeout_s=0.3")


def test_one_odrive_axis_lost_stops_both_wheels(odrive):
    vehicle, peer = odrive
    drive_for(vehicle, VelocityCommand(0.4), 0.4)
    assert peer.input_vel[0] > 0 and peer.input_vel[1] > 0
    peer.muted.add(1)  # the right axis's cable is cut: it hears, but is not heard
    drive_for(vehicle, VelocityCommand(0.4), 0.6)
    assert peer.input_vel == [0.0, 0.0]  # the left wheel never drives alone
    assert vehicle.telemetry().counters["held_no_feedback"] > 0


def test_a_frame_cut_short_on_the_serial_stream_is_counted_and_survived():
    import socket
    import threading

    from drivers.sim.can_peers import SerialFramedSocket

    server = socket.create_server(("127.0.0.1", 0))
    port = server.getsockname()[1]
    box = {}

    def serve():
        conn, _ = server.accept()
        box["bus"] = SerialFramedSocket(conn)
        box["peer"] = AgilexBasePeer(box["bus"]).start()

    t = threading.Thread(target=serve)
    t.start()
    vehicle = open_vehicle(f"can://serial/socket://127.0.0.1:{port}?profile=agilex")
    t.join()
    try:
        drive_for(vehicle, VelocityCommand(0.2), 0.3)
        box["peer"].silent = True
        time.sleep(0.05)
        with box["bus"]._lock:
            box["bus"].conn.sendall(b"\xaa\x01\x02")  # start byte and 2 of 4 timestamp bytes
        time.sleep(0.3)  # nothing follows: the serial read times out mid-frame
        box["peer"].silent = False
        drive_for(vehicle, VelocityCommand(0.3), 0.5)
        t = vehicle.telemetry()
        assert vehicle.link.dead is None and t.link_age_s < 0.2
        assert t.counters["malformed_frames"] >= 1
        assert t.forward_m_s == pytest.approx(0.3, abs=0.01)
    finally:
        vehicle.close()
        box["peer"].close()
        box["bus"].shutdown()
        server.close()


def test_a_nan_encoder_estimate_is_counted_and_not_integrated(odrive):
    vehicle, peer = odrive
    drive_for(vehicle, VelocityCommand(0.2), 0.3)
    nan_frame = struct.pack("<ff", float("nan"), 1.0)
    peer.bus.send(can.Message(arbitration_id=0x09, data=nan_frame, is_extended_id=False))
    assert wait_for(lambda: vehicle.telemetry().counters.get("undecodable_frames", 0) == 1, 1.0)
    p = vehicle.telemetry().pose
    assert math.isfinite(p.x_m) and math.isfinite(p.yaw_rad)
