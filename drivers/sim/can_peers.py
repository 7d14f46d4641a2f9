"""Simulated CAN bases to test the CAN driver against: an AgileX V2 base, an ODrive pair.

Each peer decodes the host's frames with the same DBC files, keeps the base's own rules
(AgileX ignores motion until put under CAN control and stops after 500 ms without a
command; an ODrive axis moves only in closed loop and trips its watchdog when enabled),
and answers with feedback frames from a plant: its own kinematic skid-steer stepped in
wall-clock time, or a Simulation that someone else steps (the app's loopback camera).

Run one in its own process behind a TCP socket speaking python-can's serial framing:
    python -m drivers.sim.can_peers agilex --listen 127.0.0.1:0
It prints "listening on HOST:PORT" and serves one host (channel socket://HOST:PORT).
"""

from __future__ import annotations

import argparse
import math
import socket
import struct
import sys
import threading
import time
from collections import Counter

import can

from drivers.base import STOP, VelocityCommand
from drivers.can.skid_steer import load_dbc
from drivers.odometry import wheel_speeds
from drivers.sim.kinematics import SkidSteerParams, SkidSteerState, step_skid_steer


# ----------------------------------------------------------------------------- plants
class FreePlant:
    """A skid-steer that moves on its own wall clock (a peer steps it each tick)."""

    def __init__(self, params: SkidSteerParams | None = None) -> None:
        self.params = params or SkidSteerParams(max_forward_m_s=1.5, max_yaw_rate_rad_s=2.0)
        self.state = SkidSteerState()
        self.cmd = STOP

    def command(self, cmd: VelocityCommand) -> None:
        self.cmd = cmd

    def advance(self, dt_s: float) -> None:
        self.state = step_skid_steer(self.state, self.cmd, dt_s, self.params)

    def velocities(self) -> tuple[float, float]:
        return self.state.forward_m_s, self.state.yaw_rate_rad_s


class SimulationPlant:
    """A Simulation stepped elsewhere (its camera): commands go in, its state comes out."""

    def __init__(self, sim) -> None:
        self.sim = sim

    def command(self, cmd: VelocityCommand) -> None:
        self.sim.set_command(cmd)

    def advance(self, dt_s: float) -> None:
        pass

    def velocities(self) -> tuple[float, float]:
        st = self.sim.state
        return st.forward_m_s, st.yaw_rate_rad_s


# ------------------------------------------------------------------------------ peers
class CanPeer:
    """The frame loop shared by the simulated bases: receive, tick, answer."""

    tick_hz = 100.0

    def __init__(self, bus, plant=None) -> None:
        self.bus = bus
        self.plant = plant or FreePlant()
        self.received: list[tuple[int, bytes, bool]] = []  # every frame from the host
        self.counters: Counter[str] = Counter()
        self.silent = False  # stop answering (a dead base), keep listening
        self.tick_dt_s = 1.0 / self.tick_hz  # the time the last tick covered
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=type(self).__name__, daemon=True)
        self._lock = threading.Lock()

    def start(self) -> CanPeer:
        self._thread.start()
        return self

    def _run(self) -> None:
        period = 1.0 / self.tick_hz
        last = time.monotonic()
        next_tick = last
        gone = False  # the host's link closed: the base's own clock goes on (its timeout too)
        while not self._stop.is_set():
            try:
                wait = max(0.0, min(period, next_tick - time.monotonic()))
                if gone:
                    time.sleep(wait)
                    msg = None
                else:
                    msg = self.bus.recv(timeout=wait)
            except (can.CanError, ValueError, OSError):
                self.counters["receive_errors"] += 1
                if self._stop.is_set():
                    return
                gone = gone or bool(getattr(self.bus, "closed", False))
                continue
            now = time.monotonic()
            if msg is not None and not msg.is_error_frame:
                with self._lock:
                    self.received.append((msg.arbitration_id, bytes(msg.data), msg.is_remote_frame))
                try:
                    self.on_frame(msg, now)
                except Exception:  # a frame the base cannot read: counted, ignored
                    self.counters["undecodable"] += 1
            if now >= next_tick:
                # the wheels turn for the time that really passed, as the plant moves: ticks
                # come late under load, and a nominal dt made the encoders lag the plant
                self.tick_dt_s = now - last
                self.plant.advance(self.tick_dt_s)
                last = now
                next_tick = now + period
                self.on_tick(now)
                if not self.silent and not gone:
                    for arb, data in self.feedback(now):
                        self._send(arb, data)

    def _send(self, arb: int, data: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=arb, data=data, is_extended_id=False))
        except (can.CanError, OSError, ValueError):
            self.counters["send_errors"] += 1

    def frames(self, arbitration_id: int) -> list[bytes]:
        with self._lock:
            return [d for a, d, _ in self.received if a == arbitration_id]

    def on_frame(self, msg, now: float) -> None: ...

    def on_tick(self, now: float) -> None: ...

    def feedback(self, now: float) -> list[tuple[int, bytes]]:
        return []

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)


