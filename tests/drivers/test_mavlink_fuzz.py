"""Bad MAVLink bytes into the driver (hypothesis): junk datagrams, truncated and
oversized ones, CRC errors, other systems' heartbeats, replayed and repeated packets,
sent beside a live autopilot over real UDP. The driver counts them, never dies, never
steers by them, and its link to the real autopilot stays up."""

from __future__ import annotations

import math
import random
import socket
import threading
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers import open_vehicle
from drivers.mavlink.codec import mavlink
from drivers.sim.mavlink_peer import MavlinkQuadrotorPeer
from tests.drivers.helpers import free_port, wait_for


class Forger:
    """Packets as a given system would send them (our own encoder, pymavlink's)."""

    def __init__(self, system: int, component: int = 1) -> None:
        self.mav = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)

    def packet(self, msg, seq: int | None = None) -> bytes:
        if seq is not None:
            self.mav.seq = seq % 256
        return bytes(msg.pack(self.mav))

    def heartbeat(self, seq=None) -> bytes:
        return self.packet(
            self.mav.heartbeat_encode(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 4
            ),
            seq,
        )

    def attitude(self, roll: float, seq=None) -> bytes:
        return self.packet(self.mav.attitude_encode(0, roll, 0.0, 0.0, 0.0, 0.0, 0.0), seq)


@pytest.fixture(scope="module")
def live():
    port = free_port(socket.SOCK_DGRAM)
    peer = MavlinkQuadrotorPeer(f"udpout:127.0.0.1:{port}", "ardupilot").start()
    vehicle = open_vehicle(f"mavlink://udpin:127.0.0.1:{port}?autopilot=ardupilot")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    yield vehicle, peer, sock, port
    sock.close()
    vehicle.close()
    peer.close()


def _healthy(vehicle) -> None:
    t = vehicle.telemetry()
    assert vehicle._rx.is_alive()
    assert t.link_age_s < 1.6, t  # the autopilot's heartbeat, at 1 Hz, still gets through
    assert all(math.isfinite(v) for v in (t.pose.x_m, t.pose.roll_rad, t.forward_m_s))
    assert abs(t.pose.roll_rad) < 0.2  # no forged attitude was taken (the peer is level)
    assert "link" not in " ".join(t.faults).lower(), t.faults


junk = st.binary(min_size=0, max_size=300)
stray_start = st.builds(
    lambda n, rest: b"\xfd" + bytes([n]) + rest, st.integers(0, 255), st.binary(max_size=40)
)


@settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
    derandomize=True,
)
@given(
    datagrams=st.lists(st.one_of(junk, stray_start), min_size=1, max_size=30),
    seed=st.integers(0, 2**16),
)
def test_junk_and_broken_packets_are_counted_and_change_nothing(live, datagrams, seed):
    vehicle, _, sock, port = live
    rng = random.Random(seed)
    forged = Forger(system=1)
    out = list(datagrams)
    # a valid packet with one byte flipped (a CRC error), and one cut short
    good = forged.attitude(1.2, seq=rng.randrange(256))
    flipped = bytearray(good)
    flipped[rng.randrange(len(flipped))] ^= 0x5A
    out += [bytes(flipped), good[: rng.randrange(1, len(good))]]
    # an oversized datagram: most of the UDP maximum, random bytes
    if rng.random() < 0.2:
        out.append(rng.randbytes(60000))
    for d in out:
        sock.sendto(d, ("127.0.0.1", port))
    time.sleep(0.02)
    _healthy(vehicle)


def test_noise_between_heartbeats_starves_nothing(live):
    """The known defect: ~300 junk datagrams a second with stray start bytes between the
    autopilot's heartbeats. Parsed as one stream, each swallowed the packet after it and
    the link age climbed to seconds (3 s trips the heartbeat watch: a stop by noise).
    Each datagram is parsed on its own now."""
    vehicle, _, sock, port = live
    stop = threading.Event()

    def noise():
        rng = random.Random(7)
        while not stop.is_set():
            d = rng.randbytes(rng.randint(1, 40))
            if rng.random() < 0.5:
                d = b"\xfd" + bytes([rng.randrange(200, 256)]) + d
            sock.sendto(d, ("127.0.0.1", port))
            time.sleep(1 / 300)

    t = threading.Thread(target=noise, daemon=True)
    before = dict(vehicle.telemetry().counters)
    t.start()
    ages = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 6.0:
        ages.append(vehicle.telemetry().link_age_s)
        time.sleep(0.05)
    stop.set()
    t.join()
    after = vehicle.telemetry().counters
    assert max(ages) < 1.3, max(ages)  # one heartbeat period and a little
    assert after.get("link_losses", 0) == before.get("link_losses", 0)
    assert after["bad_packets"] + after.get("truncated_packets", 0) > before.get("bad_packets", 0)


def test_other_systems_replays_and_repeats_are_not_news(live):
    vehicle, peer, sock, port = live
    stranger = Forger(system=42)
    for i in range(20):
        sock.sendto(stranger.heartbeat(seq=i), ("127.0.0.1", port))
        sock.sendto(stranger.attitude(1.0, seq=i), ("127.0.0.1", port))
    # the autopilot's own system id, its numbers just behind the newest: a replay
    assert wait_for(lambda: vehicle.packets._last_seq.get((1, 1)) is not None, 2)
    newest = vehicle.packets._last_seq[(1, 1)]
    late_before = vehicle.telemetry().counters.get("late_packets", 0)
    forged = Forger(system=1)
    for back in (0, 1, 5, 20):
        sock.sendto(forged.attitude(1.0, seq=newest - back), ("127.0.0.1", port))
    time.sleep(0.1)
    c = vehicle.telemetry().counters
    assert c["other_systems"] >= 40
    assert c.get("late_packets", 0) >= late_before + 3, c  # some may land after a new one
    _healthy(vehicle)
