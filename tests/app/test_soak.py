"""Two minutes of the console on the simulator, realtime, with its page server and a
recorder: no memory growth, no missed cycles (`make soak` runs the hour). The two minutes
run in a process of their own, beside the tracking tests, the camera at 10 Hz
(tests/soak_run.py); a failure's figures say how much CPU the console and the simulator
took."""

import pytest

from tests.bench.soak import MAX_GROWTH_MB, MIN_CYCLE_SHARE

pytestmark = pytest.mark.soak


def test_two_minutes_of_the_console_grow_no_memory_and_miss_no_cycles(soak_process):
    r = soak_process.result()
    assert r["growth_mb"] < MAX_GROWTH_MB, r
    assert r["cycle_share"] >= MIN_CYCLE_SHARE, r
    assert r["ui_errors"] == 0 and r["dropped_records"] == 0, r
