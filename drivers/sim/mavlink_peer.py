"""A simulated quadrotor autopilot on pymavlink, to test the MAVLink driver against.

It keeps the rules a driver must live with: heartbeats at 1 Hz; modes by DO_SET_MODE
(ArduCopter custom modes, or PX4 main/sub modes); arming and take-off only where the
autopilot allows them; velocity setpoints honoured only in GUIDED / OFFBOARD, in the
body frames; ArduPilot's GUID_TIMEOUT (3 s, then the velocity is zeroed) and PX4's
offboard rules (a setpoint stream for > 1 s before OFFBOARD; a stream that drops below
2 Hz falls back to AUTO.LOITER); SET_MESSAGE_INTERVAL; a COMMAND_ACK for every command.
Misbehaviour for tests: refuse arming, go silent, mix garbage and CRC-broken packets in.

    python -m drivers.sim.mavlink_peer --connect udpout:127.0.0.1:14550 --autopilot px4
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import threading
import time
from collections import Counter
from dataclasses import replace

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from drivers.base import STOP, VelocityCommand  # noqa: E402
from drivers.mavlink.codec import (  # noqa: E402
    ARDUPILOT_MODE_IDS,
    ARDUPILOT_MODES,
    mavlink,
    mode_name,
    ned_rpy_from_world,
    px4_custom_mode,
)
from drivers.sim import quadrotor as quad  # noqa: E402

GUID_TIMEOUT_S = 3.0
PX4_OFFBOARD_LOSS_S = 0.5  # below 2 Hz
PX4_PRESTREAM_S = 1.0
VELOCITY_FRAMES = {
    mavlink.MAV_FRAME_LOCAL_NED,
    mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
    mavlink.MAV_FRAME_BODY_NED,
    mavlink.MAV_FRAME_BODY_OFFSET_NED,
}


class FreeQuadrotor:
    """A quadrotor stepped on the peer's own wall clock."""

    def __init__(self) -> None:
        self.params = quad.QuadrotorParams()
        self.state = quad.QuadrotorState(z_m=self.params.rest_height_m)
        self.cmd = STOP
        self._lock = threading.Lock()

    def apply(self, action) -> None:
        with self._lock:
            self.state = action(self.state)

    def set_command(self, cmd: VelocityCommand) -> None:
        self.cmd = cmd

    def advance(self, dt_s: float) -> None:
        with self._lock:
            self.state = quad.step_quadrotor(self.state, self.cmd, dt_s, self.params)


class SimulationQuadrotor:
    """A Simulation with a QuadrotorBody that its camera steps."""

    def __init__(self, sim) -> None:
        self.sim = sim
        self.params = sim.params

    @property
    def state(self):
        return self.sim.state

    def apply(self, action) -> None:
        self.sim.apply(action)

    def set_command(self, cmd: VelocityCommand) -> None:
        self.sim.set_command(cmd)

    def advance(self, dt_s: float) -> None:
        pass


