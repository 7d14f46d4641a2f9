"""Driver benchmarks (run on demand: make bench-drivers). Prints Markdown tables.

Peers measured in the same run, on the same transport:
- command latency, from send() to the frame or packet arriving at the simulated vehicle:
  our driver vs the library used bare (python-can's bus.send, pymavlink's *_send);
- the stop when the app goes quiet: our driver's own deadman vs the vehicle's
  (the AgileX base's 500 ms, ArduPilot's 3 s GUID_TIMEOUT);
- the setpoint stream's achieved rate and jitter.
"""

from __future__ import annotations

import argparse
import socket
import statistics
import struct
import sys
import threading
import time

import can
import numpy as np

from drivers import VelocityCommand, open_vehicle
from drivers.sim.can_peers import AgilexBasePeer
from drivers.sim.mavlink_peer import MavlinkQuadrotorPeer
from tests.drivers.helpers import free_port

N = 200  # latency samples per transport and path
STOPS = (10, 5)  # deadman stops timed: CAN, MAVLink
HOLD_S = 2.0  # a held command's stream, timed for its rate


def pct(xs, q):
    return float(np.percentile(np.asarray(xs) * 1000, q))


class CanSniffer:
    """Another node on the virtual bus: stamps every 0x111 it sees."""

    def __init__(self, channel: str) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.seen: list[tuple[float, int]] = []
        self._stop = False
        self._t = threading.Thread(target=self._run, daemon=True)
        self._t.start()

    def _run(self) -> None:
        while not self._stop:
            m = self.bus.recv(0.01)
            if m is not None and m.arbitration_id == 0x111:
                self.seen.append((time.perf_counter(), struct.unpack(">h", m.data[:2])[0]))

    def wait_value(self, mm_s: int, after: int, timeout: float = 1.0) -> float | None:
        end = time.perf_counter() + timeout
        while time.perf_counter() < end:
            for t, v in self.seen[after:]:
                if v == mm_s:
                    return t
            time.sleep(0.0002)
        return None

    def close(self) -> None:
        self._stop = True
        self._t.join()
        self.bus.shutdown()


def can_latency(n: int = N, stops_n: int = STOPS[0], hold_s: float = HOLD_S):
    ch = "bench-can"
    pbus = can.Bus(interface="virtual", channel=ch)
    peer = AgilexBasePeer(pbus).start()
    sniff = CanSniffer(ch)
    raw = can.Bus(interface="virtual", channel=ch)
    ours, bare = [], []
    with open_vehicle(f"can://virtual/{ch}?profile=agilex") as v:
        for i in range(n):
            mm = 100 + (i % 50) * 10 + 1
            k = len(sniff.seen)
            t0 = time.perf_counter()
            v.send(VelocityCommand(mm / 1000))
            t1 = sniff.wait_value(mm, k)
            if t1 is not None:
                ours.append(t1 - t0)
            time.sleep(0.005)
        v.stop()
        # the stream's rate while the command is held
        time.sleep(0.3)
        k = len(sniff.seen)
        end = time.perf_counter() + hold_s
        while time.perf_counter() < end:
            v.send(VelocityCommand(0.333))
            time.sleep(0.05)
        stamps = [t for t, _ in sniff.seen[k:]]
        # the deadman: last send -> the zero frame on the bus
        stops = []
        for _ in range(stops_n):
            v.send(VelocityCommand(0.2))
            time.sleep(0.05)
            v.send(VelocityCommand(0.4))
            k = len(sniff.seen)
            t0 = time.perf_counter()
            t1 = sniff.wait_value(0, k, 2.0)
            stops.append(t1 - t0)
    for i in range(n):  # the bare library: one frame, no driver
        mm = -(100 + (i % 50) * 10 + 1)
        k = len(sniff.seen)
        data = struct.pack(">hhhh", mm, 0, 0, 0)
        t0 = time.perf_counter()
        raw.send(can.Message(arbitration_id=0x111, data=data, is_extended_id=False))
        t1 = sniff.wait_value(mm, k)
        if t1 is not None:
            bare.append(t1 - t0)
        time.sleep(0.005)
    gaps = np.diff(stamps)
    rate = 1.0 / float(np.median(gaps)) if len(gaps) else float("nan")
    sniff.close()
    raw.shutdown()
    peer.close()
    pbus.shutdown()
    return ours, bare, stops, rate, float(np.std(gaps) * 1000)


