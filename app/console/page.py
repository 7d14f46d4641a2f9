"""The operator's page (viser): live panorama and tracker view, status, E-STOP.

Images are planes in the 3D scene in front of a fixed camera, so scene clicks and
rectangle drags give exact image pixels (shared/notes/viser-in-the-browser.md). The UI
only posts intents to the session's inbox and reads the snapshot it publishes.

Exactly one page has control (app/control.py); the others watch, and any page may hit
E-STOP. The controlling page is pinged through the browser (a localStorage read, a real
round trip through its JavaScript) every 0.15 s: a closed tab, a frozen page or a dead
network ends the drive within the deadman time.
"""

from __future__ import annotations

import math
import threading
import time
import warnings
from collections import deque
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np
import viser
import viser.uplot as uplot

from app.console.map_view import MAP_PX, map_pixel_to_xy, render_map
from app.console.world_scene import WORLD_UP_SCENE, WorldScene, chase_camera, ground_hit
from app.session.control import ControlGate, is_loopback_only
from app.session.intents import (
    MODES,
    AddWaypoint,
    Cancel,
    Designate,
    FlightCommand,
    MapClick,
    PaintArea,
    Resume,
    SetMode,
    SetSpeedLimit,
)
from app.session.session import Session, Snapshot
from app.web.board import (
    CAMERA_FOV_RAD,
    ImagePlane,
    hold_camera,
    pixel_of_click,
    plane_point,
    screen_ray,
)
from app.web.token_door import TokenDoor
from tracking.errors import ConfigError
from tracking.frames import Pose, direction_to_ray, ray_to_direction
from tracking.views import Panorama, ViewLUT, VirtualView

UNITS_PER_PX = 0.01  # scene units per image pixel
PING_PERIOD_S = 0.2  # the controlling page's heartbeat
PINGS_IN_FLIGHT = 3
PLOT_S = 30.0  # seconds shown in the live plots
PLOT_HZ = 2.0  # how often the plots are sent to the pages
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
STATE_COLOURS = {
    "tracking": (0, 220, 0),
    "recovering": (255, 200, 0),
    "wide search": (255, 120, 0),
    "lost": (255, 40, 40),
}


def _corner_rays(event) -> list[tuple[np.ndarray, np.ndarray]]:
    """Scene rays (origin, direction) through a rectangle drag's corners (TL, TR, BR, BL),
    rebuilt from the page's own camera."""
    cam = event.client.camera
    (u0, v0), (u1, v1) = event.screen_min, event.screen_max
    return [
        screen_ray(cam.wxyz, cam.position, cam.fov, cam.aspect, u, v)
        for u, v in ((u0, v0), (u1, v0), (u1, v1), (u0, v1))
    ]


@dataclass(frozen=True)
class Layout:
    panorama: ImagePlane
    view: ImagePlane
    map: ImagePlane
    total_height: float

    @classmethod
    def make(cls, pano_w: int, pano_h: int, view_w: int, view_h: int) -> Layout:
        u = UNITS_PER_PX
        gap = 0.2
        total_h = pano_h * u + gap + view_h * u * 1.5
        top = -total_h / 2
        pano = ImagePlane("panorama", pano_w, pano_h, (0.0, top + pano_h * u / 2), u)
        view_y = top + pano_h * u + gap + view_h * u * 0.75
        view = ImagePlane("view", view_w, view_h, (0.0, view_y), u * 1.5)
        # the map to the view's right, as tall as the view at most, inside the panorama's width
        mu = min(view_h * u * 1.5, pano_w * u / 2 - view_w * u * 0.75 - 2 * gap) / MAP_PX
        mx = view_w * u * 0.75 + gap + MAP_PX * mu / 2
        return cls(pano, view, ImagePlane("map", MAP_PX, MAP_PX, (mx, view_y), mu), total_h)

    def fit_distance(self, aspect: float) -> float:
        """Camera distance that shows both images whole in a canvas of this aspect."""
        t = math.tan(CAMERA_FOV_RAD / 2)
        half_w = self.panorama.width_px * self.panorama.units_per_px / 2 * 1.02
        return max(half_w / (t * max(aspect, 0.1)), self.total_height / 2 * 1.02 / t)


