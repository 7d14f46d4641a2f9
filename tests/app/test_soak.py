"""Two minutes of the console on the simulator, realtime, with its page server and a
recorder: no memory growth, no stall of the loop (`make soak` runs the hour, alone, and
asks for 0.95 of the camera's frames). The two minutes run in a process of their own,
beside the tracking tests (tests/soak_run.py), so their whole cycle share says how fast
the host renders the simulator's frames (tests/bench/soak.py MIN_WINDOW_SHARE)."""

import pytest

from tests.bench.soak import MAX_GROWTH_MB, MIN_WINDOW_SHARE

pytestmark = pytest.mark.soak


def test_two_minutes_of_the_console_grow_no_memory_and_never_stall(soak_process):
    r = soak_process.result()
    assert r["growth_mb"] < MAX_GROWTH_MB, r
    assert r["worst_window_share"] >= MIN_WINDOW_SHARE, r
    assert r["ui_errors"] == 0 and r["dropped_records"] == 0, r
