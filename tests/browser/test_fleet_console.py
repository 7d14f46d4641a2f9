"""The fleet console as a process of its own, in Chromium: it finds the agent's vehicle,
serves its page, the page unlocks control with the agent's token, and its E-STOP latches
the agent over Zenoh."""

import re
import time

import pytest

from tests.browser.console import ARGS, CHROMIUM
from tests.drivers.helpers import wait_for
from tests.fleet.helpers import AgentProcess, OmniteleopProcess, console_link

pytestmark = [pytest.mark.browser, pytest.mark.fleet]


class ConsoleProcess(OmniteleopProcess):
    def __init__(self, endpoint: str) -> None:
        super().__init__("console", "--zenoh-connect", endpoint, "--port", "0", "--name", "desk")

    def url_of(self, vehicle: str) -> str | None:
        for line in self.lines:
            m = re.search(rf"{vehicle} — open (\S+)", line)
            if m:
                return m.group(1)
        return None


def test_the_fleet_console_serves_the_vehicle_and_its_estop_reaches_the_agent(tmp_path):
    sync_api = pytest.importorskip("playwright.sync_api")
    agent = AgentProcess("rover-9")
    console = ConsoleProcess(agent.endpoint)
    try:
        assert wait_for(lambda: console.url_of("rover-9") is not None, 30), console.lines
        url = console.url_of("rover-9")
        with console_link(agent.endpoint, "rover-9", "witness") as witness:
            with sync_api.sync_playwright() as p:
                ctx = p.chromium.launch_persistent_context(
                    str(tmp_path / "profile"),
                    executable_path=CHROMIUM,
                    headless=True,
                    viewport={"width": 1280, "height": 900},
                    args=ARGS,
                )
                page = ctx.new_page()
                page.goto(url + "?fixedDpr=1")
                # the page draws the agent's state: its status line comes from telemetry
                assert wait_for(lambda: "loop cycle" in page.content(), 30)
                assert "link to rover-9" in page.content()
                field = page.locator(
                    "xpath=//label[text()='Session token']"
                    "/ancestor::div[contains(@class,'mantine-Flex-root')][1]//input"
                )
                field.fill(agent.token)
                page.get_by_role("button", name="Unlock control").click()
                assert wait_for(lambda: witness.snapshot().control.owner.startswith("desk/"), 10)
                assert wait_for(lambda: "You have control" in page.content(), 10)
                # the page's heartbeat keeps the control alive on the agent
                time.sleep(2.0)
                assert witness.snapshot().control.heartbeat_age_s < 1.0
                page.get_by_role("button", name="E-STOP", exact=True).click()
                assert wait_for(lambda: witness.snapshot().estopped, 3)
                ctx.close()
    finally:  # both stopped whatever happens, then judged: no agent left running
        console_rc, agent_rc = console.stop(), agent.stop()
        assert console_rc == 0, "".join(console.lines)
        assert agent_rc == 0, agent.output()
