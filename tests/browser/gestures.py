"""What a test does with the page: map image pixels to the screen, drag, wait."""

from __future__ import annotations

import math
import time

import numpy as np

from tests.sessions import poster_designation


def wait_for(pred, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return bool(pred())


def screen_of(ui, client, plane, px, py, box):
    """Page coordinates of an image pixel, through the client's own camera."""
    return screen_of_point(client, (*plane.point_of(px, py), 0.0), box)


def screen_of_point(client, point_scene, box):
    """Page coordinates of a scene point, through the client's own camera."""
    cam = client.camera
    w, qx, qy, qz = cam.wxyz
    R = np.array(
        [
            [1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - w * qz), 2 * (qx * qz + w * qy)],
            [2 * (qx * qy + w * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - w * qx)],
            [2 * (qx * qz - w * qy), 2 * (qy * qz + w * qx), 1 - 2 * (qx * qx + qy * qy)],
        ]
    )
    c = R.T @ (np.asarray(point_scene, np.float64) - np.asarray(cam.position))
    t = math.tan(cam.fov / 2)
    u = (c[0] / c[2] / (t * cam.aspect) + 1) / 2
    v = (c[1] / c[2] / t + 1) / 2
    return box["x"] + u * box["width"], box["y"] + v * box["height"]


def rendered(page) -> None:
    """Wait until the page has drawn two more frames: after a change of view, a software-
    rendering page can stall for seconds (its first frames compile shaders), and input
    arriving meanwhile can be dropped."""
    page.evaluate(
        "() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r(1))))"
    )


def hand_click(page, x: float, y: float) -> None:
    """A click as a hand makes it: onto the point, a pause, press, a tenth of a second,
    release. viser's pointer handling can drop a press and release that arrive together
    on a loaded page."""
    page.mouse.move(x, y)
    time.sleep(0.1)
    page.mouse.down()
    time.sleep(0.1)
    page.mouse.up()


def close_notifications(page) -> None:
    """Close every notification on the page, in one round trip: on a software-rendering
    page each Playwright action waits seconds for the busy main thread, and a click on a
    notification that closes by itself meanwhile waits out its timeout."""
    page.evaluate(
        "() => document.querySelectorAll('.mantine-Notification-closeButton')"
        ".forEach(b => b.click())"
    )


def scene_box(page) -> dict:
    """The bounding box of the 3D scene's canvas: the largest canvas on the page (the
    page has others, some 0 x 0, in no fixed order); measured in one round trip."""
    best = page.evaluate(
        """() => {
          let best = null;
          for (const c of document.querySelectorAll("canvas")) {
            const r = c.getBoundingClientRect();
            if (!best || r.width * r.height > best.width * best.height)
              best = {x: r.x, y: r.y, width: r.width, height: r.height};
          }
          return best;
        }"""
    )
    assert best is not None and best["width"] > 100, "no scene canvas"
    return best


def poster_box_px(ui, vehicle, poster: str):
    """The panorama pixels (top-left, bottom-right) of a box around a poster, 1 px wide of it."""
    corners = poster_designation(vehicle.sim, poster)
    pix = ui.panorama.direction_to_pixel(corners[:, 0], corners[:, 1])
    return pix.min(axis=0) - 1, pix.max(axis=0) + 1


def element_at(page, x: float, y: float) -> str:
    """What the page has at a point: the tag and class of the topmost element."""
    return page.evaluate(
        "([x, y]) => { const e = document.elementFromPoint(x, y);"
        " return e ? e.tagName + '.' + (e.className.baseVal ?? e.className) : 'nothing'; }",
        [x, y],
    )


POINTER_LOG = """() => {
  if (!window.__pointerLog) {
    const log = (window.__pointerLog = {});
    for (const kind of ["pointerdown", "pointermove", "pointerup", "pointercancel",
                        "gotpointercapture", "lostpointercapture"]) {
      window.addEventListener(kind, () => { log[kind] = (log[kind] || 0) + 1; }, true);
    }
  }
  const p = window.__viserPointer, m = window.__viserMutable;
  return JSON.stringify({
    ...window.__pointerLog,
    gesture: p ? p.getGesture().kind : "?",
    locks: p ? p.cameraLockReasons() : "?",
    canvas: m && m.canvas ? [m.canvas.clientWidth, m.canvas.clientHeight] : "?",
    queue: m ? [m.messageQueue.length, m.getRenderRequestState] : "?",
    nodes: window.__viserSceneTree ? Object.keys(window.__viserSceneTree.getState()).length : "?",
    captured: m && m.canvas ? m.canvas.hasPointerCapture(1) : "?",
  });
}"""


