"""In Debian's chromium: the 3D scene. A page switches its own camera to it; a click on
the ground there sets the map goal at that point; a plain drag orbits (it is no longer
a designation), a shift-drag paints the ground it spans; switching back restores the
board."""

import math
import time

import numpy as np
import pytest

from app.console.world_scene import chase_camera, world_to_scene
from app.session.intents import SetMode
from tests.browser.gestures import (
    close_notifications,
    drag_between,
    hand_click,
    rendered,
    scene_box,
    screen_of_point,
    wait_for,
)
from tests.sessions import as_controller

pytestmark = pytest.mark.browser


def _ahead(pose, forward_m: float, left_m: float) -> np.ndarray:
    c, s = math.cos(pose.yaw_rad), math.sin(pose.yaw_rad)
    return np.array([pose.x_m + c * forward_m - s * left_m, pose.y_m + s * forward_m + c * left_m])


def _set_3d(page, ui, client, on: bool) -> None:
    """Tick or untick the page's 3D box until the console sees it (a loaded page can drop
    a click, as below)."""
    box = page.get_by_label("3D scene")
    for _ in range(3):
        if box.is_checked() != on:
            box.click(force=True)
        if wait_for(lambda: (client.client_id in ui._in_3d) == on, 5):
            return
    raise AssertionError(f"the 3D box never turned {'on' if on else 'off'}")


def _comes_to_rest(client, timeout_s: float, still_s: float = 0.3) -> bool:
    """Whether the page's camera stops moving (unchanged over still_s) within timeout_s."""
    deadline = time.monotonic() + timeout_s
    last = np.asarray(client.camera.position).copy()
    while time.monotonic() < deadline:
        time.sleep(still_s)
        now = np.asarray(client.camera.position).copy()
        if np.linalg.norm(now - last) < 1e-3:
            return True
        last = now
    return False


def _screen(ui, client, page, xy) -> tuple[float, float]:
    p = world_to_scene(np.array([xy[0], xy[1], ui.world.ground_z_m]))
    return screen_of_point(client, p, scene_box(page))


def test_the_3d_scene_sets_goals_orbits_paints_and_returns_to_the_board(console, open_page):
    vehicle, session, ui = console
    assert wait_for(lambda: ui.frames_shown > 5, 30)
    # a small window: software WebGL fills a 3D scene's large ground planes slowly, and
    # every Playwright action waits on the page's frames
    page, client = open_page(ui, viewport=(960, 1000))
    assert wait_for(lambda: session.control.is_controller(ui.operator(client)), 10)
    session.post(as_controller(session, SetMode("map")))
    assert wait_for(lambda: session.mode == "map" and ui._nav is not None, 10)
    assert wait_for(lambda: ui._nav.occupancy is not None, 10)
    close_notifications(page)
    board_home = np.asarray(client.camera.position).copy()
    stamp = client.camera.update_timestamp
    _set_3d(page, ui, client, True)
    eye, _ = chase_camera(ui._nav.pose)
    # the page's own report of its camera, not the server's record of the request
    assert wait_for(lambda: client.camera.update_timestamp != stamp, 20)
    assert wait_for(lambda: np.allclose(client.camera.position, eye, atol=1e-3), 10)
    rendered(page)  # its first 3D frames (shaders compiled) are drawn before the click

    # a click on the ground: the goal lands where the pixel looks (a few mm per pixel here)
    pose = ui._nav.pose
    goal = _ahead(pose, 4.0, 1.0)
    hand_click(page, *_screen(ui, client, page, goal))
    assert wait_for(lambda: session.modes["map"].goal_xy_m is not None, 10), session.notices_since(
        0
    )
    assert np.hypot(*(session.modes["map"].goal_xy_m - goal)) < 0.05
    assert wait_for(lambda: not vehicle.sim.last_command.is_zero, 10)
    session.emergency_stop("test")  # (the E-STOP's own tests are in test_control.py)
    assert wait_for(lambda: vehicle.sim.last_command.is_zero, 2)

    # shift-drag paints the rectangle its corners span on the ground
    ui.paint_select.value = "keep-out"
    a, b = _ahead(pose, 3.0, -1.5), _ahead(pose, 5.0, -0.5)
    grid = session.localiser.grid
    before = int(grid.keep_out.sum())
    for _ in range(3):  # under load the page can miss a press (see drag_poster)
        page.keyboard.down("Shift")
        drag_between(page, _screen(ui, client, page, a), _screen(ui, client, page, b))
        page.keyboard.up("Shift")
        if wait_for(lambda: grid.keep_out.sum() > before, 5):
            break
    # the ground under both ends of the drag is painted, and little else: the screen
    # rectangle's other two corners land off the [a, b] box (perspective), within 0.5 m
    assert grid.keep_out[grid.spec.cell_of(a)] and grid.keep_out[grid.spec.cell_of(b)]
    centres = np.array([grid.spec.centre_of(tuple(c)) for c in np.argwhere(grid.keep_out)])
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    assert np.all(centres >= lo - 0.5) and np.all(centres <= hi + 0.5)

    # a plain drag orbits: the camera moves and is not sent back to the board
    before_cam = np.asarray(client.camera.position).copy()
    box = scene_box(page)
    mid = (box["x"] + box["width"] * 0.5, box["y"] + box["height"] * 0.6)
    drag_between(page, mid, (mid[0] + 150, mid[1]), gesture=None)
    assert wait_for(
        lambda: np.linalg.norm(np.asarray(client.camera.position) - before_cam) > 0.1, 5
    )
    assert np.linalg.norm(np.asarray(client.camera.position) - board_home) > 1000

    # the hand lets the orbit come to rest before it unticks the box
    assert _comes_to_rest(client, 10.0)
    _set_3d(page, ui, client, False)

    # back on the board, fitted to the canvas as it is now (its aspect may have changed
    # since the start: the panel's width moves with what it shows)
    def home_now():
        return np.array([0.0, 0.0, -ui.layout.fit_distance(client.camera.aspect)])

    assert wait_for(lambda: np.allclose(client.camera.position, home_now(), atol=1e-3), 10), (
        client.camera.position,
        home_now(),
        client.camera.aspect,
    )
    assert ui.errors == 0, ui.last_error