class AgilexBasePeer(CanPeer):
    """An AgileX V2 base: boots in standby, 500 ms command timeout, 50 Hz feedback."""

    def __init__(self, bus, plant=None, timeout_s: float = 0.5, battery_v: float = 25.6):
        super().__init__(bus, plant)
        self.db = load_dbc("agilex_v2.dbc")
        self.control_mode = 0  # standby until 0x421
        self.vehicle_state = 0
        self.error_code = 0
        self.timeout_s = timeout_s
        self.battery_v = battery_v
        self.last_command_s = -math.inf
        self.commanding = False
        self.wheel_m = [0.0, 0.0]
        self.track_m = 0.58
        self._next_feedback = 0.0
        self._count = 0

    def on_frame(self, msg, now: float) -> None:
        arb = msg.arbitration_id
        if arb == 0x421:
            self.control_mode = int(self.db.decode_message(arb, msg.data)["control_mode"])
        elif arb == 0x441:
            self.error_code, self.vehicle_state = 0, 0
            self.counters["errors_cleared"] += 1
        elif arb == 0x111:
            sig = self.db.decode_message(arb, msg.data)
            if self.control_mode != 1 or self.vehicle_state != 0:
                self.counters["ignored_commands"] += 1
                return
            self.plant.command(
                VelocityCommand(sig["linear_velocity"], yaw_rate_rad_s=sig["angular_velocity"])
            )
            self.last_command_s = now
            self.commanding = True
        else:
            self.counters["unknown_ids"] += 1

    def on_tick(self, now: float) -> None:
        if self.commanding and now - self.last_command_s > self.timeout_s:
            self.plant.command(STOP)  # the base's own deadman
            self.commanding = False
            self.counters["timeouts"] += 1
        v, w = self.plant.velocities()
        left, right = wheel_speeds(v, w, self.track_m)
        dt = self.tick_dt_s
        self.wheel_m[0] += left * dt
        self.wheel_m[1] += right * dt

    def feedback(self, now: float) -> list[tuple[int, bytes]]:
        if now < self._next_feedback:
            return []
        self._next_feedback = now + 0.02
        self._count = (self._count + 1) % 256
        v, w = self.plant.velocities()
        enc = self.db.encode_message
        return [
            (
                0x211,
                enc(
                    0x211,
                    {
                        "vehicle_state": self.vehicle_state,
                        "control_mode": self.control_mode,
                        "battery_voltage": self.battery_v,
                        "error_code": self.error_code,
                        "count": self._count,
                    },
                ),
            ),
            (
                0x221,
                enc(
                    0x221,
                    {
                        "linear_velocity": round(v, 3),
                        "angular_velocity": round(w, 3),
                        "lateral_velocity": 0.0,
                        "steering_angle": 0.0,
                    },
                ),
            ),
            (
                0x311,
                enc(
                    0x311,
                    {
                        "left_wheel": round(self.wheel_m[0], 3),
                        "right_wheel": round(self.wheel_m[1], 3),
                    },
                ),
            ),
        ]


