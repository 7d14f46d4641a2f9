"""The monitor room in Debian's chromium: the simulated arm leaves its envelope, the
page shows the fault and the arm stops; the operator sends it to the recovery position
and acknowledges the fault from the page."""

import re
import time

import numpy as np
import pytest

from app.monitor.room import MonitorRoom
from tests.browser.gestures import wait_for
from tracking.arm.model import load_arm_model

pytestmark = pytest.mark.browser


@pytest.fixture
def room():
    r = MonitorRoom(load_arm_model(), seed=3, duration_s=8.0, excursions=1, port=0)
    r.start()
    try:
        yield r
    finally:
        r.stop()


def test_a_fault_stops_the_arm_and_the_operator_recovers_it(room, open_page):
    page, _ = open_page(room)
    assert wait_for(lambda: room.frames_shown > 5, 30)
    # the trajectory leaves the envelope within 8 s; the page reports it
    page.get_by_text(re.compile("FAULT: ")).first.wait_for(timeout=20_000)
    assert room.arm.stopped_at_s is not None
    assert room.monitor.faults and room.monitor.faults[0].stop_sent
    held = room.arm.joints_at(room.now())
    time.sleep(0.5)
    assert np.allclose(room.arm.joints_at(room.now()), held)  # stopped means stopped
    recovery = room.monitor.recovery_position()
    assert recovery is not None and not room.envelope.violations(room.model, recovery)
    page.get_by_role("button", name="Go to the recovery position").click()
    assert wait_for(lambda: np.abs(room.arm.joints_at(room.now()) - recovery).max() < 1e-3, 15)
    # back inside: the fault can be acknowledged, and the page says so
    assert wait_for(
        lambda: (
            room.monitor.snapshot().joints_rad is not None
            and not room.envelope.violations(room.model, room.monitor.snapshot().joints_rad)
        ),
        10,
    )
    page.get_by_role("button", name="Acknowledge fault").click()
    assert wait_for(lambda: room.monitor.snapshot().status == "watching", 10)
    page.get_by_text("fault acknowledged", exact=False).first.wait_for(timeout=10_000)
