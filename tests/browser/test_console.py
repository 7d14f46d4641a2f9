"""The page in Debian's chromium: it renders, a drag designates, the robot moves, E-STOP stops."""

import math
import time

import numpy as np
import pytest

from tests.conftest import poster_designation

pytestmark = pytest.mark.browser


def screen_of(ui, client, plane, px, py, box):
    """Page coordinates of an image pixel, through the client's own camera."""
    cam = client.camera
    x, y = plane.point_of(px, py)
    w, qx, qy, qz = cam.wxyz
    R = np.array(
        [
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - w * qz), 2 * (qx * qz + w * qy)],
            [2 * (qx * qy + w * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - w * qx)],
            [2 * (qx * qz - w * qy), 2 * (qy * qz + w * qx), 1 - 2 * (qx * qx + qy * qy)],
        ]
    )
    c = R.T @ (np.array([x, y, 0.0]) - np.asarray(cam.position))
    t = math.tan(cam.fov / 2)
    u = (c[0] / c[2] / (t * cam.aspect) + 1) / 2
    v = (c[1] / c[2] / t + 1) / 2
    return box["x"] + u * box["width"], box["y"] + v * box["height"]


def wait_for(pred, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return False


def test_drag_designates_and_estop_stops(console, page):
    vehicle, session, ui = console
    canvas = page.locator("canvas").first
    canvas.wait_for(timeout=30000)
    # the panorama has arrived: the screenshot is not blank
    assert wait_for(lambda: ui.frames_shown > 5, 30)
    import cv2

    pano = ui.layout.panorama

    def panorama_region():
        """The panorama's part of a screenshot, through the client's current camera."""
        client = next(iter(ui.server.get_clients().values()))
        box = canvas.bounding_box()
        img = cv2.imdecode(np.frombuffer(page.screenshot(), np.uint8), cv2.IMREAD_GRAYSCALE)
        (x0, y0), (x1, y1) = (
            screen_of(ui, client, pano, px, py, box)
            for px, py in ((0, 0), (pano.width_px - 1, pano.height_px - 1))
        )
        return img[int(y0) + 2 : int(y1) - 2, int(x0) + 2 : int(x1) - 2]

    # software WebGL on a loaded machine takes a while to show the first image: poll it
    deadline = time.monotonic() + 30
    region = panorama_region()
    while region.std() <= 15 and time.monotonic() < deadline:
        time.sleep(0.5)
        region = panorama_region()
    assert region.size > 10000 and region.std() > 15, "the panorama looks blank"
    client = next(iter(ui.server.get_clients().values()))
    box = canvas.bounding_box()
    close = page.locator(".mantine-Notification-closeButton")
    for i in range(close.count()):
        close.nth(i).click()
    corners = poster_designation(vehicle.sim, "poster-astronaut")
    pix = ui.panorama.direction_to_pixel(corners[:, 0], corners[:, 1])
    (x0, y0), (x1, y1) = pix.min(axis=0) - 1, pix.max(axis=0) + 1
    sx0, sy0 = screen_of(ui, client, ui.layout.panorama, x0, y0, box)
    sx1, sy1 = screen_of(ui, client, ui.layout.panorama, x1, y1, box)
    assert sx1 - sx0 > 4 and sy1 - sy0 > 4
    assert all(c.is_zero for _, c in session.sent[-5:])
    page.mouse.move(sx0, sy0)
    page.mouse.down()
    page.mouse.move((sx0 + sx1) / 2, (sy0 + sy1) / 2, steps=4)
    page.mouse.move(sx1, sy1, steps=4)
    page.mouse.up()
    # the vehicle starts moving: commands observed at the driver
    assert wait_for(lambda: vehicle.sim.last_command.forward_m_s > 0.05, 10), session.mode_status
    assert session.track is not None and session.track.tracking
    assert wait_for(lambda: vehicle.sim.state.forward_m_s > 0.05, 5)
    # E-STOP: commanded velocity zero within 0.2 s of the click
    page.get_by_role("button", name="E-STOP", exact=True).click()
    t0 = time.monotonic()
    assert wait_for(lambda: vehicle.sim.last_command.is_zero, 1.0)
    assert time.monotonic() - t0 <= 0.2
    assert session.estopped
    time.sleep(0.5)
    assert vehicle.sim.last_command.is_zero


def test_tiny_and_off_image_drags_are_ignored(console, page):
    vehicle, session, ui = console
    assert wait_for(lambda: ui.frames_shown > 2, 30)
    # directly through the UI's mapping: a box off both images, and a 1-px box
    assert "ignored" in ui.designate_plane_box(np.array([[50, 50], [51, 50], [51, 51], [50, 51.0]]))
    p = ui.layout.panorama
    a, b = p.point_of(100, 100), p.point_of(101, 101)
    tiny = np.array([a, (b[0], a[1]), b, (a[0], b[1])])
    assert "ignored" in ui.designate_plane_box(tiny)