class ODrivePairPeer(CanPeer):
    """Two ODrive axes on one bus (nodes 0 and 1 by default), 0.5.x CANSimple."""

    def __init__(
        self,
        bus,
        plant=None,
        nodes=(0, 1),
        wheel_radius_m=0.08,
        track_m=0.45,
        signs=(1, 1),
        watchdog_s: float | None = None,
        vbus_v: float = 24.0,
    ):
        super().__init__(bus, plant)
        self.db = load_dbc("odrive_cansimple.dbc")
        self.nodes = tuple(nodes)
        self.per_rev_m = 2 * math.pi * wheel_radius_m
        self.track_m = track_m
        self.signs = signs
        self.watchdog_s = watchdog_s
        self.vbus_v = vbus_v
        self.axis_state = [1, 1]  # idle
        self.axis_error = [0, 0]
        self.control_mode = [0, 0]
        self.input_vel = [0.0, 0.0]  # rev/s
        self.pos_rev = [0.0, 0.0]
        self.last_heard = [time.monotonic()] * 2
        self._next_hb = 0.0
        self._pending_vbus: list[int] = []
        self.muted: set[int] = set()  # nodes that stopped answering (a cut cable)

    def on_frame(self, msg, now: float) -> None:
        node, cmd = msg.arbitration_id >> 5, msg.arbitration_id & 0x1F
        if node not in self.nodes:
            self.counters["unknown_ids"] += 1
            return
        i = self.nodes.index(node)
        self.last_heard[i] = now  # any message feeds the watchdog
        if cmd == 0x07:
            state = int(self.db.decode_message(cmd, msg.data)["axis_requested_state"])
            if state == 8 and (self.axis_error[i] or self.control_mode[i] != 2):
                self.counters["refused_closed_loop"] += 1
            else:
                self.axis_state[i] = state
                if state != 8:
                    self.input_vel[i] = 0.0
        elif cmd == 0x0B:
            self.control_mode[i] = int(self.db.decode_message(cmd, msg.data)["control_mode"])
        elif cmd == 0x0D:
            if self.axis_state[i] == 8:
                self.input_vel[i] = float(self.db.decode_message(cmd, msg.data)["input_vel"])
        elif cmd == 0x18:
            self.axis_error[i] = 0
        elif cmd == 0x17 and (msg.is_remote_frame or not msg.data):
            self._pending_vbus.append(node)
        elif cmd == 0x02:
            self.axis_state[i], self.input_vel[i] = 1, 0.0
        else:
            self.counters["unhandled_commands"] += 1

    def on_tick(self, now: float) -> None:
        for i in range(2):
            if (
                self.watchdog_s is not None
                and self.axis_state[i] == 8
                and now - self.last_heard[i] > self.watchdog_s
            ):
                self.axis_error[i] |= 0x800  # WATCHDOG_TIMER_EXPIRED
                self.axis_state[i], self.input_vel[i] = 1, 0.0
                self.counters["watchdog_trips"] += 1
        # wheel ground speeds from the axes -> the plant's (v, w)
        vl, vr = (self.signs[i] * self.input_vel[i] * self.per_rev_m for i in range(2))
        self.plant.command(
            VelocityCommand(0.5 * (vl + vr), yaw_rate_rad_s=(vr - vl) / self.track_m)
        )
        v, w = self.plant.velocities()
        left, right = wheel_speeds(v, w, self.track_m)
        dt = self.tick_dt_s
        self.pos_rev[0] += self.signs[0] * left / self.per_rev_m * dt
        self.pos_rev[1] += self.signs[1] * right / self.per_rev_m * dt

    def feedback(self, now: float) -> list[tuple[int, bytes]]:
        v, w = self.plant.velocities()
        speeds = wheel_speeds(v, w, self.track_m)
        out = []
        for i, n in enumerate(self.nodes):
            out.append(
                (
                    n << 5 | 0x09,
                    self.db.encode_message(
                        0x09,
                        {
                            "pos_estimate": self.pos_rev[i],
                            "vel_estimate": self.signs[i] * speeds[i] / self.per_rev_m,
                        },
                    ),
                )
            )
        if now >= self._next_hb:
            self._next_hb = now + 0.1
            for i, n in enumerate(self.nodes):
                out.append(
                    (
                        n << 5 | 0x01,
                        self.db.encode_message(
                            0x01,
                            {
                                "axis_error": self.axis_error[i],
                                "axis_state": self.axis_state[i],
                                "motor_flags": 0,
                                "encoder_flags": 0,
                                "controller_flags": 0,
                            },
                        ),
                    )
                )
        while self._pending_vbus:
            n = self._pending_vbus.pop()
            out.append((n << 5 | 0x17, self.db.encode_message(0x17, {"vbus_voltage": self.vbus_v})))
        return [f for f in out if f[0] >> 5 not in self.muted]


