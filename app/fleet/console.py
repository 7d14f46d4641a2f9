"""The fleet console: the operator's page for every vehicle it finds over Zenoh.

    omniteleop console (--zenoh-connect EP | --zenoh-listen EP) [--host H] [--port P]

Vehicles are found by their agents' liveliness tokens (omniteleop/v1/vehicles/*/alive).
Each gets the same page as `omniteleop run` (app/console/page.py) over a RemoteLink, on
a port of its own; an index page on --port lists them with where to open them. Each
vehicle's link and page live on their own threads: losing one vehicle never blocks the
others (its page says "link lost" and keeps the last state; a vehicle that comes back
is picked up again by the same link).
"""

from __future__ import annotations

import argparse
import secrets
import sys
import threading
from dataclasses import dataclass

import zenoh

from app.console.page import OperatorUI
from app.fleet import keys, zconfig
from app.fleet.remote import RemoteLink, VehicleUnreachable
from app.web.page import Page
from app.workers import join_workers
from tracking.errors import OmniteleopError


@dataclass
class VehicleEntry:
    link: RemoteLink
    ui: OperatorUI
    alive: bool = True


class FleetConsole:
    """Pages for every vehicle found on a Zenoh session (see the module's docstring)."""

    def __init__(
        self,
        z: zenoh.Session,
        host: str = "127.0.0.1",
        port: int = 8080,
        name: str | None = None,
        rate_hz: float = 10.0,
        tls=None,
    ) -> None:
        self.z, self.host, self.port, self.rate_hz, self.tls = z, host, port, rate_hz, tls
        self.name = name or f"console-{secrets.token_hex(3)}"
        self.vehicles: dict[str, VehicleEntry] = {}
        self.failed: dict[str, str] = {}  # vehicle -> why its page could not be made
        self._ports_taken = 0  # vehicles' pages on --port + 1, + 2, ... in order found
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._adders: list[threading.Thread] = []  # finding a vehicle's info, making its page
        # behind the front door like every vehicle's page (Origin checked, connections
        # capped, viser on a private loopback port), over HTTPS with --tls-cert
        self.page = Page("fleet console", host, port, loopback_only=False, door=True, tls=tls)
        self.url = self.page.url
        self.index = self.page.server.gui.add_markdown("Looking for vehicles…")
        self._watch = z.liveliness().declare_subscriber(
            f"{keys.PREFIX}/*/alive", self._on_alive, history=True
        )
        self._drawer = threading.Thread(target=self._draw_loop, name="fleet-index", daemon=True)
        self._drawer.start()

    def _on_alive(self, sample) -> None:
        vid = keys.vehicle_of(str(sample.key_expr))
        if vid is None:
            return
        if sample.kind == zenoh.SampleKind.DELETE:
            with self._lock:
                entry = self.vehicles.get(vid)
                if entry is not None:
                    entry.alive = False
            return
        with self._lock:
            entry = self.vehicles.get(vid)
            if entry is not None:
                entry.alive = True
                return
        # asking the agent for its info takes a round trip: not on Zenoh's thread
        adder = threading.Thread(
            target=self._add, args=(vid,), name=f"fleet-add-{vid}", daemon=True
        )
        with self._lock:
            self._adders = [t for t in self._adders if t.is_alive()] + [adder]
        adder.start()

    def _add(self, vid: str) -> None:
        try:
            keys.check_id(vid)
            link = RemoteLink(self.z, vid, console=self.name)
        except (ValueError, VehicleUnreachable, OmniteleopError) as exc:
            with self._lock:
                self.failed[vid] = str(exc)
            return
        with self._lock:
            if vid in self.vehicles or self._stop.is_set():
                link.close()
                return
            self._ports_taken += 1  # under the lock: two found at once get two ports
            port = 0 if self.port == 0 else self.port + self._ports_taken
        try:
            ui = OperatorUI(link, self.host, port, self.rate_hz, console=self.name, tls=self.tls)
        except OmniteleopError as exc:
            link.close()
            with self._lock:
                self.failed[vid] = str(exc)
            return
        with self._lock:  # a page made while the console closes is closed here: close()
            closing = self._stop.is_set()  # has taken its list of vehicles already
            if not closing:
                self.vehicles[vid] = VehicleEntry(link, ui)
                ui.start()
        if closing:
            ui.stop()
            link.close()
            return
        print(f"omniteleop console: {vid} — open {ui.url}", flush=True)

    def wait_for(self, vehicle_id: str, timeout_s: float = 20.0) -> VehicleEntry | None:
        """The entry of a vehicle once its page is up (None after timeout_s)."""
        import time

        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                entry = self.vehicles.get(vehicle_id)
            if entry is not None:
                return entry
            time.sleep(0.05)
        return None

    def _draw_loop(self) -> None:
        while not self._stop.wait(1.0):
            with self._lock:
                items = sorted(self.vehicles.items())
                failed = dict(self.failed)
            lines = [f"**{self.name}** · {len(items)} vehicle(s)", ""]
            for vid, e in items:
                snap = e.link.snapshot()
                what = "—"
                if snap is not None:
                    what = f"{snap.mode} · {snap.mode_status} · owner {snap.control.owner or '—'}"
                state = "alive" if e.alive else "**gone**"
                lines.append(f"- [{vid}]({e.ui.url}) ({state}): {what}")
            for vid, why in sorted(failed.items()):
                lines.append(f"- {vid}: no page ({why})")
            self.index.content = "\n".join(lines)

    def close(self) -> None:
        self._stop.set()
        self._watch.undeclare()
        with self._lock:
            adders = list(self._adders)
        join_workers(*adders)  # (each asks its vehicle for up to 10 s)
        with self._lock:
            entries = list(self.vehicles.values())
        for e in entries:
            e.ui.stop()
            e.link.close()
        join_workers(self._drawer)
        self.page.stop()


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="omniteleop console", description=__doc__.split("\n")[0])
    zconfig.add_arguments(p, "agents connect here instead", "e.g. tcp/robot.local:7447")
    p.add_argument("--host", default="127.0.0.1", help="address the pages bind (%(default)s)")
    p.add_argument("--port", type=int, default=8080, help="the index page; vehicles from +1")
    p.add_argument("--name", default=None, help="this console's name (operators are name/page-N)")
    p.add_argument("--tls-cert", metavar="PEM", default=None, help="serve the pages over HTTPS")
    p.add_argument("--tls-key", metavar="PEM", default=None, help="the certificate's key")
    return p


def main(argv: list[str] | None = None) -> int:
    from app.cli import tls_from_args, wait_for_the_end

    args = build_parser().parse_args(argv)
    try:
        conf, connect = zconfig.config_from_args(args)
        tls = tls_from_args(args)
        z = zconfig.open_session(conf, connect, "omniteleop console")
    except (ValueError, OmniteleopError) as exc:
        print(f"omniteleop console: error: {exc}", file=sys.stderr)
        return 2
    console = None
    try:
        console = FleetConsole(z, args.host, args.port, args.name, tls=tls)
        print(f"omniteleop console: {console.name} — open {console.url}", flush=True)
        wait_for_the_end(threading.Event(), lambda: True)
    except OmniteleopError as exc:
        print(f"omniteleop console: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if console is not None:
            console.close()
        z.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
