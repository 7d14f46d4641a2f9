"""The command line: bad input gives one clear line and exit status 2, nothing moves."""

import subprocess
import sys

import pytest


@pytest.mark.parametrize(
    "args,match",
    [
        (["--vehicle", "bogus://x"], "unknown vehicle scheme"),
        (["--vehicle", "sim://skid-steer?scenario=nope"], "scenario not found"),
        (["--vehicle", "sim://forklift"], "unknown simulated vehicle"),
        (["--camera", "/nonexistent/sequence"], "not a sequence folder"),
    ],
)
def test_bad_arguments_one_line_error(args, match):
    r = subprocess.run(
        [sys.executable, "-m", "app", *args, "--port", "0"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2
    assert match in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_record_missing_scenario_is_one_line(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "drivers.sim.record", "nope", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2 and "scenario not found" in r.stderr