# ------------------------------------------------------- python-can serial framing on TCP
class SerialFramedSocket:
    """python-can's serial framing (0xAA, u32 ms, DLC, u32 id with flags, data, 0xBB) on a
    TCP socket: the peer's side of `can://serial/socket://HOST:PORT`, written apart from
    python-can so the two sides check each other."""

    EFF, RTR, ERR = 0x80000000, 0x40000000, 0x20000000

    def __init__(self, conn: socket.socket) -> None:
        self.conn = conn
        self.buf = bytearray()
        self.closed = False
        self.garbage_every = 0  # send junk bytes every n frames (bad-input tests)
        self._sent = 0
        self._lock = threading.Lock()

    def send(self, msg, timeout=None) -> None:
        arb = msg.arbitration_id | (self.RTR if msg.is_remote_frame else 0)
        frame = b"\xaa" + struct.pack("<IBI", 0, msg.dlc, arb) + bytes(msg.data) + b"\xbb"
        self._sent += 1
        if self.garbage_every and self._sent % self.garbage_every == 0:
            # junk between frames, a frame with a bad end byte, a DLC of 9
            frame = (
                b"\x00\x13\x37"
                + b"\xaa"
                + struct.pack("<IBI", 0, 2, 0x123)
                + b"\x01\x02\x00"
                + b"\xaa"
                + struct.pack("<IBI", 0, 9, 0x124)
                + frame
            )
        with self._lock:
            try:
                self.conn.sendall(frame)
            except OSError as exc:
                self.closed = True
                raise can.CanOperationError(str(exc)) from exc

    def recv(self, timeout=None):
        while True:
            msg = self._parse()
            if msg is not None:
                return msg
            if self.closed:
                raise can.CanOperationError("host closed the connection")
            self.conn.settimeout(timeout if timeout else 0.001)
            try:
                chunk = self.conn.recv(4096)
            except TimeoutError:
                return None
            except OSError as exc:
                self.closed = True
                raise can.CanOperationError(str(exc)) from exc
            if not chunk:
                self.closed = True
                raise can.CanOperationError("host closed the connection")
            self.buf += chunk

    def _parse(self):
        while self.buf and self.buf[0] != 0xAA:
            del self.buf[0]
        if len(self.buf) < 10:
            return None
        dlc = self.buf[5]
        if dlc > 8:
            del self.buf[0]
            return None
        if len(self.buf) < 11 + dlc:
            return None
        arb = struct.unpack_from("<I", self.buf, 6)[0]
        data = bytes(self.buf[10 : 10 + dlc])
        ok = self.buf[10 + dlc] == 0xBB
        if not ok:  # resynchronise on the next start byte
            del self.buf[0]
            return None
        del self.buf[: 11 + dlc]
        return can.Message(
            arbitration_id=arb & 0x1FFFFFFF,
            data=data,
            is_extended_id=bool(arb & self.EFF),
            is_remote_frame=bool(arb & self.RTR),
            is_error_frame=bool(arb & self.ERR),
            dlc=dlc,
        )

    def shutdown(self) -> None:
        self.closed = True
        self.conn.close()


PEERS = {"agilex": AgilexBasePeer, "odrive": ODrivePairPeer}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m drivers.sim.can_peers", description=__doc__)
    ap.add_argument("profile", choices=sorted(PEERS))
    ap.add_argument("--listen", default="127.0.0.1:0", help="HOST:PORT (port 0: any free)")
    ap.add_argument(
        "--garbage-every",
        type=int,
        default=0,
        help="mix junk bytes and malformed frames in every n frames",
    )
    ap.add_argument(
        "--silent-after",
        type=float,
        default=None,
        help="stop answering this many seconds after the host connects",
    )
    args = ap.parse_args(argv)
    host, _, port = args.listen.rpartition(":")
    server = socket.create_server((host, int(port)))
    print(f"listening on {host}:{server.getsockname()[1]}", flush=True)
    conn, _ = server.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    bus = SerialFramedSocket(conn)
    bus.garbage_every = args.garbage_every
    peer = PEERS[args.profile](bus).start()
    t0 = time.monotonic()
    try:
        while not bus.closed:
            time.sleep(0.05)
            if args.silent_after is not None and time.monotonic() - t0 > args.silent_after:
                peer.silent = True
    except KeyboardInterrupt:
        pass
    peer.close()
    x = peer.plant.state
    print(
        f"host gone; frames received {len(peer.received)}; pose x={x.x_m:.3f} y={x.y_m:.3f} "
        f"yaw={x.yaw_rad:.3f}; counters {dict(peer.counters)}",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
