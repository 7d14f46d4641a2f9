"""What a test does with the page: map image pixels to the screen, drag, wait."""

from __future__ import annotations

import math
import time

import numpy as np

from tests.conftest import poster_designation


def wait_for(pred, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return bool(pred())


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


def close_notifications(page) -> None:
    close = page.locator(".mantine-Notification-closeButton")
    for i in range(close.count()):
        try:
            close.nth(i).click(timeout=1000)
        except Exception:  # it closed by itself meanwhile
            pass


def scene_box(page) -> dict:
    """The bounding box of the 3D scene's canvas: the largest canvas on the page (the
    page has others, some 0 x 0, in no fixed order)."""
    best = None
    for c in page.locator("canvas").all():
        b = c.bounding_box()
        if b and (best is None or b["width"] * b["height"] > best["width"] * best["height"]):
            best = b
    assert best is not None and best["width"] > 100, "no scene canvas"
    return best


def drag_poster(page, ui, client, vehicle, poster="poster-astronaut") -> None:
    """Drag a box around a poster on the panorama, as an operator would, until the drag
    reaches the server: under load the page's pointer throttle can swallow a quick
    gesture whole (shared/notes/viser-in-the-browser.md), which is the test's browser,
    not the console. Whatever the console then does with it is the test's business."""
    for _ in range(3):
        seen = ui.drags_seen
        _drag_once(page, ui, client, vehicle, poster)
        if wait_for(lambda seen=seen: ui.drags_seen > seen, 3.0):
            return
    raise AssertionError("three drags never reached the server")


def _drag_once(page, ui, client, vehicle, poster) -> None:
    box = scene_box(page)
    corners = poster_designation(vehicle.sim, poster)
    pix = ui.panorama.direction_to_pixel(corners[:, 0], corners[:, 1])
    (x0, y0), (x1, y1) = pix.min(axis=0) - 1, pix.max(axis=0) + 1
    sx0, sy0 = screen_of(ui, client, ui.layout.panorama, x0, y0, box)
    sx1, sy1 = screen_of(ui, client, ui.layout.panorama, x1, y1, box)
    assert sx1 - sx0 > 4 and sy1 - sy0 > 4
    page.mouse.move(sx0, sy0)
    page.mouse.down()
    page.mouse.move((sx0 + sx1) / 2, (sy0 + sy1) / 2, steps=4)
    page.mouse.move(sx1, sy1, steps=4)
    page.mouse.up()
