"""Shared helpers for the driver tests: polling, free ports, peers in other processes."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def wait_for(pred, timeout_s: float, period_s: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(period_s)
    return bool(pred())


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def drive_for(vehicle, cmd, seconds: float, period_s: float = 0.05) -> None:
    """Send cmd repeatedly for `seconds` of wall time, as the app's loop would."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        vehicle.send(cmd)
        time.sleep(period_s)


class PeerProcess:
    """A peer (python -m module args...) in its own process; its output kept for asserts."""

    def __init__(self, module: str, *args: str, ready: str) -> None:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", module, *args],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.first_line = self.proc.stdout.readline()
        if ready not in self.first_line:
            self.proc.kill()
            raise RuntimeError(f"{module} did not start: {self.first_line!r}")

    def finish(self, timeout_s: float = 10.0) -> str:
        try:
            out, _ = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, _ = self.proc.communicate()
        return out

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()
