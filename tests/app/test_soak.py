"""Two minutes of the console on the simulator, realtime, with its page server and a
recorder: no memory growth, no missed cycles (`make soak` runs the hour)."""

from tests.bench.soak import MAX_GROWTH_MB, MIN_CYCLE_SHARE, soak


def test_two_minutes_of_the_console_grow_no_memory_and_miss_no_cycles():
    r = soak(120.0, warmup_s=20.0, report=lambda _line: None)
    assert r["growth_mb"] < MAX_GROWTH_MB, r
    assert r["cycle_share"] >= MIN_CYCLE_SHARE, r
    assert r["ui_errors"] == 0 and r["dropped_records"] == 0, r
