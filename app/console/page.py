"""The operator's page (viser): live panorama and tracker view, the map, status, E-STOP.

Images are planes in the 3D scene in front of a fixed camera, so scene clicks and
rectangle drags give exact image pixels (shared/notes/viser-in-the-browser.md). The page
only reads the session's snapshots and posts intents, through a SessionLink
(app/session/link.py): the session may be in this process or on a robot.

Exactly one page has control (the session decides, app/session/control.py); the others
watch, and any page may hit E-STOP. The controlling page is pinged through the browser
(app/console/operators.py): a closed tab, a frozen page or a dead network ends the
drive within the deadman time.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
import warnings

import cv2
import numpy as np
import viser

from app.console.layout import Layout
from app.console.map_view import MAP_PX, map_pixel_to_xy, render_map
from app.console.operators import Operators
from app.console.overlays import draw_track, draw_waypoints, status_lines
from app.console.plots import LivePlots
from app.console.world_scene import WORLD_UP_SCENE, WorldScene, chase_camera, ground_hit
from app.session.control import ControlGate, is_loopback_only
from app.session.intents import (
    AddWaypoint,
    Cancel,
    Designate,
    EStop,
    FlightCommand,
    MapClick,
    PaintArea,
    Resume,
    SetMode,
    SetSpeedLimit,
)
from app.session.link import DEFAULT_VIEW, SessionLink
from app.session.snapshot import Snapshot
from app.web.board import (
    ImagePlane,
    board_camera,
    hold_camera,
    pixel_of_click,
    plane_point,
    screen_ray,
)
from app.web.page import Page
from app.workers import join_workers
from tracking.errors import ConfigError
from tracking.frames import Pose, ray_to_direction
from tracking.views import VirtualView

RAW_PX = 360  # the raw camera image's larger side on the page
MAP_EVERY = 5  # the map goes to the pages every this many draws (it changes slowly)
STATUS_ORDER = 1e9  # the panel's last element
# a page that closes while a heartbeat ping is queued for it: viser warns, the ping times
# out, and the missing beat is the deadman's business
warnings.filterwarnings("ignore", message="Queued a .* on a closed connection")
HELP = {
    "servo": "Drag a box around a target on the panorama or the view to drive to it.",
    "waypoints": "Click the ground on the panorama or the view (or the map) to add waypoints;"
    " the vehicle drives through them in order.",
    "map": "Click a goal on the map; the vehicle plans around what its scanner sees."
    " Drag on the map to paint risk or keep-out areas.",
    "3d": "3D scene: drag to orbit, right-drag to pan, wheel to zoom. A click on the ground"
    " sets a goal (map mode) or a waypoint (waypoints mode); shift-drag paints.",
}


def console_gate(
    host: str, deadman_s: float, require_token: bool = False, watch_token: bool = False
) -> ControlGate:
    """The control gate a console's session needs: a session token wherever the page is
    reachable from other machines, or when asked for."""
    need = require_token or watch_token or not is_loopback_only(host)
    return ControlGate(deadman_s, token=ControlGate.new_token() if need else None)


def _corner_rays(event) -> list[tuple[np.ndarray, np.ndarray]]:
    """Scene rays (origin, direction) through a rectangle drag's corners (TL, TR, BR, BL),
    rebuilt from the page's own camera."""
    cam = event.client.camera
    (u0, v0), (u1, v1) = event.screen_min, event.screen_max
    return [
        screen_ray(cam.wxyz, cam.position, cam.fov, cam.aspect, u, v)
        for u, v in ((u0, v0), (u1, v0), (u1, v1), (u0, v1))
    ]


