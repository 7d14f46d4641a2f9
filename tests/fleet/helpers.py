"""The fleet's pieces for tests: an agent in its own process, a console's link in this
one (its own Zenoh session), an operator that keeps its heartbeat going."""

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


class AgentProcess:
    """`omniteleop agent` in a process of its own, listening on a free port."""

    def __init__(self, vehicle_id: str = "rover-1", *args: str, scheme: str = "tcp") -> None:
        self.id = vehicle_id
        self.port = free_port()
        self.endpoint = f"{scheme}/127.0.0.1:{self.port}"
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "app",
                "agent",
                "--id",
                vehicle_id,
                "--zenoh-listen",
                self.endpoint,
                *args,
            ],
            cwd=ROOT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        lines = []
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            m = re.search(r"session token \(needed to take control\): (\S+)", line)
            if m:
                self.token = m.group(1)
                break
        else:
            self.proc.kill()
            raise RuntimeError("the agent did not start:\n" + "".join(lines))
        if not hasattr(self, "token"):
            self.proc.kill()
            raise RuntimeError("the agent did not start:\n" + "".join(lines))
        self._out: list[str] = lines
        threading.Thread(target=self._drain, daemon=True).start()

    def _drain(self) -> None:
        for line in self.proc.stdout:
            self._out.append(line)

    def output(self) -> str:
        return "".join(self._out)

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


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