class MavlinkQuadrotorPeer:
    def __init__(
        self,
        connection: str,
        autopilot: str = "ardupilot",
        plant=None,
        system_id: int = 1,
        deny_arm: bool = False,
        garbage_every_s: float = 0.0,
        px4_stream_rule: bool = True,
        no_position: bool = False,
    ) -> None:
        self.conn = mavutil.mavlink_connection(
            connection, source_system=system_id, source_component=1, dialect="common"
        )
        self.autopilot = autopilot
        self.plant = plant or FreeQuadrotor()
        self.deny_arm = deny_arm
        self.garbage_every_s = garbage_every_s
        self.px4_stream_rule = px4_stream_rule
        self.no_position = no_position  # no local position estimate (no GPS, no flow)
        self.silent = False
        self.counters: Counter[str] = Counter()
        self.intervals: dict[int, float] = {}  # msg id -> period s (set by the GCS)
        self._next_send: dict[int, float] = {}
        self.custom_mode = (
            ARDUPILOT_MODE_IDS["STABILIZE"] if autopilot == "ardupilot" else px4_custom_mode(3)
        )  # POSCTL
        self.gcs_heard = 0
        self.setpoints: list = []  # every SET_POSITION_TARGET_LOCAL_NED received
        self.commands: list[tuple[int, int]] = []  # (command, result) answered
        self.last_setpoint_s = -math.inf
        self.stream_since_s = math.inf
        self._velocity_active = False
        self._stop = threading.Event()
        self._send_lock = threading.Lock()
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="mavlink-peer", daemon=True)

    # ------------------------------------------------------------------ modes
    @property
    def mode(self) -> str:
        return mode_name(self.autopilot, self.custom_mode)

    def _velocity_mode(self) -> bool:
        return self.mode == ("GUIDED" if self.autopilot == "ardupilot" else "OFFBOARD")

    def start(self) -> MavlinkQuadrotorPeer:
        self._thread.start()
        return self

    def _run(self) -> None:
        last = time.monotonic()
        next_hb = next_garbage = last
        while not self._stop.is_set():
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.01)
            except Exception:
                self.counters["receive_errors"] += 1
                msg = None
            now = time.monotonic()
            with self._send_lock:  # what inject() sends never shares a sequence number
                if msg is not None:
                    try:
                        self._handle(msg, now)
                    except (ValueError, OverflowError, AttributeError):  # NaN mode numbers
                        self.counters["bad_commands"] += 1
                self.plant.advance(now - last)
                last = now
                self._rules(now)
                if self.silent:
                    continue
                if now >= next_hb:
                    next_hb = now + 1.0
                    self._heartbeat()
                self._telemetry(now)
                if self.garbage_every_s and now >= next_garbage:
                    next_garbage = now + self.garbage_every_s
                    self._garbage()

    def inject(self, send) -> None:
        """Send what send(mav) sends, from any thread, between the peer's own messages:
        two threads sending through one connection can number two messages alike, and
        the vehicle rightly takes the second for a repeat (late_packets)."""
        with self._send_lock:
            send(self.conn.mav)

    def _heartbeat(self) -> None:
        st = self.plant.state
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            mavlink.MAV_MODE_FLAG_SAFETY_ARMED if st.armed else 0
        )
        ap = (
            mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            if self.autopilot == "ardupilot"
            else mavlink.MAV_AUTOPILOT_PX4
        )
        status = mavlink.MAV_STATE_ACTIVE if st.armed else mavlink.MAV_STATE_STANDBY
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, ap, base, self.custom_mode, status)

    def _garbage(self) -> None:
        raw = self.conn.mav.heartbeat_encode(2, 3, 0, 0, 0).pack(self.conn.mav)
        broken = bytearray(raw)
        broken[-1] ^= 0xFF  # CRC error
        # a truncated packet, padding, one with a CRC error, junk; the truncated one is not
        # left at the end, where pymavlink would take the next datagram's packet into it
        self.conn.write(raw[:7] + bytes(32) + bytes(broken) + bytes([0x13, 0x37, 0x00, 0x42]))
        self.counters["garbage_sent"] += 1

    def _text(self, severity: int, text: str) -> None:
        if not self.silent:
            self.conn.mav.statustext_send(severity, text.encode()[:50])

    def _telemetry(self, now: float) -> None:
        st = self.plant.state
        t_ms = int((now - self._t0) * 1000)
        for msg_id, period in self.intervals.items():
            if period <= 0 or now < self._next_send.get(msg_id, 0.0):
                continue
            self._next_send[msg_id] = now + period
            if msg_id == mavlink.MAVLINK_MSG_ID_ATTITUDE:
                r, p, y = ned_rpy_from_world(st.roll_rad, st.pitch_rad, st.yaw_rad)
                self.conn.mav.attitude_send(t_ms, r, p, y, 0.0, 0.0, -st.yaw_rate_rad_s)
            elif msg_id == mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
                self.conn.mav.local_position_ned_send(
                    t_ms,
                    st.x_m,
                    -st.y_m,
                    -(st.z_m - self.plant.params.rest_height_m),
                    st.vx_m_s,
                    -st.vy_m_s,
                    -st.vz_m_s,
                )
            elif msg_id == mavlink.MAVLINK_MSG_ID_SYS_STATUS:
                self.conn.mav.sys_status_send(0, 0, 0, 500, 16400, -1, 80, 0, 0, 0, 0, 0, 0)
            elif msg_id == mavlink.MAVLINK_MSG_ID_BATTERY_STATUS:
                self.conn.mav.battery_status_send(
                    0, 0, 0, 2500, [16400] + [65535] * 9, -1, -1, -1, 80
                )

    # ---------------------------------------------------------------- rules
    def _rules(self, now: float) -> None:
        st = self.plant.state
        if (
            self._velocity_active
            and now - self.last_setpoint_s > GUID_TIMEOUT_S
            and self.autopilot == "ardupilot"
        ):
            self.plant.set_command(STOP)  # GUID_TIMEOUT: velocity targets zeroed
            self._velocity_active = False
            self.counters["guid_timeouts"] += 1
        if (
            self.autopilot == "px4"
            and self.mode == "OFFBOARD"
            and st.flying
            and now - self.last_setpoint_s > PX4_OFFBOARD_LOSS_S
        ):
            self.custom_mode = px4_custom_mode(4, 3)  # failsafe: AUTO.LOITER
            self.plant.set_command(STOP)
            self.plant.apply(quad.hold)
            self.counters["offboard_lost"] += 1
            self._text(mavlink.MAV_SEVERITY_WARNING, "Offboard signal lost: holding")
        if now - self.last_setpoint_s > PX4_OFFBOARD_LOSS_S:
            self.stream_since_s = math.inf
        if not st.flying and self.mode in ("LAND", "AUTO.LAND") and not st.armed:
            pass  # landed and disarmed: stays in LAND, as autopilots do

    def _ack(self, command: int, result: int) -> None:
        self.commands.append((command, result))
        self.conn.mav.command_ack_send(command, result)

    def _handle(self, msg, now: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.counters["bad_packets"] += 1
            return
        if kind == "HEARTBEAT":
            self.gcs_heard += 1
            return
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            self._setpoint(msg, now)
        elif kind == "COMMAND_LONG":
            if msg.target_system != self.conn.mav.srcSystem or msg.target_component not in (0, 1):
                self.counters["not_for_us"] += 1
                return
            self._command(msg, now)
        elif kind == "VISION_POSITION_ESTIMATE":
            self.counters["vision_estimates"] += 1
            self.last_vision = msg
        else:
            self.counters[f"ignored_{kind}"] += 1

    def _setpoint(self, msg, now: float) -> None:
        self.setpoints.append(msg)
        if msg.target_system != self.conn.mav.srcSystem or msg.target_component != 1:
            self.counters["setpoint_not_for_us"] += 1
            return
        if msg.coordinate_frame not in VELOCITY_FRAMES:
            self.plant.set_command(STOP)  # ArduCopter stops on a frame it does not know
            self.counters["bad_frame"] += 1
            return
        if self.stream_since_s == math.inf:
            self.stream_since_s = now
        self.last_setpoint_s = now
        if not self._velocity_mode():
            self.counters["setpoint_outside_velocity_mode"] += 1
            return
        if msg.coordinate_frame not in (
            mavlink.MAV_FRAME_BODY_NED,
            mavlink.MAV_FRAME_BODY_OFFSET_NED,
        ):
            self.counters["setpoint_local_frame"] += 1  # fine for a real vehicle; unused here
            return
        if not all(math.isfinite(v) for v in (msg.vx, msg.vy, msg.vz, msg.yaw_rate)):
            self.counters["setpoint_not_finite"] += 1
            return
        if self.autopilot == "ardupilot" and self.plant.state.phase == "takeoff":
            self.plant.apply(quad.hold)  # as ArduCopter: velocity control ends the take-off
            self.counters["takeoff_cancelled"] += 1
        self.plant.set_command(VelocityCommand(msg.vx, -msg.vy, -msg.vz, -msg.yaw_rate))
        self._velocity_active = True

    def _command(self, msg, now: float) -> None:
        c = msg.command
        st = self.plant.state
        A = mavlink
        if c == A.MAV_CMD_COMPONENT_ARM_DISARM:
            if msg.param1 == 1:
                if self.deny_arm:
                    self._text(A.MAV_SEVERITY_CRITICAL, "Arm: PreArm checks failed")
                    return self._ack(c, A.MAV_RESULT_DENIED)
                if self.autopilot == "ardupilot" and self.mode not in (
                    "GUIDED",
                    "LOITER",
                    "STABILIZE",
                    "ALT_HOLD",
                ):
                    return self._ack(c, A.MAV_RESULT_DENIED)
                self.plant.apply(lambda s: quad.arm(s, True))
                self._text(A.MAV_SEVERITY_INFO, "Arming motors")
            else:
                try:
                    self.plant.apply(lambda s: quad.arm(s, False))
                except ValueError:
                    return self._ack(c, A.MAV_RESULT_DENIED)
            return self._ack(c, A.MAV_RESULT_ACCEPTED)
        if c == A.MAV_CMD_NAV_TAKEOFF:
            if self.autopilot != "ardupilot" or self.mode != "GUIDED" or not st.armed or st.flying:
                return self._ack(c, A.MAV_RESULT_FAILED)
            try:
                self.plant.apply(
                    lambda s: replace(
                        quad.takeoff(
                            s, msg.param7 + self.plant.params.rest_height_m, self.plant.params
                        )
                    )
                )
            except ValueError:
                return self._ack(c, A.MAV_RESULT_DENIED)
            return self._ack(c, A.MAV_RESULT_ACCEPTED)
        if c == A.MAV_CMD_DO_SET_MODE:
            return self._set_mode(msg, now)
        if c == A.MAV_CMD_SET_MESSAGE_INTERVAL:
            msg_id, interval_us = int(msg.param1), msg.param2
            if msg_id not in (
                A.MAVLINK_MSG_ID_SYS_STATUS,
                A.MAVLINK_MSG_ID_ATTITUDE,
                A.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
                A.MAVLINK_MSG_ID_BATTERY_STATUS,
            ) or (self.no_position and msg_id == A.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
                return self._ack(c, A.MAV_RESULT_UNSUPPORTED)
            self.intervals[msg_id] = -1 if interval_us < 0 else max(interval_us, 1e4) / 1e6
            return self._ack(c, A.MAV_RESULT_ACCEPTED)
        return self._ack(c, A.MAV_RESULT_UNSUPPORTED)

    def _set_mode(self, msg, now: float) -> None:
        c = msg.command
        A = mavlink
        st = self.plant.state
        if self.autopilot == "ardupilot":
            new = int(msg.param2)
            if new not in ARDUPILOT_MODES:
                return self._ack(c, A.MAV_RESULT_UNSUPPORTED)
            name = ARDUPILOT_MODES[new]
        else:
            main, sub = int(msg.param2), int(msg.param3)
            new = px4_custom_mode(main, sub if main == 4 else 0)
            name = mode_name("px4", new)
            if (
                name == "OFFBOARD"
                and self.px4_stream_rule
                and (
                    now - self.stream_since_s < PX4_PRESTREAM_S
                    or now - self.last_setpoint_s > PX4_OFFBOARD_LOSS_S
                )
            ):
                self._text(A.MAV_SEVERITY_WARNING, "Switching to Offboard rejected: no stream")
                return self._ack(c, A.MAV_RESULT_TEMPORARILY_REJECTED)
        self.custom_mode = new
        self.plant.set_command(STOP)
        if name in ("LAND", "AUTO.LAND"):
            self.plant.apply(quad.land)
        elif name in ("LOITER", "AUTO.LOITER", "RTL", "AUTO.RTL") and st.flying:
            self.plant.apply(quad.hold)
        elif name in ("GUIDED", "OFFBOARD") and st.flying:
            self.plant.apply(quad.hold)  # ends a take-off or landing where it is
        self._ack(c, A.MAV_RESULT_ACCEPTED)

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
        self.conn.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m drivers.sim.mavlink_peer",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--connect", required=True, help="pymavlink connection string")
    ap.add_argument("--autopilot", choices=("ardupilot", "px4"), default="ardupilot")
    ap.add_argument("--deny-arm", action="store_true")
    ap.add_argument("--garbage-every", type=float, default=0.0, help="s between junk bursts")
    ap.add_argument(
        "--silent-after",
        type=float,
        default=None,
        help="s from the first GCS heartbeat until it goes quiet",
    )
    ap.add_argument("--silent-for", type=float, default=math.inf, help="s it stays quiet")
    ap.add_argument("--duration", type=float, default=120.0, help="s before it exits")
    args = ap.parse_args(argv)
    peer = MavlinkQuadrotorPeer(
        args.connect, args.autopilot, deny_arm=args.deny_arm, garbage_every_s=args.garbage_every
    ).start()
    print(f"mavlink peer ({args.autopilot}) on {args.connect}", flush=True)
    t0 = time.monotonic()
    heard_s = None  # silence is timed from the first GCS heartbeat
    try:
        while time.monotonic() - t0 < args.duration:
            time.sleep(0.05)
            if heard_s is None and peer.gcs_heard:
                heard_s = time.monotonic()
            if args.silent_after is not None and heard_s is not None:
                t = time.monotonic() - heard_s - args.silent_after
                peer.silent = 0 <= t < args.silent_for
    except KeyboardInterrupt:
        pass
    st = peer.plant.state
    print(
        f"done: mode {peer.mode} armed {st.armed} phase {st.phase} pos ({st.x_m:.2f}, "
        f"{st.y_m:.2f}, {st.z_m:.2f}) setpoints {len(peer.setpoints)} "
        f"counters {dict(peer.counters)}",
        flush=True,
    )
    peer.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