class OperatorUI:
    """Serves the page and draws the session's snapshots at its own rate.

    The page is served through the front door (app/web/token_door.py); `door_token`:
    watching needs that token too; `tls`: an ssl.SSLContext, the page is HTTPS.
    """

    def __init__(
        self,
        link: SessionLink,
        host: str = "127.0.0.1",
        port: int = 8080,
        rate_hz: float = 10.0,
        door_token: str | None = None,
        console: str = "console",
        tls=None,
    ) -> None:
        self.link = link
        if not link.gated:
            raise ConfigError("the console needs a session with a control gate")
        if not link.control_token_required and not is_loopback_only(host):
            raise ConfigError(f"the console on {host} must gate control with a token")
        self.info = link.info
        self.panorama = link.panorama
        self.rate_hz = rate_hz
        self.layout = Layout.make(
            self.panorama.width, self.panorama.height, DEFAULT_VIEW.width, DEFAULT_VIEW.height
        )
        self.page = Page(
            "omniteleop", host, port, loopback_only=False, door=True, door_token=door_token, tls=tls
        )
        self.server, self.url, self.door = self.page.server, self.page.url, self.page.door
        self.operators = Operators(self.page, link, console)
        self._stop = threading.Event()
        self._view: VirtualView = DEFAULT_VIEW  # the view drawn now, for clicks on it
        self._faults_shown: tuple[str, ...] = ()
        self.frames_shown = 0
        self.drags_seen = 0
        self._notices_seen = 0
        self.errors = 0
        self.last_error = ""
        self._build()
        self._thread = threading.Thread(target=self._loop, name="ui", daemon=True)

    @property
    def heartbeat_rtt_s(self):
        return self.operators.heartbeat_rtt_s

    def operator(self, client) -> str:
        """The operator a page is, to the session."""
        return self.operators.name(client)

    # ---------------------------------------------------------------- page
    def _build(self) -> None:
        s = self.server
        s.scene.configure_default_lights(enabled=False, cast_shadow=False)
        board_camera(s, self.layout.fit_distance(16 / 9))
        L = self.layout
        self.pano_handle = self._add_plane("/panorama", L.panorama, 80)
        self.view_handle = self._add_plane("/view", L.view, 85)
        self.map_handle = self._add_plane("/map", L.map, 90)
        self.world = WorldScene(
            s.scene, air=self.info.kind == "air", camera_height_m=self.info.camera_height_m
        )
        self._in_3d: set[int] = set()  # pages looking at the 3D scene, not the board
        self._ground_due = False
        self._nav = None  # the NavView drawn last, for map clicks
        self._drawn_stamp = math.nan  # the frame the operator sees, for ground clicks
        self._drawn_mode = self.info.modes[0]
        self._drawn_speed = math.nan
        self._rate_mark, self._fps = (math.nan, 0), 0.0  # (stamp, index) for the frame rate
        # the status changes height as it speaks; last in the panel, it moves nothing the
        # operator aims at (E-STOP stays first, where it was last seen)
        self.status = s.gui.add_markdown("starting…", order=STATUS_ORDER)
        self.estop = s.gui.add_button("E-STOP", color="red", icon=viser.Icon.HAND_STOP)
        self.resume = s.gui.add_button("Resume (release E-STOP)", color="green")
        self.cancel = s.gui.add_button("Cancel target")
        cap = self.info.max_forward_m_s
        self.speed = s.gui.add_slider(
            "Speed limit (m/s)", min=0.0, max=cap, step=0.05, initial_value=min(0.5, cap)
        )
        self.mode_select = s.gui.add_dropdown(
            "Mode", self.info.modes, initial_value=self.info.modes[0]
        )
        self.mode_select.on_update(self._on_mode)
        self.paint_select = s.gui.add_dropdown(
            "Paint on the map", ("off", "risk", "keep-out", "clear"), initial_value="off"
        )
        self.help = s.gui.add_markdown(HELP["servo"])
        # the E-stop does not queue: the link stops the vehicle at once; any page may
        # press it, watching or not
        self.estop.on_click(lambda e: self._post(EStop("button"), e.client))
        self.estop_key = s.gui.add_command(
            "E-STOP", description="stop the vehicle now (space bar)", hotkey="space"
        )
        self.estop_key.on_trigger(lambda e: self._post(EStop("space bar"), e.client))
        self.resume.on_click(lambda e: self._post(Resume(), e.client))
        self.cancel.on_click(lambda e: self._post(Cancel(), e.client))
        self.speed.on_update(self._on_speed)
        if self.info.kind == "air":
            self.alt = s.gui.add_number("Take-off altitude (m)", 1.5, min=0.3, max=30.0, step=0.1)
            for name in ("arm", "takeoff", "land", "hold"):
                b = s.gui.add_button({"takeoff": "Take off"}.get(name, name.capitalize()))
                b.on_click(
                    lambda e, n=name: self._post(FlightCommand(n, float(self.alt.value)), e.client)
                )
        self.plots = LivePlots(
            s.gui, self.rate_hz, self.info.max_residual, self.info.min_correlation
        )
        self.track_plot, self.loop_plot = self.plots.track_plot, self.plots.loop_plot
        # the raw disc image, on demand (it costs an image per draw to every page)
        self.raw_toggle = s.gui.add_checkbox("Show the raw camera image", False)
        self.raw_image = s.gui.add_image(
            np.zeros((RAW_PX, RAW_PX, 3), np.uint8),
            label="raw camera",
            format="jpeg",
            jpeg_quality=80,
            visible=False,
        )
        s.on_client_connect(self._on_connect)
        s.on_client_disconnect(self._on_disconnect)

    def _add_plane(self, name: str, plane: ImagePlane, jpeg_quality: int):
        blank = np.zeros((plane.height_px, plane.width_px, 3), np.uint8)
        return self.server.scene.add_image(
            name,
            blank,
            plane.width_px * plane.units_per_px,
            plane.height_px * plane.units_per_px,
            format="jpeg",
            jpeg_quality=jpeg_quality,
            cast_shadow=False,
            receive_shadow=False,
            position=(*plane.centre_xy, 0.0),
        )

    # ------------------------------------------------------------- intents
    def _post(self, intent, client) -> None:
        """An intent from a page, named by its operator (the session decides whether it
        may act: a watcher's is refused, with a notice to its page)."""
        if client is not None:
            intent = dataclasses.replace(intent, operator=self.operator(client))
        self.link.post(intent)

    def _watching(self, client) -> bool:
        """A page that does not control: told so, at once (the session would refuse)."""
        if client is not None and self.operators.is_controller(client):
            return False
        if client is not None:
            self.page.tell("You are watching: take control first.", client)
        return True

    def _on_speed(self, event) -> None:
        if event.client is None:  # our own reset, from a snapshot
            return
        if self._watching(event.client):
            self.speed.value = self._drawn_speed  # a watcher's slide is undone
            return
        self._post(SetSpeedLimit(self.speed.value), event.client)

    def _on_mode(self, event) -> None:
        if event.client is None:
            return
        name = str(self.mode_select.value)
        if self._watching(event.client):
            self.mode_select.value = self._drawn_mode  # a watcher's choice is undone
            return
        self._post(SetMode(name), event.client)
        self.help.content = HELP.get(name, "")

    def _on_disconnect(self, client) -> None:
        self._in_3d.discard(client.client_id)
        self.operators.disconnect(client)

    def _on_connect(self, client: viser.ClientHandle) -> None:
        self._arm_pointer(client)
        self.operators.connect(client, client.gui)
        cid = client.client_id
        board = hold_camera(client, self.layout.fit_distance, lambda: cid not in self._in_3d)
        toggle = client.gui.add_checkbox("3D scene", False)
        toggle.on_update(lambda _: self.show_3d(client, bool(toggle.value), board))
        armed = []

        def first_camera(_) -> None:  # the page is up: its gestures again (see _arm_pointer)
            if not armed:
                armed.append(True)
                self._arm_pointer(client)

        client.camera.on_update(first_camera)

    def _arm_pointer(self, client) -> None:
        """(Re)register this page's gestures: the board's drag designates, the 3D scene's
        plain drag is the camera's (orbit) and its shift-drag paints. The page forgets
        page-scoped gestures when it connects (viser's clearFilters); one registered before
        its connect handler ran was seen lost, so this runs again on its first camera."""
        s = client.scene
        s.remove_click_callback("all")
        s.remove_rect_select_callback("all")
        s.on_click()(self._on_click)
        if client.client_id in self._in_3d:
            s.on_rect_select(modifier="shift")(self._on_rect_3d)
        else:
            s.on_rect_select()(self._on_rect)

    def show_3d(self, client, on: bool, board) -> None:
        """Point this page's camera at the 3D scene (behind the vehicle) or back at the board."""
        cid = client.client_id
        if on:
            self._in_3d.add(cid)
            self._ground_due = True
            self._arm_pointer(client)
            eye, target = chase_camera(self._nav.pose if self._nav is not None else Pose())
            with client.atomic():
                client.camera.position, client.camera.look_at = eye, target
                client.camera.up_direction = WORLD_UP_SCENE
            self.page.tell(HELP["3d"], client, seconds=6.0)
        else:
            self._in_3d.discard(cid)
            self._arm_pointer(client)
            board(client.camera)

    def _on_rect(self, event) -> None:
        self.drags_seen += 1
        if not self.operators.is_controller(event.client):
            self.page.tell("You are watching: take control to designate.", event.client)
            return
        pts = [plane_point(o, d) for o, d in _corner_rays(event)]
        if all(p is not None for p in pts):
            self.designate_plane_box(np.array(pts), event.client)

    def _on_click(self, event) -> None:
        if event.client is None or not self.operators.is_controller(event.client):
            return
        o, d = np.asarray(event.ray_origin), np.asarray(event.ray_direction)
        if event.client.client_id in self._in_3d:
            self.click_ground(o, d, event.client)
        else:
            self.click_scene(o, d, event.client)

    def click_ground(self, origin: np.ndarray, direction: np.ndarray, client=None) -> str:
        """A click's ray in the 3D scene -> a map click where it meets the ground."""
        xy = ground_hit(origin, direction, self.world.ground_z_m)
        if xy is None:
            return self.page.tell(
                "click ignored: it does not meet the ground near the vehicle", client
            )
        self._post(MapClick(float(xy[0]), float(xy[1])), client)
        return "ground"

    def _on_rect_3d(self, event) -> None:
        """A shift-drag in the 3D scene paints the ground rectangle its corners span."""
        if not self.operators.is_controller(event.client):
            return
        pts = [ground_hit(o, d, self.world.ground_z_m) for o, d in _corner_rays(event)]
        if any(p is None for p in pts):
            self.page.tell("drag ignored: all its corners must lie on the ground", event.client)
            return
        pts = np.array(pts)
        self._paint_area(pts.min(axis=0), pts.max(axis=0), event.client)

    def click_scene(self, origin: np.ndarray, direction: np.ndarray, client=None) -> str:
        """A click's ray -> a waypoint on the ground (panorama, view) or a map click."""
        L = self.layout
        px = pixel_of_click(L.map, origin, direction)
        if px is not None:
            nav = self._nav
            if nav is None or nav.occupancy is None:
                return self.page.tell("map click ignored: choose the map or waypoints mode", client)
            xy = map_pixel_to_xy(nav, (L.map.height_px, L.map.width_px), *px)
            self._post(MapClick(float(xy[0]), float(xy[1])), client)
            return "map"
        if self._drawn_mode != "waypoints":
            return "ignored"  # in servo mode a click is the start of nothing; drags designate
        for plane in (L.panorama, L.view):
            px = pixel_of_click(plane, origin, direction)
            if px is None:
                continue
            az, el = self._directions(plane, np.array([px]))
            self._post(
                AddWaypoint(float(az[0]), float(el[0]), self._drawn_stamp, plane.name), client
            )
            return "waypoint"
        return "ignored"

    def designate_plane_box(self, pts: np.ndarray, client=None) -> str:
        """A box on the scene plane (TL, TR, BR, BL) -> a Designate intent, or a notice."""
        L = self.layout
        px = np.array([L.map.pixel_of(x, y) for x, y in pts])
        if all(L.map.contains(*p) for p in px):
            return self._paint(px, client)
        for plane in (L.panorama, L.view):
            px = np.array([plane.pixel_of(x, y) for x, y in pts])
            inside = [plane.contains(*p) for p in px]
            if all(inside):
                break
        else:
            return self.page.tell(
                "drag ignored: the box must lie inside the panorama or the view", client
            )
        w, h = px[:, 0].max() - px[:, 0].min(), px[:, 1].max() - px[:, 1].min()
        if w < 4 or h < 4:
            return self.page.tell(
                "drag ignored: the box is too small (at least 4 x 4 pixels)", client
            )
        az, el = self._directions(plane, px)
        self._post(Designate(np.stack([az, el], axis=-1), plane.name), client)
        return "designated"

    def _directions(self, plane: ImagePlane, px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(azimuth, elevation), rad, vehicle frame, of pixels (N, 2) of the panorama or
        of the view as it is drawn now."""
        if plane is self.layout.panorama:
            return self.panorama.pixel_to_direction(px)
        return ray_to_direction(self._view.pixel_to_ray(px))

    def _paint(self, px: np.ndarray, client=None) -> str:
        nav = self._nav
        if nav is None or nav.occupancy is None:
            return self.page.tell(
                "drag on the map ignored: choose the map or waypoints mode", client
            )
        shape = (self.layout.map.height_px, self.layout.map.width_px)
        a = map_pixel_to_xy(nav, shape, *px.min(axis=0))
        b = map_pixel_to_xy(nav, shape, *px.max(axis=0))
        return self._paint_area(a, b, client)

    def _paint_area(self, a: np.ndarray, b: np.ndarray, client=None) -> str:
        """Paint the chosen kind over the map-frame rectangle with corners a, b (m)."""
        kind = str(self.paint_select.value)
        if kind == "off":
            return self.page.tell("drag on the map ignored: choose what to paint first", client)
        self._post(PaintArea(kind, float(a[0]), float(a[1]), float(b[0]), float(b[1])), client)
        return "painted"

    # ---------------------------------------------------------------- drawing
    def start(self) -> None:
        self._thread.start()
        self.operators.start()

    def _loop(self) -> None:
        period = 1.0 / self.rate_hz
        try:
            while not self._stop.is_set():
                t0 = time.monotonic()
                snap = self.link.snapshot()
                if snap is not None:
                    try:
                        self.draw(snap)
                    except Exception as exc:  # a drawing fault must never touch the vehicle
                        self.errors += 1
                        self.last_error = repr(exc)
                self._stop.wait(max(0.0, period - (time.monotonic() - t0)))
        except BaseException:
            self.link.post(EStop("ui thread died"))  # no operator view: no motion
            raise

    def draw(self, snap: Snapshot) -> None:
        pano, view_img, self._view = self.link.pictures(snap)
        pano, view_img = _rgb(pano), _rgb(view_img)
        draw_track(pano, view_img, self.panorama, snap)
        draw_waypoints(pano, view_img, self.panorama, self._view, snap)
        nav = snap.nav
        if nav is not None:
            self._nav = nav
            heavy = self.frames_shown % MAP_EVERY == 0
            if nav.occupancy is not None and heavy:
                self.map_handle.image = render_map(nav, MAP_PX)
            if self._in_3d:  # nobody looking: nothing sent
                self.world.draw_pose(nav, self._view, nav.ground_z_m)
                if heavy or self._ground_due:
                    self._ground_due = False
                    self.world.draw_ground(nav)
        if snap.mode != self._drawn_mode:  # changed, here or elsewhere (a replay, a test)
            self._drawn_mode = snap.mode
            self.mode_select.value = snap.mode
            self.help.content = HELP.get(snap.mode, "")
        if snap.speed_limit_m_s != self._drawn_speed:
            self._drawn_speed = snap.speed_limit_m_s
            self.speed.value = snap.speed_limit_m_s
        self._drawn_stamp = snap.stamp_s
        self.pano_handle.image = pano
        self.view_handle.image = view_img
        self.frames_shown += 1
        self.plots.draw(snap)
        if self.raw_toggle.value:
            img = self.link.raw(snap)
            if img is not None:
                scale = RAW_PX / max(img.shape[:2])
                small = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
                self.raw_image.image = _rgb(small)
        self.raw_image.visible = bool(self.raw_toggle.value)
        self.operators.draw_roles(snap.control)
        lines = status_lines(snap, self.info, self._frame_rate(snap))
        link = self.link.status_line()
        if link:
            lines.append(link)
        t = snap.telemetry
        if t is not None:
            new = [f for f in t.faults if f not in self._faults_shown]
            self._faults_shown = t.faults
            for f in new:
                self.page.tell(f"vehicle: {f}")
        self.status.content = "  \n".join(lines)
        self._tell_notices(snap)
        if self.errors:
            self.status.content += f"  \nUI errors: {self.errors} (last: {self.last_error})"

    def _tell_notices(self, snap: Snapshot) -> None:
        """The session's notices this page has not shown yet: to every page, or to the
        one they are addressed to (another console's operator: not here)."""
        for n in snap.recent:
            if n.number <= self._notices_seen:
                continue
            self._notices_seen = n.number
            if not n.to:
                self.page.tell(n.text)
            else:
                client = self.operators.client_of(n.to)
                if client is not None:
                    self.page.tell(n.text, client)

    def _frame_rate(self, snap: Snapshot) -> float:
        """The camera's frames per second, from frame indices and stamps over about 1 s."""
        t, i = snap.stamp_s, snap.frame_index
        t0, i0 = self._rate_mark
        if math.isnan(t0) or t < t0:  # the first draw, or a replay seeking back
            self._rate_mark = (t, i)
        elif t - t0 >= 1.0:
            self._fps = (i - i0) / (t - t0)
            self._rate_mark = (t, i)
        return self._fps

    def stop(self) -> None:
        self._stop.set()
        join_workers(self._thread)  # its draw in progress first: nothing drawn after
        self.operators.stop()
        self.page.stop()


def _rgb(image: np.ndarray) -> np.ndarray:
    """A picture (grey, or OpenCV's BGR) as RGB for the page: a copy, to draw on."""
    if image.ndim == 2:
        return cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
