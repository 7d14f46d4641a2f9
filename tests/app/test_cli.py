"""The command line: bad input gives one clear line and exit status 2, nothing moves."""

import subprocess
import sys

import pytest


def run_app(args):
    return subprocess.run(
        [sys.executable, "-m", "app", *args, "--port", "0"],
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.parametrize(
    "args,match",
    [
        (["--vehicle", "bogus://x"], "unknown vehicle scheme"),
        (["--vehicle", "sim://skid-steer?scenario=nope"], "scenario not found"),
        (["--vehicle", "sim://forklift"], "unknown simulated vehicle"),
        (["--camera", "/nonexistent/sequence"], "no such sequence folder"),
        (["--camera", "/dev/video99"], "needs --calibration"),
        (["--calibration", "x.yaml"], "go with --camera"),
        (
            ["--camera", "/dev/video99", "--calibration", "equirectangular", "--mount", "1,2"],
            "ROLL,PITCH,YAW",
        ),
    ],
)
def test_bad_arguments_one_line_error(args, match):
    r = run_app(args)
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


@pytest.mark.parametrize("watch", [False, True])
def test_off_loopback_the_console_prints_a_session_token(watch):
    import http.client
    import os
    import re
    import signal
    import time

    p = subprocess.Popen(
        [sys.executable, "-m", "app", "--host", "127.0.0.2", "--port", "0"]
        + (["--watch-token"] if watch else []),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )
    lines = []
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not any("session token" in s for s in lines):
            line = p.stdout.readline()
            if not line:
                break
            lines.append(line)
        token = [s for s in lines if "session token" in s]
        assert token, lines
        secret = token[0].rsplit(":", 1)[1].strip()
        assert len(secret) >= 12
        url = re.search(r"open (http://\S+)", "".join(lines))
        assert url, lines
        host, port = re.match(r"http://([^:/]+):(\d+)/", url.group(1)).groups()
        c = http.client.HTTPConnection(host, int(port), timeout=10)
        c.request("GET", "/")
        r = c.getresponse()
        r.read()
        # watching is open without the flag; with it, the page asks for the token, and
        # the printed URL carries it
        assert r.status == (401 if watch else 200)
        assert url.group(1).endswith(f"?token={secret}") == watch
    finally:
        p.send_signal(signal.SIGTERM)
        p.wait(timeout=30)
    assert p.returncode == 0


@pytest.mark.parametrize("args", [["--deadman", "0"], ["--deadman", "nan"]])
def test_a_bad_deadman_is_refused(args):
    r = run_app(args)
    assert r.returncode == 2
    assert "deadman" in r.stderr


def test_the_monitor_room_refuses_a_bad_arm_file_in_one_line(tmp_path):
    bad = tmp_path / "arm.json"
    bad.write_text('{"name": "x", "links": [], "joints": []}')
    for arm, match in ((str(bad), "arm model"), ("no_such_arm", "cannot read arm model")):
        r = subprocess.run(
            [sys.executable, "-m", "app.monitor", "--arm", arm, "--port", "0"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert r.returncode == 2, r.stderr
        assert match in r.stderr and len(r.stderr.strip().splitlines()) == 1