def drag_poster(page, ui, client, vehicle, poster="poster-astronaut") -> None:
    """Drag a box around a poster on the panorama, as an operator would, until the drag
    reaches the server: under load the page can ignore a press, and a notification
    arriving late can cover the canvas (shared/notes/viser-in-the-browser.md); that is
    the test's browser, not the console. Whatever the console then does with the drag is
    the test's business."""
    seen_at = []
    for _ in range(5):
        seen = ui.drags_seen
        page.evaluate(POINTER_LOG)
        cam_before = client.camera.update_timestamp
        under = _drag_once(page, ui, client, vehicle, poster)
        moved = client.camera.update_timestamp != cam_before
        seen_at.append((under, page.evaluate(POINTER_LOG), f"camera moved: {moved}"))
        if wait_for(lambda seen=seen: ui.drags_seen > seen, 5.0):
            return
        # the page ignored the press (no pointer capture): seen under load on a page still
        # loading, and once on a page whose gesture state had stuck; a window blur is
        # viser's own reset of that state. Once (in CI) no press reached the page at all,
        # five times over, its moves did: a button left down by an earlier action, which
        # a release clears
        page.mouse.up()
        page.evaluate("window.dispatchEvent(new Event('blur'))")
    raise AssertionError(
        f"five drags never reached the server; under the pointer, and the page's pointer"
        f" events so far: {seen_at}; this client {client.client_id} among"
        f" {sorted(ui.server.get_clients())}"
    )


def _drag_once(page, ui, client, vehicle, poster) -> str:
    """One slow drag (about 0.5 s, as a hand makes it); says what was under its start."""
    box = scene_box(page)
    (x0, y0), (x1, y1) = poster_box_px(ui, vehicle, poster)
    sx0, sy0 = screen_of(ui, client, ui.layout.panorama, x0, y0, box)
    sx1, sy1 = screen_of(ui, client, ui.layout.panorama, x1, y1, box)
    assert sx1 - sx0 > 4 and sy1 - sy0 > 4
    for _ in range(20):  # a notification over the start point: close it and look again
        close_notifications(page)
        under = element_at(page, sx0, sy0)
        if under.startswith("CANVAS") and element_at(page, sx1, sy1).startswith("CANVAS"):
            break
        time.sleep(0.25)
    gesture = drag_between(page, (sx0, sy0), (sx1, sy1))
    return f"{under} (gesture after the press: {gesture})"


def drag_between(page, start, end, gesture: str | None = "scene-rect-select") -> str:
    """One slow drag (about 0.5 s, as a hand makes it) from start to end (page px);
    returns the page's gesture state after the press."""
    (sx0, sy0), (sx1, sy1) = start, end
    page.mouse.move(sx0, sy0)
    time.sleep(0.05)
    page.mouse.down()
    # hold still until the page has taken the press (its gesture state, which viser
    # exposes for tests), as a hand pauses before it drags: under load a drag that moves
    # on at once was seen to be ignored whole
    deadline = time.monotonic() + 1.5
    seen = "?"
    while time.monotonic() < deadline:
        seen = page.evaluate(
            "() => window.__viserPointer ? window.__viserPointer.getGesture().kind : '?'"
        )
        if gesture is None or seen == gesture:
            break
        time.sleep(0.05)
    for i in range(1, 9):
        f = i / 8
        page.mouse.move(sx0 + f * (sx1 - sx0), sy0 + f * (sy1 - sy0))
        time.sleep(0.04)
    time.sleep(0.05)
    page.mouse.up()
    return seen


def designate_poster(ui, vehicle, client, poster="poster-astronaut") -> None:
    """The console's designation of the poster by the page `client` without the browser's
    gesture, for tests whose subject is elsewhere (the deadman, the space bar): through
    the same mapping the drag's box takes, from the panorama's plane on."""
    (x0, y0), (x1, y1) = poster_box_px(ui, vehicle, poster)
    plane = ui.layout.panorama
    box = [plane.point_of(x, y) for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
    assert ui.designate_plane_box(np.array(box), client) == "designated"
