"""Console benchmarks (run on demand: make bench-console). Prints a Markdown table.

Glass-to-command latency: from the frame in the control loop's hands to its command
handed to the driver (tracking, the servo mode, the send), on the loopback vehicle
servoing to a poster; alone, and with the console serving one Chromium page (the UI's
drawing competes for the 2 cores). Target: p95 <= 30 ms. Also the controlling page's
heartbeat round trip.
"""

from __future__ import annotations

import shutil
import sys
import threading
import time

import numpy as np

from app.intents import Designate
from app.session import Session
from drivers import open_vehicle
from tests.conftest import poster_designation

CYCLES = 300


def drive(session, vehicle, cycles):
    session.step()
    session.inbox.put(Designate(poster_designation(vehicle.sim, "poster-astronaut")))
    lat = []
    for _ in range(cycles):
        snap = session.step()
        if session.driving:
            lat.append(snap.glass_to_command_s)
    return lat


def headless() -> list[float]:
    with open_vehicle("sim://skid-steer?realtime=1") as v:
        return drive(Session(v, v.camera), v, CYCLES)


def with_browser() -> tuple[list[float], list[float]]:
    from playwright.sync_api import sync_playwright

    from app.control import ControlGate
    from app.ui import OperatorUI
    from tests.browser.conftest import ARGS, CHROMIUM

    with open_vehicle("sim://skid-steer?realtime=1") as v:
        session = Session(v, v.camera, control=ControlGate(2.0))
        ui = OperatorUI(session, host="127.0.0.1", port=0)
        ui.start()
        out: list[float] = []
        with sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(
                "/tmp/omniteleop-bench-profile",
                executable_path=CHROMIUM,
                headless=True,
                viewport={"width": 1400, "height": 1000},
                args=ARGS,
            )
            page = ctx.new_page()
            page.goto(ui.url + "?fixedDpr=1")
            stop = threading.Event()

            def run_loop():  # the loop runs while the page connects and takes control
                while not stop.is_set():
                    session.step()

            pump = threading.Thread(target=run_loop)
            deadline = time.monotonic() + 30
            pump.start()
            while not ui.gate.live() and time.monotonic() < deadline:
                time.sleep(0.1)
            stop.set()
            pump.join()
            out = drive(session, v, CYCLES)
            rtt = list(ui.heartbeat_rtt_s)
            ctx.close()
        ui.stop()
        return out, rtt


def row(name, xs):
    a = np.asarray(xs) * 1000
    p50, p95 = np.percentile(a, [50, 95])
    return f"| {name} | {len(a)} | {p50:.2f} | {p95:.2f} | {a.max():.2f} |"


def main() -> int:
    print("\n### Glass-to-command latency, loopback servo (ms; target p95 <= 30)\n")
    print("| setting | cycles | p50 | p95 | max |")
    print("|---|---|---|---|---|")
    print(row("control loop alone", headless()))
    if shutil.which("chromium"):
        lat, rtt = with_browser()
        print(row("with the console and one Chromium page", lat))
        print(row("controlling page heartbeat round trip", rtt))
    return 0


if __name__ == "__main__":
    sys.exit(main())