def mavlink_latency(n: int = N, stops_n: int = STOPS[1], hold_s: float = HOLD_S):
    port = free_port(socket.SOCK_DGRAM)
    peer = MavlinkQuadrotorPeer(f"udpout:127.0.0.1:{port}", "ardupilot").start()
    arrivals: list[tuple[float, float]] = []
    original = peer._setpoint

    def stamped(msg, now):
        arrivals.append((time.perf_counter(), msg.vx))
        original(msg, now)

    peer._setpoint = stamped

    def wait_vx(vx, after, timeout=1.0):
        end = time.perf_counter() + timeout
        while time.perf_counter() < end:
            for t, v in arrivals[after:]:
                if abs(v - vx) < 1e-6:
                    return t
            time.sleep(0.0002)
        return None

    ours, bare, stops = [], [], []
    with open_vehicle(f"mavlink://udpin:127.0.0.1:{port}") as v:
        v.takeoff(1.0)
        time.sleep(2.5)
        for i in range(n):
            vx = 0.1 + (i % 50) * 0.01 + 0.001
            k = len(arrivals)
            t0 = time.perf_counter()
            v.send(VelocityCommand(vx))
            t1 = wait_vx(vx, k)
            if t1 is not None:
                ours.append(t1 - t0)
            time.sleep(0.005)
        for i in range(n):  # pymavlink bare, on the same socket
            vx = -(0.1 + (i % 50) * 0.01 + 0.001)
            k = len(arrivals)
            t0 = time.perf_counter()
            with v._write_lock:
                v.conn.mav.set_position_target_local_ned_send(
                    0, 1, 1, 9, 0x05C7, 0, 0, 0, vx, 0, 0, 0, 0, 0, 0, 0
                )
            t1 = wait_vx(vx, k)
            if t1 is not None:
                bare.append(t1 - t0)
            time.sleep(0.005)
        k = len(arrivals)
        end = time.perf_counter() + hold_s
        while time.perf_counter() < end:
            v.send(VelocityCommand(0.777))
            time.sleep(0.05)
        stamps = [t for t, _ in arrivals[k:]]
        for _ in range(stops_n):
            v.send(VelocityCommand(0.3))
            k = len(arrivals)
            t0 = time.perf_counter()
            t1 = wait_vx(0.0, k, 4.0)
            stops.append(t1 - t0)
    peer.close()
    gaps = np.diff(stamps)
    return ours, bare, stops, 1.0 / float(np.median(gaps)), float(np.std(gaps) * 1000)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--quick", action="store_true", help="20 samples and 2 stops each (a smoke test)"
    )
    quick = ap.parse_args(argv).quick
    small = {"n": 20, "stops_n": 2, "hold_s": 0.5} if quick else {}
    rows = []
    c_ours, c_bare, c_stops, c_rate, c_jit = can_latency(**small)
    m_ours, m_bare, m_stops, m_rate, m_jit = mavlink_latency(**small)
    print("\n### Command latency: send() to arrival at the simulated vehicle (ms)\n")
    print("| transport | ours median | ours p99 | bare median | bare p99 | ratio (median) |")
    print("|---|---|---|---|---|---|")
    for name, ours, bare in (
        ("CAN, python-can virtual bus (AgileX 0x111)", c_ours, c_bare),
        ("MAVLink 2, UDP 127.0.0.1 (SET_POSITION_TARGET_LOCAL_NED)", m_ours, m_bare),
    ):
        rows.append(name)
        print(
            f"| {name} | {pct(ours, 50):.3f} | {pct(ours, 99):.3f} | {pct(bare, 50):.3f} | "
            f"{pct(bare, 99):.3f} | {statistics.median(ours) / statistics.median(bare):.2f} |"
        )
    print("\n### Stop when the app goes quiet: last send to the zero setpoint (ms)\n")
    print("| driver | ours median | ours max | the vehicle's own timeout | ratio |")
    print("|---|---|---|---|---|")
    print(
        f"| CAN AgileX | {pct(c_stops, 50):.0f} | {max(c_stops) * 1000:.0f} | 500 (base) | "
        f"{statistics.median(c_stops) / 0.5:.2f} |"
    )
    print(
        f"| MAVLink ArduPilot | {pct(m_stops, 50):.0f} | {max(m_stops) * 1000:.0f} | "
        f"3000 (GUID_TIMEOUT) | {statistics.median(m_stops) / 3.0:.2f} |"
    )
    print("\n### Setpoint stream while a command is held\n")
    print("| driver | target Hz | achieved Hz (median gap) | gap std (ms) |")
    print("|---|---|---|---|")
    print(f"| CAN AgileX | 50 | {c_rate:.1f} | {c_jit:.2f} |")
    print(f"| MAVLink ArduPilot | 20 | {m_rate:.1f} | {m_jit:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
