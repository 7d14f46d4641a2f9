"""A live console on the loopback vehicle, and what Debian's chromium is started with."""

import contextlib
import shutil
import threading

from app.console.page import OperatorUI
from app.session.control import ControlGate
from app.session.link import LocalLink
from app.session.session import Session
from drivers import open_vehicle

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


# software WebGL on 2 cores stalls a page's JavaScript for up to ~0.75 s (measured
# heartbeat round trips with two pages: median 0.2-0.4 s); the mechanism is the same at
# the product's 0.5 s default, which tests/app checks on an injected clock
BROWSER_DEADMAN_S = 2.0


@contextlib.contextmanager
def running_console(host: str, token: str | None, watch_token: bool = False):
    """The loopback vehicle, its session loop and the console, running; stopped after."""
    vehicle = open_vehicle("sim://skid-steer?realtime=1")
    control = ControlGate(BROWSER_DEADMAN_S, token=token)
    session = Session(vehicle, vehicle.camera, speed_limit_m_s=0.5, control=control)
    door = token if watch_token else None
    ui = OperatorUI(LocalLink(session), host=host, port=0, door_token=door)
    stop = threading.Event()
    loop = threading.Thread(target=session.run, args=(stop,), daemon=True)
    loop.start()
    ui.start()
    try:
        yield vehicle, session, ui
    finally:
        stop.set()
        loop.join(timeout=3)
        ui.stop()
        vehicle.close()
