"""The page in Debian's chromium: it renders, a drag designates, the robot moves, E-STOP stops."""

import time

import numpy as np
import pytest

from tests.browser.gestures import (
    close_notifications,
    drag_poster,
    scene_box,
    screen_of,
    wait_for,
)

pytestmark = pytest.mark.browser


def test_drag_designates_and_estop_stops(console, page):
    vehicle, session, ui = console
    page.locator("canvas").first.wait_for(timeout=30000)
    # the panorama has arrived: the screenshot is not blank
    assert wait_for(lambda: ui.frames_shown > 5, 30)
    import cv2

    pano = ui.layout.panorama

    def panorama_region():
        """The panorama's part of a screenshot, through the client's current camera."""
        client = next(iter(ui.server.get_clients().values()))
        box = scene_box(page)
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
    assert session.control.is_controller(ui.operator(client))  # the first page on 127.0.0.1 drives
    assert all(c.is_zero for _, c in session.sent[-5:])
    close_notifications(page)
    drag_poster(page, ui, client, vehicle)
    # the vehicle starts moving: commands observed at the driver
    assert wait_for(lambda: vehicle.sim.last_command.forward_m_s > 0.05, 10), (
        session.mode_status,
        ui.drags_seen,
        session.notices_since(0),
        session.control.controller,
        client.client_id,
    )
    assert session.modes["servo"].track is not None and session.modes["servo"].track.tracking
    assert wait_for(lambda: vehicle.sim.state.forward_m_s > 0.05, 5)
    # the live plots: the tracker's correlation beside its threshold, the speeds
    assert wait_for(lambda: np.isfinite(ui.track_plot.data[3]).sum() > 3, 5)
    assert np.all(ui.track_plot.data[4] == session.info.min_correlation)
    assert wait_for(lambda: np.nanmax(ui.loop_plot.data[2]) > 0.05, 5)  # speed commanded
    page.get_by_text("Plots", exact=True).click()
    page.get_by_text("control loop", exact=True).wait_for(timeout=10_000)
    # the raw disc image on demand
    assert not ui.raw_image.visible
    page.get_by_text("Show the raw camera image", exact=True).click()
    assert wait_for(lambda: ui.raw_image.visible, 5)
    page.get_by_text("raw camera", exact=True).wait_for(timeout=10_000)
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
