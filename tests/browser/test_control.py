"""Control in the browser: one page drives, others watch and may take control; a closed
or frozen controlling page stops the vehicle; off loopback, control needs the token."""

import time

import pytest

from app.session.control import ControlGate
from tests.browser.console import running_console
from tests.browser.gestures import close_notifications, designate_poster, drag_poster, wait_for

pytestmark = pytest.mark.browser


def token_field(page):
    return page.locator(
        "xpath=//label[text()='Session token']"
        "/ancestor::div[contains(@class,'mantine-Flex-root')][1]//input"
    )


def driving(vehicle):
    return vehicle.sim.last_command.forward_m_s > 0.05


def stopped(vehicle):
    return vehicle.sim.last_command.is_zero


def test_a_watcher_cannot_drive_until_it_takes_control(console, open_page):
    vehicle, session, ui = console
    page_a, client_a = open_page(ui)
    page_b, client_b = open_page(ui, viewport=(900, 680))
    assert session.control.is_controller(ui.operator(client_a))
    assert wait_for(lambda: ui.frames_shown > 3, 30)
    time.sleep(1.0)
    drag_poster(page_b, ui, client_b, vehicle)  # a watcher's drag: refused
    time.sleep(1.0)
    assert not session.driving and stopped(vehicle)
    close_notifications(page_b)
    page_b.get_by_role("button", name="Take control").click()
    assert wait_for(lambda: session.control.is_controller(ui.operator(client_b)), 5)
    # the drag itself is test_console's subject; a second page's later drags were seen
    # ignored by viser's client under load (gestures.py), so the UI's mapping designates
    designate_poster(ui, vehicle, client_b)
    assert wait_for(lambda: driving(vehicle), 10), session.mode_status
    # the old controller's Cancel is refused; any page's E-STOP is not
    close_notifications(page_a)
    page_a.get_by_role("button", name="Cancel target").click()
    time.sleep(0.5)
    rtt = sorted(ui.heartbeat_rtt_s)
    assert session.driving, (session.notices_since(0), rtt[len(rtt) // 2], rtt[-5:])
    page_a.get_by_role("button", name="E-STOP", exact=True).click()
    assert wait_for(lambda: session.estopped and stopped(vehicle), 1.0)
    page_b.get_by_role("button", name="Resume (release E-STOP)").click()
    assert wait_for(lambda: not session.estopped, 3)
    # the space bar, from the watcher's page (the drag was tested above: designate here)
    designate_poster(ui, vehicle, client_b)
    assert wait_for(lambda: driving(vehicle), 10), session.mode_status
    page_a.mouse.click(300, 690)  # focus the page (not a button: space would press it)
    page_a.keyboard.press("Space")
    assert wait_for(lambda: session.estopped and stopped(vehicle), 1.0)
    page_b.get_by_role("button", name="Resume (release E-STOP)").click()
    assert wait_for(lambda: not session.estopped, 3)


def test_a_closed_or_frozen_controlling_page_stops_the_vehicle(console, open_page):
    vehicle, session, ui = console
    page, client = open_page(ui)
    if not session.control.is_controller(ui.operator(client)):
        page.get_by_role("button", name="Take control").click()
        assert wait_for(lambda: session.control.is_controller(ui.operator(client)), 5)
    assert wait_for(lambda: ui.frames_shown > 3, 30)
    assert wait_for(lambda: session.control.live(), 5)
    time.sleep(0.5)
    designate_poster(ui, vehicle, client)  # the subject is the heartbeat, not the drag
    assert wait_for(lambda: driving(vehicle), 10), session.mode_status
    # the page's JavaScript hangs for 6 s: the socket stays open, the heartbeat stops
    page.evaluate("setTimeout(() => { const t = Date.now(); while (Date.now() - t < 6000) {} })")
    t0 = time.monotonic()
    assert wait_for(lambda: stopped(vehicle), 5.0)
    assert time.monotonic() - t0 < session.control.deadman_s + 1.0  # + a ping period and a cycle
    assert not session.driving
    time.sleep(6.0)  # it recovers; the drive does not resume by itself
    assert wait_for(lambda: session.control.live(), 5)
    assert stopped(vehicle) and not session.driving
    # driving again, then the tab closes
    designate_poster(ui, vehicle, client)
    assert wait_for(lambda: driving(vehicle), 10), session.mode_status
    page.close()
    t0 = time.monotonic()
    assert wait_for(lambda: stopped(vehicle), 3.0)
    assert time.monotonic() - t0 < 1.0
    assert session.control.controller is None


@pytest.fixture(scope="module")
def remote_console():
    """A console bound off 127.0.0.1 (127.0.0.2 plays another interface): token needed."""
    with running_console("127.0.0.2", token=ControlGate.new_token()) as c:
        yield c


def test_off_loopback_a_page_without_the_token_cannot_drive(remote_console, open_page):
    vehicle, session, ui = remote_console
    assert session.control.token and len(session.control.token) >= 12
    page, client = open_page(ui)
    assert session.control.controller is None  # nobody gets control by arriving
    assert wait_for(lambda: ui.frames_shown > 3, 30)  # watching is open
    time.sleep(1.0)
    drag_poster(page, ui, client, vehicle)
    close_notifications(page)
    page.get_by_role("button", name="Take control").click()
    time.sleep(1.0)
    assert session.control.controller is None and not session.driving and stopped(vehicle)
    token_field(page).fill("not-the-token")
    page.get_by_role("button", name="Unlock control").click()
    time.sleep(1.0)
    assert session.control.controller is None
    token_field(page).fill(session.control.token)
    page.get_by_role("button", name="Unlock control").click()
    assert wait_for(lambda: session.control.is_controller(ui.operator(client)), 5)
    close_notifications(page)
    time.sleep(0.5)
    designate_poster(ui, vehicle, client)  # the page has control by its token: that was the point
    assert wait_for(lambda: driving(vehicle), 10), session.notices_since(0)


@pytest.fixture(scope="module")
def door_console():
    """Watching behind the token too (--watch-token), bound off 127.0.0.1."""
    with running_console("127.0.0.2", token=ControlGate.new_token(), watch_token=True) as c:
        yield c


def test_with_the_watch_token_a_page_without_it_gets_only_the_form(door_console, open_page):
    vehicle, session, ui = door_console
    page, _ = open_page(ui, connects=False)
    time.sleep(2.0)
    assert not ui.server.get_clients()  # no websocket reached viser: nothing was sent
    assert "needs its session token" in page.content()
    assert ui.door.refused >= 1
    page.locator("input[name=token]").fill("not-the-token")
    page.get_by_role("button", name="Open the console").click()
    assert wait_for(lambda: "Wrong token" in page.content(), 10)
    assert not ui.server.get_clients()
    page.locator("input[name=token]").fill(session.control.token)
    page.get_by_role("button", name="Open the console").click()
    assert wait_for(lambda: len(ui.server.get_clients()) == 1, 30)
    assert "token=" not in page.url  # out of the address bar (and history)
    client = next(iter(ui.server.get_clients().values()))
    # watching is not control: the page still unlocks control with the token
    assert session.control.controller is None
    token_field(page).fill(session.control.token)
    page.get_by_role("button", name="Unlock control").click()
    assert wait_for(lambda: session.control.is_controller(ui.operator(client)), 10)
    assert stopped(vehicle)
