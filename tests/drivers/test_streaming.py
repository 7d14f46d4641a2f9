"""The driver-side deadman and the link watch, on an injected clock (no threads, no sleeps)."""

from __future__ import annotations

import pytest

from drivers import STOP, VelocityCommand
from drivers.link import LinkMonitor
from drivers.streaming import SetpointStream


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def stream(clock, emitted, fail=False):
    def emit(cmd):
        if fail:
            raise OSError("bus gone")
        emitted.append(cmd)

    return SetpointStream(emit, rate_hz=50, timeout_s=0.5, clock=clock)


def test_command_in_force_goes_to_zero_when_stale_and_is_counted_once():
    clock, out = Clock(), []
    s = stream(clock, out)
    go = VelocityCommand(0.5)
    s.set(go)
    assert out == [go]  # a changed command goes out at once
    clock.t += 0.49
    assert s.in_force() == go
    clock.t += 0.02
    assert s.in_force() == STOP and s.in_force() == STOP
    assert s.stale_stops == 1
    s.set(go)
    s.set(go)  # unchanged: no extra emission, the ticks keep it fresh
    assert out == [go, go]
    s.set(STOP)
    s.set(STOP)  # a stop always goes out at once, even when it changes nothing
    assert out == [go, go, STOP, STOP]


def test_emit_failures_are_counted_not_raised():
    clock, out = Clock(), []
    s = stream(clock, out, fail=True)
    s.set(VelocityCommand(0.1))
    s.stop_now()
    assert s.emit_errors == 2 and isinstance(s.last_error, OSError)


def test_stream_thread_ticks_and_close_sends_a_final_stop():
    out = []
    s = SetpointStream(out.append, rate_hz=100, timeout_s=0.5)
    s.start()
    s.set(VelocityCommand(0.2))
    import time

    time.sleep(0.2)
    s.close()
    assert len(out) >= 10 and out[-1] == STOP
    assert not s._thread.is_alive()


def test_link_loss_latches_until_cleared_while_up():
    clock = Clock()
    m = LinkMonitor(3.0, clock)
    assert not m.up() and m.age_s() == float("inf") and not m.ok_to_move()
    m.heard()
    assert m.ok_to_move()
    clock.t += 3.1
    assert not m.up() and m.lost_latched and m.losses == 1
    m.clear()  # not while down
    assert m.lost_latched
    m.heard()
    assert m.up() and not m.ok_to_move()  # back, but held
    m.clear()
    assert m.ok_to_move() and m.losses == 1


@pytest.mark.parametrize(
    "seqs, missed", [([1, 2, 3, 4], 0), ([1, 3, 4], 1), ([250, 255, 2], 6), ([10, 5], 0)]
)
def test_packet_loss_from_sequence_numbers_with_wrap(seqs, missed):
    m = LinkMonitor(3.0, Clock())
    for s in seqs:
        m.heard("autopilot", s)
    assert m.missed == missed
    assert m.quality() == pytest.approx(len(seqs) / (len(seqs) + missed))
