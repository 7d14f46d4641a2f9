"""mavlink://<pymavlink connection>?autopilot=ardupilot|px4: a quadrotor over MAVLink 2.

    mavlink://udpin:127.0.0.1:14550?autopilot=ardupilot
    mavlink://tcp:127.0.0.1:5760?autopilot=px4

The driver waits for the vehicle's heartbeat, sends a GCS heartbeat at 1 Hz, asks for its
telemetry with SET_MESSAGE_INTERVAL, and streams velocity + yaw-rate setpoints
(SET_POSITION_TARGET_LOCAL_NED, body frame) at rate_hz from its own thread. The command
in force goes to zero when the app stops sending for command_timeout_s: it never relies
on ArduPilot's 3 s GUID_TIMEOUT. No heartbeat for link_timeout_s is a lost link: the
driver says so and streams zeros, and after the link comes back it stays stopped until
the operator's clear_faults(). COMMAND_ACK results become typed errors naming who
answered. Frames and conventions: drivers/mavlink_codec.py.
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
from collections import Counter, deque

from drivers.base import AIR_COMMANDS, STOP, Capabilities, Telemetry, Vehicle, VelocityCommand
from drivers.errors import CommandRejectedError, VehicleConnectionError, VehicleTimeoutError
from drivers.link import LinkMonitor
from drivers.mavlink.codec import (
    ARDUPILOT_MODE_IDS,
    RESULT_NAMES,
    VELOCITY_YAW_RATE_MASK,
    body_ned_velocity,
    mavlink,
    mode_name,
    ned_from_world,
    ned_rpy_from_world,
    rpy_from_ned,
    world_from_ned,
)
from drivers.streaming import SetpointStream
from tracking.errors import ConfigError
from tracking.frames import Pose

GCS_COMPONENT = mavlink.MAV_COMP_ID_MISSIONPLANNER
TELEMETRY_HZ = {  # message id -> rate asked for
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 20.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
}
STATE_FIELDS = {
    "ATTITUDE": ("roll", "pitch", "yaw", "yawspeed"),
    "LOCAL_POSITION_NED": ("x", "y", "z", "vx", "vy", "vz"),
}
PX4_OFFBOARD = 6
PX4_AUTO, PX4_LOITER, PX4_RTL, PX4_LAND = 4, 3, 5, 6
PX4_PRESTREAM_S = 1.2  # PX4 wants setpoints for > 1 s before it enters OFFBOARD


class MavlinkQuadrotor(Vehicle):
    def __init__(
        self,
        connection: str,
        autopilot: str = "ardupilot",
        rate_hz: float = 20.0,
        command_timeout_s: float = 0.5,
        link_timeout_s: float = 3.0,
        heartbeat_timeout_s: float = 10.0,
        ack_timeout_s: float = 1.5,
        max_horizontal_m_s: float = 3.0,
        max_vertical_m_s: float = 1.0,
        max_yaw_rate_rad_s: float = 1.5,
        source_system: int = 255,
        baud: int = 57600,
    ) -> None:
        super().__init__()
        from pymavlink import mavutil

        if autopilot not in ("ardupilot", "px4"):
            raise ConfigError(f"autopilot must be ardupilot or px4, got {autopilot!r}")
        self.autopilot = autopilot
        self.kind = f"mavlink://{connection}?autopilot={autopilot}"
        self.capabilities = Capabilities(
            "air",
            max_horizontal_m_s,
            max_yaw_rate_rad_s,
            max_horizontal_m_s,
            max_vertical_m_s,
            command_timeout_s,
            AIR_COMMANDS,
        )
        self.ack_timeout_s = ack_timeout_s
        self.counters: Counter[str] = Counter()
        self.statustext: deque[tuple[float, int, str]] = deque(maxlen=50)
        self.link = LinkMonitor(link_timeout_s)
        self.packets = LinkMonitor(math.inf)  # sequence numbers of everything heard
        self._acks: dict[int, tuple[int, int]] = {}  # command -> (result, sysid/compid)
        self._ack_cv = threading.Condition()
        self._state_lock = threading.Lock()
        self._hb = None
        self._att = None
        self._pos = None
        self._battery_v = math.nan
        self._boot = time.monotonic()
        self._next_gcs_heartbeat = 0.0
        self._climb_to_m: float | None = None
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        try:
            self.conn = mavutil.mavlink_connection(
                connection,
                source_system=source_system,
                source_component=GCS_COMPONENT,
                dialect="common",
                baud=baud,
                autoreconnect=False,  # its reconnect blocks every writer for seconds
            )
        except Exception as exc:  # pymavlink raises OSError, socket errors, ValueError...
            raise VehicleConnectionError(f"{self.kind}: cannot open: {exc}") from exc
        self._udp = isinstance(self.conn, mavutil.mavudp)  # datagrams: parsed one by one
        if not self.conn.mavlink20():
            self.conn.close()
            raise VehicleConnectionError("pymavlink was loaded for MAVLink 1: set MAVLINK20=1")
        self.target_system = 0
        self.target_component = 0
        self._pos_s = -math.inf
        self._ap_takeoff: tuple[float, float] | None = None  # ArduPilot: (alt m, deadline)
        self._climb_deadline = 0.0
        try:
            self._wait_for_vehicle(heartbeat_timeout_s)
        except BaseException:
            self._close_conn()
            raise
        self._rx = threading.Thread(target=self._read_loop, name="mavlink-rx", daemon=True)
        self._rx.start()
        self.stream = SetpointStream(self._emit, rate_hz, command_timeout_s, name="mavlink-tx")
        self.stream.start()
        self._stream_started = time.monotonic()
        try:
            for msg_id, hz in TELEMETRY_HZ.items():
                try:
                    self._command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
                except (CommandRejectedError, VehicleTimeoutError) as exc:
                    self.counters["interval_refused"] += 1  # it comes at its default rate
                    self.statustext.append((time.monotonic(), 4, f"message interval: {exc}"))
        except BaseException:  # e.g. Ctrl-C: leave no thread streaming behind
            self.close()
            raise

    # ------------------------------------------------------------------ link
    def _write(self, fn, *args) -> None:
        """Send one packet; a failing socket is counted, never blocks or raises (the
        heartbeat watch reports a dead link)."""
        with self._write_lock:
            try:
                fn(*args)
            except (OSError, AttributeError, ValueError):
                self.counters["write_errors"] += 1

    def _close_conn(self) -> None:
        try:
            self.conn.close()
        except Exception:  # a half-dead socket: nothing more to release
            pass

    def _gcs_heartbeat(self) -> None:
        self._write(
            self.conn.mav.heartbeat_send,
            mavlink.MAV_TYPE_GCS,
            mavlink.MAV_AUTOPILOT_INVALID,
            0,
            0,
            mavlink.MAV_STATE_ACTIVE,
        )

    def _wait_for_vehicle(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self._gcs_heartbeat()  # udpin learns nothing until the vehicle talks; tcp/udpout do
            msg = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            # the autopilot's own heartbeat, not a GCS's, a camera's or a companion's
            if (
                msg is None
                or msg.type == mavlink.MAV_TYPE_GCS
                or msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID
            ):
                continue
            want = {
                "ardupilot": mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                "px4": mavlink.MAV_AUTOPILOT_PX4,
            }[self.autopilot]
            if msg.autopilot != want:
                raise ConfigError(
                    f"{self.kind}: the vehicle's autopilot is "
                    f"{mavlink.enums['MAV_AUTOPILOT'][msg.autopilot].name}, not "
                    f"{self.autopilot} (its modes would be misread): fix ?autopilot="
                )
            # pymavlink leaves target_component at 0: take the autopilot's own
            self.target_system = msg.get_srcSystem()
            self.target_component = msg.get_srcComponent()
            self._on_message(msg)
            return
        raise VehicleTimeoutError(f"{self.kind}: no vehicle heartbeat within {timeout_s} s")

    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                if self._udp:
                    for msg in self._datagram_messages():
                        self._on_message(msg)
                    continue
                msg = self.conn.recv_match(blocking=True, timeout=0.05)
                if msg is not None:
                    self._on_message(msg)
            except Exception:  # a broken packet, a dropped socket: counted; the watch decides
                self.counters["receive_errors"] += 1
                time.sleep(0.01)

    def _datagram_messages(self) -> list:
        """The messages of one UDP datagram, parsed on its own. A datagram holds whole
        messages: parsed as one byte stream (pymavlink's way), a junk datagram's stray
        start byte and length would swallow the valid packets of the next ones, and noise
        alone could starve the heartbeat watch. What a datagram leaves unparsed is
        dropped with it (counted)."""
        if not select.select([self.conn.port], [], [], 0.05)[0]:
            return []
        data = self.conn.recv()  # one datagram; udpin learns where the vehicle is
        if not data:
            return []
        mav = self.conn.mav
        _reset_parser(mav)
        msgs = mav.parse_buffer(data) or []
        if mav.buf_len():
            self.counters["truncated_packets"] += 1
        _reset_parser(mav)
        for m in msgs:
            self.conn.post_message(m)  # pymavlink's own bookkeeping, as recv_match does
        return msgs

    def start_tlog(self, path) -> None:
        """Log every packet received and sent to a .tlog at path (drivers/tlog.py)."""
        from drivers.mavlink.tlog import TlogWriter

        self.stop_tlog()
        self._tlog = TlogWriter(path)
        self.conn.mav.set_send_callback(self._log_sent)

    def stop_tlog(self) -> None:
        tlog, self._tlog = getattr(self, "_tlog", None), None
        if tlog is not None:
            tlog.close()

    def _log_sent(self, msg) -> None:
        tlog = getattr(self, "_tlog", None)
        if tlog is not None:
            tlog.write(msg.get_msgbuf())

    def _on_message(self, msg) -> None:
        kind = msg.get_type()
        tlog = getattr(self, "_tlog", None)
        if tlog is not None and kind != "BAD_DATA":
            tlog.write(msg.get_msgbuf())
        if kind == "BAD_DATA":
            self.counters["bad_packets"] += 1
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if src[0] != self.target_system:
            self.counters["other_systems"] += 1
            return
        if not self.packets.heard(src, msg.get_seq()):
            self.counters["late_packets"] += 1  # replayed, repeated or overtaken: not news
            return
        if kind == "HEARTBEAT":
            if src[1] != self.target_component:
                return  # a camera or gimbal of the same system
            self.link.heard()
            with self._state_lock:
                self._hb = msg
        elif kind in ("ATTITUDE", "LOCAL_POSITION_NED") and not all(
            math.isfinite(getattr(msg, f)) for f in STATE_FIELDS[kind]
        ):
            self.counters["non_finite_values"] += 1  # never steer or draw by a NaN
        elif kind == "ATTITUDE":
            with self._state_lock:
                self._att = msg
        elif kind == "LOCAL_POSITION_NED":
            with self._state_lock:
                self._pos = msg
                self._pos_s = time.monotonic()
        elif kind == "SYS_STATUS":
            if msg.voltage_battery != 65535:
                self._battery_v = msg.voltage_battery / 1000.0
        elif kind == "BATTERY_STATUS":
            if math.isnan(self._battery_v) and msg.voltages[0] != 65535:
                self._battery_v = msg.voltages[0] / 1000.0
        elif kind == "STATUSTEXT":
            self.statustext.append((time.monotonic(), msg.severity, msg.text))
        elif kind == "COMMAND_ACK":
            to = (getattr(msg, "target_system", 0), getattr(msg, "target_component", 0))
            if to[0] not in (0, self.conn.mav.srcSystem) or to[1] not in (0, GCS_COMPONENT):
                return  # another GCS's answer
            with self._ack_cv:
                self._acks[msg.command] = (msg.result, src)
                self._ack_cv.notify_all()

    # ------------------------------------------------------------- commands
    def _command(self, command: int, *params: float, retries: int = 3) -> None:
        """COMMAND_LONG with retries; raises CommandRejectedError / VehicleTimeoutError."""
        p = list(params) + [0.0] * (7 - len(params))
        name = (
            mavlink.enums["MAV_CMD"][command].name
            if command in mavlink.enums["MAV_CMD"]
            else str(command)
        )
        for confirmation in range(retries):
            with self._ack_cv:
                self._acks.pop(command, None)
            self._write(
                self.conn.mav.command_long_send,
                self.target_system,
                self.target_component,
                command,
                confirmation,
                *p,
            )
            deadline = time.monotonic() + self.ack_timeout_s
            with self._ack_cv:
                while True:
                    ack = self._acks.get(command)
                    if ack is not None and ack[0] == mavlink.MAV_RESULT_IN_PROGRESS:
                        deadline = time.monotonic() + self.ack_timeout_s
                        self._acks.pop(command)
                        ack = None
                    if ack is not None:
                        break
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    self._ack_cv.wait(left)
            if ack is None:
                self.counters["ack_timeouts"] += 1
                continue
            result, (sysid, compid) = ack
            if result == mavlink.MAV_RESULT_ACCEPTED:
                return
            self.counters["commands_rejected"] += 1
            raise CommandRejectedError(
                f"{name} rejected by {self.autopilot} {sysid}/{compid}: "
                f"{RESULT_NAMES.get(result, result)}",
                origin=f"{self.autopilot} {sysid}/{compid}",
                result=RESULT_NAMES.get(result, result),
            )
        raise VehicleTimeoutError(f"{name}: no COMMAND_ACK from the vehicle after {retries} tries")

    def set_mode(self, name: str) -> None:
        """Switch the autopilot's mode by name (GUIDED, LOITER... / OFFBOARD, AUTO.LAND...)."""
        if self.autopilot == "ardupilot":
            if name not in ARDUPILOT_MODE_IDS:
                raise ConfigError(f"unknown ArduCopter mode {name!r}")
            self._command(
                mavlink.MAV_CMD_DO_SET_MODE,
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                ARDUPILOT_MODE_IDS[name],
            )
        else:
            table = {
                "OFFBOARD": (PX4_OFFBOARD, 0),
                "AUTO.LOITER": (PX4_AUTO, PX4_LOITER),
                "AUTO.RTL": (PX4_AUTO, PX4_RTL),
                "AUTO.LAND": (PX4_AUTO, PX4_LAND),
            }
            if name not in table:
                raise ConfigError(f"unknown PX4 mode {name!r}")
            main, sub = table[name]
            self._command(
                mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub
            )

    @property
    def mode(self) -> str:
        with self._state_lock:
            hb = self._hb
        return mode_name(self.autopilot, hb.custom_mode) if hb is not None else ""

    @property
    def armed(self) -> bool:
        with self._state_lock:
            hb = self._hb
        return bool(hb and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def velocity_mode(self) -> None:
        """Enter the mode that takes velocity setpoints: GUIDED, or OFFBOARD after the
        setpoint stream has run long enough for PX4 to accept it."""
        if self.autopilot == "ardupilot":
            self.set_mode("GUIDED")
            return
        wait = PX4_PRESTREAM_S - (time.monotonic() - self._stream_started)
        if wait > 0:
            time.sleep(wait)
        deadline = time.monotonic() + 3.0
        while True:  # PX4 answers TEMPORARILY_REJECTED until it trusts the stream
            try:
                self.set_mode("OFFBOARD")
                return
            except CommandRejectedError as exc:
                if exc.result != "TEMPORARILY_REJECTED" or time.monotonic() > deadline:
                    raise
                time.sleep(0.3)

    def arm(self) -> None:
        self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)

    def disarm(self) -> None:
        self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)

    def takeoff(self, alt_m: float) -> None:
        """Velocity mode, arm, climb to alt_m above the take-off point (returns at once)."""
        alt = float(alt_m)
        if not (math.isfinite(alt) and 0.3 <= alt <= 100):
            raise ConfigError(f"takeoff altitude must be in [0.3, 100] m, got {alt_m}")
        self.velocity_mode()
        if not self.armed:
            self.arm()
        # ArduCopter drops a take-off when a velocity setpoint arrives: the stream pauses
        # (heartbeats go on) until the altitude is reached or the climb should be over
        deadline = time.monotonic() + alt / 0.2 + 5.0
        if self.autopilot == "ardupilot":
            self._ap_takeoff = (alt, deadline)
            try:
                self._command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt)
            except BaseException:
                self._ap_takeoff = None
                raise
        else:  # PX4's NAV_TAKEOFF wants AMSL; in OFFBOARD climb with setpoints instead
            if time.monotonic() - self._pos_s > 0.5:
                raise CommandRejectedError(
                    "takeoff refused: no fresh LOCAL_POSITION_NED to climb by",
                    origin="omniteleop",
                    result="NO_POSITION",
                )
            self._climb_deadline = deadline
            self._climb_to_m = alt

    def stop(self) -> None:
        """Zero velocity now, also during a take-off: PX4's climb ends, and ArduCopter,
        taking the zero setpoint, ends its take-off and holds where it is."""
        self._climb_to_m = None
        self._ap_takeoff = None
        super().stop()

    def land(self) -> None:
        self._climb_to_m = None
        self.set_mode("LAND" if self.autopilot == "ardupilot" else "AUTO.LAND")

    def hold(self) -> None:
        self._climb_to_m = None
        self.set_mode("LOITER" if self.autopilot == "ardupilot" else "AUTO.LOITER")

    def rtl(self) -> None:
        self.set_mode("RTL" if self.autopilot == "ardupilot" else "AUTO.RTL")

    def send_vision_pose(
        self,
        pose: Pose,
        covariance: list[float] | None = None,
        stamp_us: int | None = None,
        reset_counter: int = 0,
    ) -> None:
        """VISION_POSITION_ESTIMATE of the vehicle in the world frame of the module doc.

        covariance: the 21-element upper triangle of the 6x6 (x y z roll pitch yaw, NED);
        None sends it as unknown (NaN first element), as the message defines.
        """
        cov = [math.nan] + [0.0] * 20 if covariance is None else [float(c) for c in covariance]
        if len(cov) != 21:
            raise ValueError("covariance must have 21 elements")
        n, e, d = ned_from_world(pose.x_m, pose.y_m, pose.z_m)
        r, p, y = ned_rpy_from_world(pose.roll_rad, pose.pitch_rad, pose.yaw_rad)
        usec = int(stamp_us if stamp_us is not None else (time.monotonic() - self._boot) * 1e6)
        self._write(
            self.conn.mav.vision_position_estimate_send, usec, n, e, d, r, p, y, cov, reset_counter
        )

    # -------------------------------------------------------------- stream
    def _emit(self, cmd: VelocityCommand) -> None:
        now = time.monotonic()
        if now >= self._next_gcs_heartbeat:
            self._next_gcs_heartbeat = now + 1.0
            self._gcs_heartbeat()
        if not self.link.ok_to_move():
            if not cmd.is_zero:
                self.counters["held_link_lost"] += 1
            cmd = STOP
        with self._state_lock:
            pos, pos_age = self._pos, now - self._pos_s
        if not cmd.is_zero and (self._ap_takeoff or self._climb_to_m is not None):
            # the operator drives: the take-off ends where it is (ArduCopter does the same
            # with any setpoint), as stop() does
            self._ap_takeoff = self._climb_to_m = None
            self.counters["takeoff_ended_by_command"] += 1
        if self._ap_takeoff is not None:
            alt, deadline = self._ap_takeoff
            done = pos_age < 0.5 and -pos.z >= alt - 0.05 and abs(pos.vz) < 0.1
            if done or now > deadline:
                self._ap_takeoff = None
            else:
                return  # no setpoint while ArduCopter takes off
        if self._climb_to_m is not None and self.link.ok_to_move():  # PX4 take-off in OFFBOARD
            if pos_age > 0.5 or now > self._climb_deadline:
                self._climb_to_m = None  # climbing blind or too long: stop the climb
                self.counters["climb_aborted"] += 1
            elif -pos.z >= self._climb_to_m - 0.05:
                self._climb_to_m = None
            else:
                up = min(self.capabilities.max_vertical_m_s, self._climb_to_m + pos.z)
                cmd = VelocityCommand(vertical_m_s=max(0.2, up))
        vx, vy, vz, r = body_ned_velocity(
            cmd.forward_m_s, cmd.lateral_m_s, cmd.vertical_m_s, cmd.yaw_rate_rad_s
        )
        frame = (
            mavlink.MAV_FRAME_BODY_OFFSET_NED
            if self.autopilot == "ardupilot"
            else mavlink.MAV_FRAME_BODY_NED
        )
        self._write(
            self.conn.mav.set_position_target_local_ned_send,
            int((now - self._boot) * 1000) & 0xFFFFFFFF,
            self.target_system,
            self.target_component,
            frame,
            VELOCITY_YAW_RATE_MASK,
            0.0,
            0.0,
            0.0,
            vx,
            vy,
            vz,
            0.0,
            0.0,
            0.0,
            0.0,
            r,
        )

    def _send(self, cmd: VelocityCommand) -> None:
        self.stream.set(cmd)  # a changed command (a stop too) goes out at once

    def telemetry(self) -> Telemetry:
        with self._state_lock:
            hb, att, pos = self._hb, self._att, self._pos
        faults = []
        if not self.link.up():
            faults.append(f"link lost: no heartbeat for {self.link.age_s():.1f} s")
        elif self.link.lost_latched:
            faults.append("link was lost: resume to fly on")
        now = time.monotonic()
        faults += [
            f"vehicle: {t}"
            for ts, sev, t in list(self.statustext)
            if sev <= mavlink.MAV_SEVERITY_ERROR and now - ts < 10.0
        ]
        roll = pitch = yaw = 0.0
        yaw_rate = 0.0
        if att is not None:
            roll, pitch, yaw = rpy_from_ned(att.roll, att.pitch, att.yaw)
            yaw_rate = -att.yawspeed
        x = y = z = 0.0
        fwd = left = up = 0.0
        if pos is not None:
            x, y, z = world_from_ned(pos.x, pos.y, pos.z)
            psi = -yaw  # NED heading
            fwd = pos.vx * math.cos(psi) + pos.vy * math.sin(psi)
            left = -(-pos.vx * math.sin(psi) + pos.vy * math.cos(psi))
            up = -pos.vz
        counters = Counter(dict(self.counters))
        counters["stale_stops"] = self.stream.stale_stops
        counters["emit_errors"] = self.stream.emit_errors
        counters["link_losses"] = self.link.losses
        counters["packets_missed"] = self.packets.missed
        counters["receive_errors_pymavlink"] = getattr(self.conn.mav, "total_receive_errors", 0)
        return Telemetry(
            stamp_s=now,
            pose=Pose(x, y, z, roll, pitch, yaw),
            forward_m_s=fwd,
            yaw_rate_rad_s=yaw_rate,
            lateral_m_s=left,
            vertical_m_s=up,
            battery_v=self._battery_v,
            link_age_s=self.link.age_s(),
            link_quality=self.packets.quality(),
            armed=bool(hb and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
            mode=mode_name(self.autopilot, hb.custom_mode) if hb else "",
            faults=tuple(faults),
            counters=dict(counters),
        )

    def clear_faults(self) -> None:
        self.link.clear()

    def _close(self) -> None:
        flying = self.armed and self.link.up()
        self.stream.close(final=STOP)
        if flying:  # never leave it in GUIDED / OFFBOARD with nobody streaming
            try:
                self.hold()
            except (CommandRejectedError, VehicleTimeoutError, ConfigError):
                self.counters["hold_on_close_failed"] += 1
        self._stop.set()
        self._rx.join(timeout=1.0)
        self.stop_tlog()
        self._close_conn()


def _reset_parser(mav) -> None:
    """Empty pymavlink's parser (MAVLink object): the next bytes start a new packet."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False


def open_mavlink(where: str, autopilot: str = "ardupilot", **options) -> MavlinkQuadrotor:
    known = {
        "rate_hz": float,
        "command_timeout_s": float,
        "link_timeout_s": float,
        "heartbeat_timeout_s": float,
        "ack_timeout_s": float,
        "max_horizontal_m_s": float,
        "max_vertical_m_s": float,
        "max_yaw_rate_rad_s": float,
        "source_system": int,
        "baud": int,
    }
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise ConfigError(
            f"mavlink:// does not take {', '.join(unknown)} (it takes: "
            f"autopilot, {', '.join(known)})"
        )
    values = {k: known[k](v) for k, v in options.items()}
    for k, v in values.items():
        if not (math.isfinite(v) and v > 0):
            raise ConfigError(f"mavlink://: {k} must be positive, got {v}")
    if values.get("link_timeout_s", 3.0) < 1.5:
        raise ConfigError("mavlink://: link_timeout_s must be >= 1.5 s (heartbeats come at 1 Hz)")
    if values.get("rate_hz", 20.0) < 10.0:
        raise ConfigError("mavlink://: rate_hz must be >= 10 (ArduPilot and PX4 want a stream)")
    if os.path.exists("/" + where):  # mavlink:///dev/ttyACM0?baud=57600: a serial port
        where = "/" + where
    elif not where or ":" not in where:
        raise ConfigError(
            f"mavlink://{where}: expected a pymavlink connection such as udpin:127.0.0.1:14550,"
            " tcp:127.0.0.1:5760, or a serial port as mavlink:///dev/ttyACM0?baud=57600"
        )
    return MavlinkQuadrotor(where, autopilot=autopilot, **values)
