"""A live console on the loopback vehicle, and Debian's chromium driven by Playwright."""

import shutil
import threading
import time

import pytest

from app.session import Session
from app.ui import OperatorUI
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


@pytest.fixture(scope="module")
def console():
    vehicle = open_vehicle("sim://skid-steer?realtime=1")
    session = Session(vehicle, vehicle.camera, speed_limit_m_s=0.5)
    ui = OperatorUI(session, host="127.0.0.1", port=0)
    stop = threading.Event()
    loop = threading.Thread(target=session.run, args=(stop,), daemon=True)
    loop.start()
    ui.start()
    yield vehicle, session, ui
    stop.set()
    loop.join(timeout=3)
    ui.stop()
    vehicle.close()


@pytest.fixture
def page(console, tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        ctx = p.chromium.launch_persistent_context(
            str(tmp_path / "profile"),
            executable_path=CHROMIUM,
            headless=True,
            viewport={"width": 1400, "height": 1000},
            args=ARGS,
        )
        pg = ctx.new_page()
        _, _, ui = console
        pg.goto(ui.url + "?fixedDpr=1")
        deadline = time.monotonic() + 30
        while not ui.server.get_clients() and time.monotonic() < deadline:
            time.sleep(0.1)
        yield pg
        ctx.close()
