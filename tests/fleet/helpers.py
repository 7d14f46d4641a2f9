"""The fleet's pieces for tests: an agent (or any omniteleop command) in its own process,
a console's link in this one (its own Zenoh session), an operator that keeps its
heartbeat going."""

from __future__ import annotations

import contextlib
import os
import re
import subprocess
import sys
import threading
import time

import zenoh

from app.fleet.remote import RemoteLink
from app.fleet.zconfig import fleet_config
from app.session.intents import Heartbeat
from tests.drivers.helpers import ROOT, free_port, wait_for


class OmniteleopProcess:
    """`python -m app ARGS...` in a process of its own, its output kept; with `ready`, the
    constructor waits for a line matching it (self.ready: the match)."""

    def __init__(self, *args: str, ready: str | None = None, timeout_s: float = 60.0) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app", *args],
            cwd=ROOT,
            env=dict(os.environ, PYTHONUNBUFFERED="1"),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        self.pid = self.proc.pid
        self.lines: list[str] = []
        self.ready = None
        deadline = time.monotonic() + timeout_s
        while ready is not None and self.ready is None and time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            self.lines.append(line)
            self.ready = re.search(ready, line)
        if ready is not None and self.ready is None:
            self.proc.kill()
            raise RuntimeError(f"{args[0]} did not start:\n" + "".join(self.lines))
        threading.Thread(target=self._drain, daemon=True).start()

    def _drain(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line)

    def output(self) -> str:
        return "".join(self.lines)

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


class AgentProcess(OmniteleopProcess):
    """`omniteleop agent` in a process of its own: listening on a free port, or with
    `connect` connecting to that endpoint (a console's hub); its session token kept."""

    def __init__(
        self, vehicle_id: str = "rover-1", *args: str, scheme: str = "tcp", connect: str = ""
    ) -> None:
        self.id = vehicle_id
        self.port = free_port()
        self.endpoint = f"{scheme}/127.0.0.1:{self.port}"
        where = ["--zenoh-connect", connect] if connect else ["--zenoh-listen", self.endpoint]
        super().__init__(
            "agent",
            "--id",
            vehicle_id,
            *where,
            *args,
            ready=r"session token \(needed to take control\): (\S+)",
        )
        self.token = self.ready.group(1)


@contextlib.contextmanager
def console_link(endpoint: str, vehicle_id: str, console: str, config_file: str | None = None):
    """A console's RemoteLink to a vehicle on its own Zenoh session; closed after."""
    z = zenoh.open(fleet_config(connect=[endpoint], config_file=config_file))
    link = None
    try:
        link = RemoteLink(z, vehicle_id, console=console)
        assert wait_for(lambda: link.snapshot() is not None, 20), "no telemetry"
        yield link
    finally:
        if link is not None:
            link.close()
        z.close()


class Operator:
    """A console's page in control: its heartbeat every 0.2 s, as the page's would be."""

    def __init__(self, link: RemoteLink, page: int = 1) -> None:
        self.link, self.name = link, f"{link.console}/page-{page}"
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._beat, daemon=True)
        self._t.start()

    def _beat(self) -> None:
        while not self._stop.wait(0.2):
            self.link.post(Heartbeat(self.name))

    def notices(self) -> list[str]:
        snap = self.link.snapshot()
        return [n.text for n in snap.recent if n.to in ("", self.name)] if snap else []

    def stop(self) -> None:
        self._stop.set()
        self._t.join(timeout=1)