class OperatorUI:
    """Serves the page and draws the session's snapshots at its own rate."""

    def __init__(
        self,
        session: Session,
        host: str = "127.0.0.1",
        port: int = 8080,
        panorama_width: int = 1024,
        rate_hz: float = 10.0,
        require_token: bool | None = None,
        watch_token: bool = False,
    ) -> None:
        self.session = session
        if session.control is None:  # the console always gates control
            need = not is_loopback_only(host) if require_token is None else require_token
            need = need or watch_token
            session.control = ControlGate(token=ControlGate.new_token() if need else None)
        self.gate: ControlGate = session.control
        if self.gate.token is None and not is_loopback_only(host):
            raise ConfigError(f"the console on {host} must gate control with a token")
        if self.gate.token is None and watch_token:
            raise ConfigError("watching behind the token needs a session token")
        self.token = self.gate.token
        self._roles: dict[int, object] = {}
        self._faults_shown: tuple[str, ...] = ()
        self.heartbeats = 0
        self.drags_seen = 0
        self.heartbeat_rtt_s: deque[float] = deque(maxlen=500)
        self.panorama = Panorama(session.camera.model, panorama_width)
        self.default_lut = ViewLUT.build(session.camera.model, VirtualView(0.0, 0.0))
        self.rate_hz = rate_hz
        self.layout = Layout.make(
            self.panorama.width,
            self.panorama.height,
            self.default_lut.view.width,
            self.default_lut.view.height,
        )
        self.door: TokenDoor | None = None
        if watch_token:  # viser on a private loopback port, behind the door
            self.server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
            try:
                self.door = TokenDoor(self.token, host, port, self.server.get_port())
            except OSError as exc:
                self.server.stop()
                raise ConfigError(f"cannot listen on {host}:{port}: {exc}") from exc
            self.url = f"http://{host}:{self.door.port}/"
        else:
            self.server = viser.ViserServer(host=host, port=port, verbose=False)
            self.url = f"http://{host}:{self.server.get_port()}/"
        self._stop = threading.Event()
        self._current_lut: ViewLUT = self.default_lut
        self.frames_shown = 0
        self._notices_seen = 0
        self.errors = 0
        self.last_error = ""
        self._build()
        self._thread = threading.Thread(target=self._loop, name="ui", daemon=True)
        self._pinger = threading.Thread(
            target=self._heartbeat_loop, name="ui-heartbeat", daemon=True
        )

    # ---------------------------------------------------------------- page
    def _build(self) -> None:
        s = self.server
        s.scene.set_up_direction("-y")
        s.scene.configure_default_lights(enabled=False, cast_shadow=False)
        s.gui.configure_theme(show_logo=False, show_share_button=False)
        s.gui.main_panel.dock_right()
        s.initial_camera.position = (0.0, 0.0, -self.layout.fit_distance(16 / 9))
        s.initial_camera.look_at = (0.0, 0.0, 0.0)
        s.initial_camera.up = (0.0, -1.0, 0.0)
        s.initial_camera.fov = CAMERA_FOV_RAD
        L = self.layout
        self.pano_handle = self._add_plane("/panorama", L.panorama, 80)
        self.view_handle = self._add_plane("/view", L.view, 85)
        self.map_handle = self._add_plane("/map", L.map, 90)
        self.world = WorldScene(
            s.scene,
            air=self.session.vehicle.capabilities.kind == "air",
            camera_height_m=self.session.waypoint_mode.camera_height_m,
        )
        self._in_3d: set[int] = set()  # pages looking at the 3D scene, not the board
        self._ground_due = False
        self._nav = None  # the NavView drawn last, for map clicks
        self._drawn_stamp = math.nan  # the frame the operator sees, for ground clicks
        self._drawn_mode = "servo"
        self._rate_mark, self._fps = (math.nan, 0), 0.0  # (stamp, index) for the frame rate
        # the status changes height as it speaks; last in the panel, it moves nothing the
        # operator aims at (E-STOP stays first, where it was last seen)
        self.status = s.gui.add_markdown("starting…", order=STATUS_ORDER)
        self.estop = s.gui.add_button("E-STOP", color="red", icon=viser.Icon.HAND_STOP)
        self.resume = s.gui.add_button("Resume (release E-STOP)", color="green")
        self.cancel = s.gui.add_button("Cancel target")
        cap = self.session.vehicle.capabilities.max_forward_m_s
        self.speed = s.gui.add_slider(
            "Speed limit (m/s)",
            min=0.0,
            max=cap,
            step=0.05,
            initial_value=self.session.speed_limit_m_s,
        )
        self.mode_select = s.gui.add_dropdown("Mode", MODES, initial_value="servo")
        self.mode_select.on_update(self._on_mode)
        self.paint_select = s.gui.add_dropdown(
            "Paint on the map", ("off", "risk", "keep-out", "clear"), initial_value="off"
        )
        self.help = s.gui.add_markdown(HELP["servo"])
        # the E-stop does not queue: it latches and stops the vehicle from this thread;
        # any page may press it, watching or not
        self.estop.on_click(lambda _: self.session.emergency_stop("button"))
        self.estop_key = s.gui.add_command(
            "E-STOP", description="stop the vehicle now (space bar)", hotkey="space"
        )
        self.estop_key.on_trigger(lambda _: self.session.emergency_stop("space bar"))
        self.resume.on_click(lambda e: self._if_controller(e, Resume()))
        self.cancel.on_click(lambda e: self._if_controller(e, Cancel()))
        self.speed.on_update(self._on_speed)
        if self.session.vehicle.capabilities.kind == "air":
            self.alt = s.gui.add_number("Take-off altitude (m)", 1.5, min=0.3, max=30.0, step=0.1)
            for name in ("arm", "takeoff", "land", "hold"):
                b = s.gui.add_button({"takeoff": "Take off"}.get(name, name.capitalize()))
                b.on_click(
                    lambda e, n=name: self._if_controller(
                        e, FlightCommand(n, float(self.alt.value))
                    )
                )
        self._build_plots()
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

    def _build_plots(self) -> None:
        """Live plots (uplot): the tracker's residual and correlation against their loss
        thresholds, the loop's cycle time, commanded and measured speed; PLOT_S seconds."""
        g = self.server.gui
        p = self.session.tracker_params
        self._plot_rows: deque = deque(maxlen=int(PLOT_S * self.rate_hz))
        self._plot_draws = 0
        self._thresholds = (p.max_residual, p.min_correlation)
        none = tuple(np.zeros(0) for _ in range(5))
        with g.add_folder("Plots", expand_by_default=False):
            self.track_plot = g.add_uplot(
                none,
                (
                    uplot.Series(label="t (s)"),
                    uplot.Series(label="residual", stroke="#d62728", width=2),
                    uplot.Series(label="max residual", stroke="#d62728", dash=(4, 4)),
                    uplot.Series(label="correlation", stroke="#1f77b4", width=2),
                    uplot.Series(label="min correlation", stroke="#1f77b4", dash=(4, 4)),
                ),
                title="tracker",
                scales={"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True)},
                aspect=2.0,
            )
            self.loop_plot = g.add_uplot(
                none,
                (
                    uplot.Series(label="t (s)"),
                    uplot.Series(label="cycle (ms)", stroke="#9467bd", width=2),
                    uplot.Series(label="speed cmd (m/s)", stroke="#2ca02c", width=2),
                    uplot.Series(label="speed (m/s)", stroke="#ff7f0e", width=2),
                    uplot.Series(label="yaw rate cmd (rad/s)", stroke="#8c564b", width=1),
                ),
                title="control loop",
                scales={"x": uplot.Scale(time=False, auto=True), "y": uplot.Scale(auto=True)},
                aspect=2.0,
            )

    def _draw_plots(self, snap: Snapshot) -> None:
        tr, t = snap.track, snap.telemetry
        nan = math.nan
        self._plot_rows.append(
            (
                snap.frame.stamp_s,
                tr.residual if tr is not None else nan,
                tr.correlation if tr is not None else nan,
                snap.cycle_s * 1e3,
                snap.command.forward_m_s,
                t.forward_m_s if t is not None else nan,
                snap.command.yaw_rate_rad_s,
            )
        )
        # the plots are sent at PLOT_HZ, not at every draw: each update is work for every
        # page's JavaScript, which a software-rendering browser has little of
        self._plot_draws += 1
        if self._plot_draws % max(1, round(self.rate_hz / PLOT_HZ)):
            return
        a = np.array(self._plot_rows, dtype=np.float64)
        max_res, min_corr = self._thresholds
        ones = np.ones(len(a))
        self.track_plot.data = (a[:, 0], a[:, 1], ones * max_res, a[:, 2], ones * min_corr)
        self.loop_plot.data = (a[:, 0], a[:, 3], a[:, 4], a[:, 5], a[:, 6])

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

    # ---------------------------------------------------------------- control
    def _if_controller(self, event, intent) -> bool:
        client = event.client
        if client is None or not self.gate.is_controller(client.client_id):
            if client is not None:
                client.add_notification(
                    "omniteleop", "You are watching: take control first.", auto_close_seconds=4.0
                )
            return False
        self.session.inbox.put(intent)
        return True

    def _on_speed(self, event) -> None:
        if event.client is None:  # our own reset below
            return
        if not self._if_controller(event, SetSpeedLimit(self.speed.value)):
            self.speed.value = self.session.speed_limit_m_s  # a watcher's slide is undone

    def take_control(self, client) -> bool:
        cid = client.client_id
        try:
            previous = self.gate.take(cid)
        except PermissionError as exc:
            client.add_notification("omniteleop", str(exc), auto_close_seconds=5.0)
            return False
        if previous is not None and previous != cid:
            # the new operator did not designate the current drive: end it
            self.session.stop_driving("control passed to another page")
            old = self.server.get_clients().get(previous)
            if old is not None:
                old.add_notification(
                    "omniteleop",
                    "Another page took control: you are watching.",
                    auto_close_seconds=6.0,
                )
        self._refresh_roles()
        return True

    def _unlock(self, client, token: str) -> None:
        if self.gate.authorise(client.client_id, token):
            client.add_notification("omniteleop", "Token accepted.", auto_close_seconds=3.0)
            if self.gate.controller is None:
                self.take_control(client)
            self._refresh_roles()
        else:
            client.add_notification("omniteleop", "Wrong token.", auto_close_seconds=4.0)

    def _refresh_roles(self) -> None:
        for cid, role in list(self._roles.items()):
            if self.gate.is_controller(cid):
                role.content = "**You have control.**"
            elif self.gate.may_control(cid):
                role.content = "Watching. *Take control* to drive."
            else:
                role.content = "Watching. Enter the session token to take control."

    def _heartbeat_loop(self) -> None:
        # pings overlap (a new one every period, up to PINGS_IN_FLIGHT waiting), so a slow
        # page still answers every period; only a page that stops answering misses beats
        pool = ThreadPoolExecutor(PINGS_IN_FLIGHT, thread_name_prefix="ui-ping")
        in_flight: list = []
        while not self._stop.wait(PING_PERIOD_S):
            in_flight = [f for f in in_flight if not f.done()]
            cid = self.gate.controller
            client = self.server.get_clients().get(cid) if cid is not None else None
            if client is not None and len(in_flight) < PINGS_IN_FLIGHT:
                in_flight.append(pool.submit(self._ping, client, cid))
        pool.shutdown(wait=False, cancel_futures=True)

    def _ping(self, client, cid: int) -> None:
        t0 = time.monotonic()
        try:  # a round trip through the page's JavaScript
            client.local_storage.get_item("omniteleop-heartbeat", timeout=2.0)
        except Exception:  # gone or frozen: no beat
            return
        self.heartbeat_rtt_s.append(time.monotonic() - t0)
        self.gate.beat(cid)
        self.heartbeats += 1

    def _on_disconnect(self, client) -> None:
        self._roles.pop(client.client_id, None)
        self._in_3d.discard(client.client_id)
        if self.gate.release(client.client_id):
            self.session.stop_driving("the controlling page closed")
        if not self.server.get_clients():  # nobody watching: no driving
            self.session.stop_driving("the last operator page closed")

    def _on_connect(self, client: viser.ClientHandle) -> None:
        self._arm_pointer(client)
        self._roles[client.client_id] = client.gui.add_markdown("")
        take = client.gui.add_button("Take control")
        take.on_click(lambda _: self.take_control(client))
        if self.gate.token is not None:
            field = client.gui.add_text("Session token", initial_value="")
            unlock = client.gui.add_button("Unlock control")
            unlock.on_click(lambda _: self._unlock(client, field.value))
        if self.gate.controller is None and self.gate.may_control(client.client_id):
            self.take_control(client)  # the first page on a loopback console drives
        self._refresh_roles()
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
            client.add_notification("omniteleop", HELP["3d"], auto_close_seconds=6.0)
        else:
            self._in_3d.discard(cid)
            self._arm_pointer(client)
            board(client.camera)

    def _on_rect(self, event) -> None:
        self.drags_seen += 1
        if not self.gate.is_controller(event.client.client_id):
            event.client.add_notification(
                "omniteleop",
                "You are watching: take control to designate.",
                auto_close_seconds=4.0,
            )
            return
        pts = [plane_point(o, d) for o, d in _corner_rays(event)]
        if all(p is not None for p in pts):
            self.designate_plane_box(np.array(pts))

    def _on_mode(self, event) -> None:
        if event.client is None:
            return
        name = str(self.mode_select.value)
        if self._if_controller(event, SetMode(name)):
            self.help.content = HELP.get(name, "")
        else:
            self.mode_select.value = self.session.mode  # a watcher's choice is undone

    def _on_click(self, event) -> None:
        if event.client is None or not self.gate.is_controller(event.client.client_id):
            return
        o, d = np.asarray(event.ray_origin), np.asarray(event.ray_direction)
        if event.client.client_id in self._in_3d:
            self.click_ground(o, d)
        else:
            self.click_scene(o, d)

    def click_ground(self, origin: np.ndarray, direction: np.ndarray) -> str:
        """A click's ray in the 3D scene -> a map click where it meets the ground."""
        xy = ground_hit(origin, direction, self.world.ground_z_m)
        if xy is None:
            return self._tell("click ignored: it does not meet the ground near the vehicle")
        self.session.inbox.put(MapClick(float(xy[0]), float(xy[1])))
        return "ground"

    def _on_rect_3d(self, event) -> None:
        """A shift-drag in the 3D scene paints the ground rectangle its corners span."""
        if not self.gate.is_controller(event.client.client_id):
            return
        pts = [ground_hit(o, d, self.world.ground_z_m) for o, d in _corner_rays(event)]
        if any(p is None for p in pts):
            self._tell("drag ignored: all its corners must lie on the ground")
            return
        pts = np.array(pts)
        self._paint_area(pts.min(axis=0), pts.max(axis=0))

    def click_scene(self, origin: np.ndarray, direction: np.ndarray) -> str:
        """A click's ray -> a waypoint on the ground (panorama, view) or a map click."""
        L = self.layout
        px = pixel_of_click(L.map, origin, direction)
        if px is not None:
            nav = self._nav
            if nav is None or nav.occupancy is None:
                return self._tell("map click ignored: choose the map or waypoints mode")
            xy = map_pixel_to_xy(nav, (L.map.height_px, L.map.width_px), *px)
            self.session.inbox.put(MapClick(float(xy[0]), float(xy[1])))
            return "map"
        if self.session.mode != "waypoints":
            return "ignored"  # in servo mode a click is the start of nothing; drags designate
        for plane in (L.panorama, L.view):
            px = pixel_of_click(plane, origin, direction)
            if px is None:
                continue
            az, el = self._directions(plane, np.array([px]))
            self.session.inbox.put(
                AddWaypoint(float(az[0]), float(el[0]), self._drawn_stamp, plane.name)
            )
            return "waypoint"
        return "ignored"

    def designate_plane_box(self, pts: np.ndarray) -> str:
        """A box on the scene plane (TL, TR, BR, BL) -> a Designate intent, or a notice."""
        L = self.layout
        px = np.array([L.map.pixel_of(x, y) for x, y in pts])
        if all(L.map.contains(*p) for p in px):
            return self._paint(px)
        for plane in (L.panorama, L.view):
            px = np.array([plane.pixel_of(x, y) for x, y in pts])
            inside = [plane.contains(*p) for p in px]
            if all(inside):
                break
        else:
            return self._tell("drag ignored: the box must lie inside the panorama or the view")
        w, h = px[:, 0].max() - px[:, 0].min(), px[:, 1].max() - px[:, 1].min()
        if w < 4 or h < 4:
            return self._tell("drag ignored: the box is too small (at least 4 x 4 pixels)")
        az, el = self._directions(plane, px)
        self.session.inbox.put(Designate(np.stack([az, el], axis=-1), plane.name))
        return "designated"

    def _directions(self, plane: ImagePlane, px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(azimuth, elevation), rad, vehicle frame, of pixels (N, 2) of the panorama or
        of the view as it is drawn now."""
        if plane is self.layout.panorama:
            return self.panorama.pixel_to_direction(px)
        return ray_to_direction(self._current_lut.view.pixel_to_ray(px))

    def _paint(self, px: np.ndarray) -> str:
        nav = self._nav
        if nav is None or nav.occupancy is None:
            return self._tell("drag on the map ignored: choose the map or waypoints mode")
        shape = (self.layout.map.height_px, self.layout.map.width_px)
        a = map_pixel_to_xy(nav, shape, *px.min(axis=0))
        b = map_pixel_to_xy(nav, shape, *px.max(axis=0))
        return self._paint_area(a, b)

    def _paint_area(self, a: np.ndarray, b: np.ndarray) -> str:
        """Paint the chosen kind over the map-frame rectangle with corners a, b (m)."""
        kind = str(self.paint_select.value)
        if kind == "off":
            return self._tell("drag on the map ignored: choose what to paint first")
        self.session.inbox.put(PaintArea(kind, float(a[0]), float(a[1]), float(b[0]), float(b[1])))
        return "painted"

    def _tell(self, text: str) -> str:
        for client in self.server.get_clients().values():
            client.add_notification("omniteleop", text, auto_close_seconds=4.0)
        return text

    # ---------------------------------------------------------------- drawing
    def start(self) -> None:
        self._thread.start()
        self._pinger.start()

    def _loop(self) -> None:
        period = 1.0 / self.rate_hz
        try:
            while not self._stop.is_set():
                t0 = time.monotonic()
                snap = self.session.snapshot
                if snap is not None:
                    try:
                        self.draw(snap)
                    except Exception as exc:  # a drawing fault must never touch the vehicle
                        self.errors += 1
                        self.last_error = repr(exc)
                self._stop.wait(max(0.0, period - (time.monotonic() - t0)))
        except BaseException:
            self.session.emergency_stop("ui thread died")  # no operator view: no motion
            raise

    def draw(self, snap: Snapshot) -> None:
        track = snap.track
        pano = cv2.cvtColor(self.panorama.render(snap.frame.image), cv2.COLOR_GRAY2RGB)
        self._current_lut = snap.lut or self.default_lut
        view = cv2.cvtColor(self._current_lut.render(snap.frame.image), cv2.COLOR_GRAY2RGB)
        if track is not None:
            colour = STATE_COLOURS.get(track.status, (255, 255, 255))
            c = self.panorama.direction_to_pixel(track.corners_rad[:, 0], track.corners_rad[:, 1])
            if np.ptp(c[:, 0]) < self.panorama.width / 2:  # not split by the seam
                cv2.polylines(pano, [np.round(c).astype(np.int32)], True, colour, 2)
            x0, y0, x1, y1 = (int(round(v)) for v in track.search_box_view_px)
            cv2.rectangle(view, (x0, y0), (x1, y1), (80, 160, 255), 1)  # search region
            cv2.polylines(view, [np.round(track.corners_view_px).astype(np.int32)], True, colour, 1)
        nav = snap.nav
        if nav is not None:
            wm = self.session.waypoint_mode
            for w in nav.waypoints:
                az, el = wm.direction_of(w, nav.pose)
                if el < -math.radians(1):  # below the horizon: where the ground point is seen
                    c = self.panorama.direction_to_pixel(az, el).reshape(2)
                    cv2.circle(pano, (int(c[0]), int(c[1])), 5, (30, 90, 255), 2)
                    cv2.putText(
                        pano,
                        str(w.number),
                        (int(c[0]) + 6, int(c[1]) - 4),
                        cv2.FONT_HERSHEY_SIMPLEX,
                        0.4,
                        (30, 90, 255),
                        1,
                    )
                    v = self._current_lut.view
                    q = v.ray_to_pixel(direction_to_ray(az, el))
                    if np.all(np.isfinite(q)) and v.contains(q):
                        cv2.circle(view, (int(q[0]), int(q[1])), 5, (30, 90, 255), 2)
            self._nav = nav
            heavy = self.frames_shown % MAP_EVERY == 0
            if nav.occupancy is not None and heavy:
                self.map_handle.image = render_map(nav, MAP_PX)
            if self._in_3d:  # nobody looking: nothing sent
                gz = self.session.waypoint_mode.ground_z(nav.pose)
                self.world.draw_pose(nav, self._current_lut.view, gz)
                if heavy or self._ground_due:
                    self._ground_due = False
                    self.world.draw_ground(nav)
        if snap.mode != self._drawn_mode:  # changed, here or elsewhere (a replay, a test)
            self._drawn_mode = snap.mode
            self.mode_select.value = snap.mode
            self.help.content = HELP.get(snap.mode, "")
        self._drawn_stamp = snap.frame.stamp_s
        self.pano_handle.image = pano
        self.view_handle.image = view
        self.frames_shown += 1
        self._draw_plots(snap)
        if self.raw_toggle.value:
            img = snap.frame.image
            scale = RAW_PX / max(img.shape[:2])
            small = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            self.raw_image.image = cv2.cvtColor(small, cv2.COLOR_GRAY2RGB)
        self.raw_image.visible = bool(self.raw_toggle.value)
        t = snap.telemetry
        lines = [
            f"**{snap.mode_status}** · mode {snap.mode} · tracker:"
            f" {track.status if track else '—'}",
            f"speed {t.forward_m_s if t else 0:.2f} m/s (cmd {snap.command.forward_m_s:.2f},"
            f" limit {snap.speed_limit_m_s:.2f}) · yaw rate {t.yaw_rate_rad_s if t else 0:.2f}"
            f" rad/s (cmd {snap.command.yaw_rate_rad_s:.2f})",
            f"camera {self._frame_rate(snap):.1f} frames/s · loop cycle"
            f" {snap.cycle_s * 1e3:.1f} ms",
        ]
        if track is not None:
            w, h = track.template_size_px
            lines.append(
                f"residual {track.residual:.2f} · correlation {track.correlation:.2f} ·"
                f" template {w:.0f}×{h:.0f} px · tracker {track.time_s * 1000:.1f} ms"
            )
        if t is not None:
            lines.append(
                f"{self.session.vehicle.capabilities.kind} · mode {t.mode or '—'} · "
                f"{'armed' if t.armed else 'disarmed'} · battery {t.battery_v:.1f} V · "
                f"link {t.link_age_s * 1000:.0f} ms, {t.link_quality:.0%}"
            )
            new = [f for f in t.faults if f not in self._faults_shown]
            self._faults_shown = t.faults
            for f in new:
                self._tell(f"vehicle: {f}")
            if t.faults:
                lines.append("**faults:** " + "; ".join(t.faults))
        age = self.gate.heartbeat_age_s()
        lines.append(
            f"control: page {self.gate.controller if self.gate.controller is not None else '—'}"
            + (f" · heard {age * 1000:.0f} ms ago" if math.isfinite(age) else "")
        )
        self.status.content = "  \n".join(lines)
        self._notices_seen, texts = self.session.notices_since(self._notices_seen)
        for n in texts:
            self._tell(n)
        if self.errors:
            self.status.content += f"  \nUI errors: {self.errors} (last: {self.last_error})"

    def _frame_rate(self, snap: Snapshot) -> float:
        """The camera's frames per second, from frame indices and stamps over about 1 s."""
        t, i = snap.frame.stamp_s, snap.frame.index
        t0, i0 = self._rate_mark
        if math.isnan(t0) or t < t0:  # the first draw, or a replay seeking back
            self._rate_mark = (t, i)
        elif t - t0 >= 1.0:
            self._fps = (i - i0) / (t - t0)
            self._rate_mark = (t, i)
        return self._fps

    def stop(self) -> None:
        self._stop.set()
        for t in (self._thread, self._pinger):
            if t.is_alive():
                t.join(timeout=2.0)
        if self.door is not None:
            self.door.stop()
        self.server.stop()
