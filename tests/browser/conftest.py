"""A live console on the loopback vehicle, and Debian's chromium driven by Playwright."""

import time

import pytest

from tests.browser.console import ARGS, CHROMIUM, running_console


@pytest.fixture(scope="module")
def console():
    with running_console("127.0.0.1", token=None) as c:
        yield c


@pytest.fixture
def open_page(tmp_path):
    """A factory of pages, each in its own browser context (another operator's browser)."""
    sync_api = pytest.importorskip("playwright.sync_api")
    contexts = []
    with sync_api.sync_playwright() as p:

        def make(ui, viewport=(1024, 720), query="?fixedDpr=1", connects=True):
            ctx = p.chromium.launch_persistent_context(
                str(tmp_path / f"profile{len(contexts)}"),
                executable_path=CHROMIUM,
                headless=True,
                viewport={"width": viewport[0], "height": viewport[1]},
                args=ARGS,
            )
            contexts.append(ctx)
            before = set(ui.server.get_clients())
            pg = ctx.new_page()
            pg.goto(ui.url + query)
            if not connects:
                return pg, None
            deadline = time.monotonic() + 30
            while set(ui.server.get_clients()) == before and time.monotonic() < deadline:
                time.sleep(0.1)
            new = set(ui.server.get_clients()) - before
            assert new, "the page never connected"
            return pg, ui.server.get_clients()[new.pop()]

        yield make
        for ctx in contexts:
            try:
                ctx.close()
            except Exception:  # a test closed it already
                pass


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
