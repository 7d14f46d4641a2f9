"""In Debian's chromium: the waypoints mode from the page's dropdown, a click on the ground
in the panorama becomes a waypoint where that pixel looks, and the vehicle drives to it."""

import math

import numpy as np
import pytest

from tests.browser.gestures import close_notifications, scene_box, screen_of, wait_for
from tracking.ground.point import ground_direction, ground_point

pytestmark = pytest.mark.browser


def test_clicking_the_ground_adds_a_waypoint_at_the_right_place(console, page):
    vehicle, session, ui = console
    assert wait_for(lambda: ui.frames_shown > 5, 30)
    client = next(iter(ui.server.get_clients().values()))
    assert wait_for(lambda: session.control.is_controller(ui.operator(client)), 10)
    close_notifications(page)
    page.get_by_role("combobox", name="Mode").click()
    page.get_by_role("option", name="waypoints").click()
    assert wait_for(lambda: session.mode == "waypoints", 10), session.notices_since(0)
    pose = vehicle.sim.pose()  # standing still since the start
    target = np.array([pose.x_m, pose.y_m]) + 3.0 * np.array(
        [math.cos(math.radians(20)), math.sin(math.radians(20))]
    )
    az, el = ground_direction(pose, target, 0.0)
    pano = ui.layout.panorama
    px, py = ui.panorama.direction_to_pixel(az, el).reshape(2)
    sx, sy = screen_of(ui, client, pano, px, py, scene_box(page))
    page.mouse.click(sx, sy)
    assert wait_for(lambda: len(session.modes["waypoints"].waypoints) > 0, 10), (
        session.notices_since(0)
    )
    wp = session.modes["waypoints"].waypoints[0]
    # one panorama pixel is about 0.09 m of ground at 3 m: the click lands within it
    assert np.hypot(*(wp.clicked_xy_m - target)) < 0.1
    # the same pixel through the session's own back-projection (no browser in between)
    az2, el2 = ui.panorama.pixel_to_direction(np.array([[px, py]]))
    exact = ground_point(pose, float(az2[0]), float(el2[0]), 0.0).xy_m
    assert np.hypot(*(wp.clicked_xy_m - exact)) < 0.05
    assert wait_for(lambda: not vehicle.sim.last_command.is_zero, 10)
    # a click on the sky is refused with a message
    sx, sy = screen_of(ui, client, pano, px, 5.0, scene_box(page))
    page.mouse.click(sx, sy)
    assert wait_for(lambda: any("above the horizon" in t for t in session.notices_since(0)[1]), 10)
    page.get_by_role("button", name="E-STOP", exact=True).click()
    assert wait_for(lambda: vehicle.sim.last_command.is_zero, 2)
