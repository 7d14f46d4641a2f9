"""The benchmark commands behind the README's tables, run small: each must run to its end
and print its tables (two of them had crashed unnoticed after the architecture step,
since nothing ran them). Their figures are not judged here: a timing bar in a test would
measure the machine. `make map`'s trial is run by tests/app/test_navigation.py; the
console's, fleet's, arm's and calibration's benchmarks are not run by the tests.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _module(*args: str) -> subprocess.CompletedProcess:
    """python -m args, in the project, its output captured."""
    return subprocess.run(
        [sys.executable, "-m", *args], cwd=ROOT, capture_output=True, text=True, timeout=240
    )


def _run(*args: str) -> str:
    done = _module(*args)
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


def _cells(out: str, first: str) -> list[str]:
    """The cells of the table row whose first cell is `first`."""
    for line in out.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and cells[0] == first:
            return cells
    raise AssertionError(f"no row {first!r} in:\n{out}")


def _number(cell: str) -> float:
    m = re.match(r"[-\d.]+", cell)
    assert m, cell
    return float(m.group())


def test_the_tracker_suite_on_one_scenario(tmp_path):
    """`make eval`'s command, one short scenario of the tuned split, no peers (their venv
    is `make eval`'s): both tables, the time line, and an unknown name refused."""
    out = _run(
        "tests.bench.tracker_suite",
        "--split",
        "tune",
        "--scenarios",
        "point_turn",
        "--out",
        str(tmp_path),
        "--no-peers",
    )
    success, time_row = (_cells(out.split(m)[1], "point_turn") for m in ("### TUNE", "Loss"))
    ours_success, ours_auc = (float(x) for x in success[1].split(" / "))
    assert 0.0 <= ours_success <= 1.0 and 0.0 < ours_auc <= 1.0
    median_ms, p95_ms = float(time_row[3]), float(time_row[4])
    assert 0.0 < median_ms <= p95_ms and math.isfinite(p95_ms)
    assert "Time, ours: median <= 1 ms on" in out and "of 1 scenarios" in out
    refused = _module("tests.bench.tracker_suite", "--scenarios", "no_such")
    assert refused.returncode == 2 and "no_such" in refused.stderr


def test_the_tracker_bench_quick():
    """`make bench`'s tracker part: the cycle's phases, a group, the wide search."""
    out = _run("tests.bench.bench_tracker", "--quick")
    row = _cells(out, "40")
    assert row[1] == "40x40" and all(_number(c) > 0 for c in row[2:6])
    assert _number(_cells(out, "4")[1]) > 0  # four templates' ms per frame
    assert "Wide search: 18 sectors" in out


def test_the_foundation_bench_quick():
    """`make bench`'s foundation part: the render, the views, the tracker against
    TrackerMIL, and a short loopback approach through the app's session."""
    out = _run("tests.bench.bench_foundation", "--quick")
    for first in (
        "simulator render 640x640, 1 core (noise on)",
        "virtual view 300x200 (lookup table)",
        "template tracker per frame (40x40 max)",
    ):
        assert _number(_cells(out, first)[1]) > 0, first
    approach = _cells(out, "loopback approach from 15 m")
    assert approach[1].startswith("stopped at") and approach[4].endswith("s simulated")


def test_the_drivers_bench_quick():
    """`make bench-drivers`: real CAN frames on python-can's virtual bus and real MAVLink
    over UDP, against the bare libraries; the deadman's stop and the setpoint streams."""
    out = _run("tests.bench.bench_drivers", "--quick")
    for first in (
        "CAN, python-can virtual bus (AgileX 0x111)",
        "MAVLink 2, UDP 127.0.0.1 (SET_POSITION_TARGET_LOCAL_NED)",
    ):
        row = _cells(out, first)
        assert all(_number(c) > 0 for c in row[1:6]), row
    for first in ("CAN AgileX", "MAVLink ArduPilot"):
        assert _number(_cells(out, first)[1]) > 0, first


def test_the_pose_experiment_small():
    """`make pose`: the simulated flight's table, the noise sweep and the solve times."""
    out = _run("tests.bench.pose_experiment", "--trials", "10")
    assert _number(_cells(out, "POSIT (the seed): mean")[1]) >= 0
    assert "Noise sweep, 10 random views per sigma" in out
    assert "Time per solve (one core)" in out
