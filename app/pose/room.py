"""The pose room (the POSIT seed): the vehicle's forward camera looks at a known box; the
operator clicks its corners (or asks the detector for them), and the vehicle's pose
comes out of POSIT and the chain box -> camera -> vehicle -> world. It is drawn in a 3D
diorama beside the true pose when there is one (the simulator plays the motion-capture
system), and sent to a MAVLink vehicle as VISION_POSITION_ESTIMATE when asked.

The page is a board of images before a fixed camera (app/image_page.py): the camera
image on the left, the diorama on the right. The room only nudges the vehicle for a
bounded time (and stops it after); it binds to the loopback interface only.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import cv2
import numpy as np
import viser.transforms as vtf

from app.web.board import CAMERA_FOV_RAD, ImagePlane, board_camera, hold_camera, pixel_of_click
from app.web.page import Page
from app.workers import join_workers
from drivers.base import STOP, Telemetry, Vehicle, VelocityCommand
from drivers.cameras.source import CameraSource
from drivers.errors import CameraError, VehicleError
from tracking.cameras import PinholeCamera
from tracking.errors import ConfigError, CornersNotFound, PoseError
from tracking.frames import Pose, rot_x
from tracking.pose.box_corners import detect_corners as find_box_corners
from tracking.pose.box_target import BoxTarget, refine_clicks, vehicle_from_cv_camera, vehicle_pose
from tracking.pose.posit import homogeneous

UNITS_PER_PX = 0.01
DIORAMA_M = 2.0  # scene units per metre
NUDGE_S = 1.0  # one nudge: this long at the nudge speed, then a stop
CAMERA_RETRY_S = 0.5  # after a failed read, before the next
NUDGE_M_S = 0.3
NUDGES = {
    "forward": VelocityCommand(forward_m_s=NUDGE_M_S),
    "back": VelocityCommand(forward_m_s=-NUDGE_M_S),
    "left": VelocityCommand(lateral_m_s=NUDGE_M_S),
    "right": VelocityCommand(lateral_m_s=-NUDGE_M_S),
    "up": VelocityCommand(vertical_m_s=NUDGE_M_S),
    "down": VelocityCommand(vertical_m_s=-NUDGE_M_S),
    "yaw left": VelocityCommand(yaw_rate_rad_s=0.3),
    "yaw right": VelocityCommand(yaw_rate_rad_s=-0.3),
}


@dataclass(frozen=True)
class Still:
    """The frame the operator clicks on, with the true pose when the vehicle knows it."""

    image: np.ndarray
    truth: Pose | None
    stamp_s: float


@dataclass(frozen=True)
class Estimate:
    pose: Pose  # the vehicle in the world
    truth: Pose | None
    rms_px: float
    method: str
    corners_px: np.ndarray  # the image points used (full-image pixels)
    source: str  # "clicks" or "detector"

    def errors(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Position error (m, world x y z) and roll/pitch/yaw error (rad), or None."""
        if self.truth is None:
            return None
        dp = self.pose.position_m - self.truth.position_m
        da = np.array(
            [
                self.pose.roll_rad - self.truth.roll_rad,
                self.pose.pitch_rad - self.truth.pitch_rad,
                self.pose.yaw_rad - self.truth.yaw_rad,
            ]
        )
        return dp, (da + math.pi) % (2 * math.pi) - math.pi


def diorama_rotation() -> np.ndarray:
    """Scene <- world for the diorama: world x (toward the wall) into the screen, y (left)
    to the screen's left, z up; tipped 28 degrees so the ground shows."""
    base = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    return rot_x(math.radians(28.0)) @ base


class PoseRoom:
    """Serves the pose room's page; reads the camera on its own thread."""

    def __init__(
        self,
        vehicle: Vehicle,
        camera: CameraSource,
        target: BoxTarget,
        host: str = "127.0.0.1",
        port: int = 8081,
        camera_mount: Pose | None = None,
        altitude_m: float = 0.6,
        rate_hz: float = 10.0,
    ) -> None:
        if not isinstance(camera.model, PinholeCamera):
            raise ConfigError("the pose room needs a pinhole camera (e.g. camera=forward)")
        self.vehicle, self.camera, self.target = vehicle, camera, target
        self.model: PinholeCamera = camera.model
        self.vehicle_from_camera = vehicle_from_cv_camera(camera_mount or Pose())
        self.altitude_m = altitude_m
        # the simulator's pose is the truth (the seed's motion capture); a real vehicle's
        # own estimate is only something to compare with
        sim = getattr(vehicle, "kind", "").startswith("sim://")
        self.truth_label = "truth" if sim else "vehicle's own"
        self.rate_hz = rate_hz
        m = self.model
        self.plane = ImagePlane(
            "camera", m.width, m.height, (-m.width * UNITS_PER_PX / 2 - 0.1, 0.0), UNITS_PER_PX
        )
        self.half_width = m.width * UNITS_PER_PX + 0.2
        self._lock = threading.Lock()
        self.live: Still | None = None
        self.still: Still | None = None  # frozen for clicking
        self.clicks: list[tuple[float, float]] = []
        self.estimate: Estimate | None = None
        self.estimates_sent = 0
        self.messages: list[str] = []
        self._nudge: tuple[VelocityCommand, float] | None = None
        self._stop = threading.Event()
        self.frames_shown = 0
        self.errors = 0  # drawing faults
        self.camera_faults = 0  # reads that failed (said on the page once per outage)
        self.page = Page("pose room", host, port)  # the loopback interface only
        self.server, self.url = self.page.server, self.page.url
        self._build()
        self._thread = threading.Thread(target=self._loop, name="pose-room", daemon=True)

    # ---------------------------------------------------------------- page
    def fit_distance(self, aspect: float) -> float:
        t = math.tan(CAMERA_FOV_RAD / 2)
        half_h = self.model.height * UNITS_PER_PX / 2 * 1.15
        return max(self.half_width * 1.05 / (t * max(aspect, 0.1)), half_h / t)

    def _build(self) -> None:
        s = self.server
        board_camera(s, self.fit_distance(16 / 9))
        p = self.plane
        self.image_handle = s.scene.add_image(
            "/camera",
            np.zeros((p.height_px, p.width_px, 3), np.uint8),
            p.width_px * p.units_per_px,
            p.height_px * p.units_per_px,
            format="jpeg",
            jpeg_quality=85,
            cast_shadow=False,
            receive_shadow=False,
            position=(*p.centre_xy, 0.0),
        )
        self._build_diorama()
        names = ", ".join(self.target.clicked_names)
        self.help = s.gui.add_markdown(f"Click the box's corners in this order: {names}.")
        self.status = s.gui.add_markdown("starting…")
        self.result = s.gui.add_markdown("")
        self.freeze = s.gui.add_button("Freeze frame")
        self.undo = s.gui.add_button("Undo last click")
        self.clear = s.gui.add_button("Clear (live image)")
        self.detect = s.gui.add_button("Detect corners automatically")
        self.freeze.on_click(lambda _: self.freeze_frame())
        self.undo.on_click(lambda _: self._undo())
        self.clear.on_click(lambda _: self.clear_clicks())
        self.detect.on_click(lambda _: self.detect_corners())
        self.send = None
        if hasattr(self.vehicle, "send_vision_pose"):
            self.send = s.gui.add_checkbox("Send to the vehicle (VISION_POSITION_ESTIMATE)", True)
        with s.gui.add_folder("Fly"):
            self.stop_button = s.gui.add_button("STOP", color="red")
            self.stop_button.on_click(lambda _: self.stop_vehicle())
            if self.vehicle.capabilities.kind == "air":
                for name, action in (
                    ("Arm", self.vehicle.arm),
                    (
                        f"Take off to {self.altitude_m:.1f} m",
                        lambda: self.vehicle.takeoff(self.altitude_m),
                    ),
                    ("Land", self.vehicle.land),
                ):
                    b = s.gui.add_button(name)
                    b.on_click(lambda _, a=action, n=name: self._flight(n, a))
            for name in NUDGES:
                b = s.gui.add_button(f"Nudge {name}")
                b.on_click(lambda _, n=name: self.nudge(n))
        s.scene.on_click()(self._on_click)
        s.on_client_connect(lambda client: hold_camera(client, self.fit_distance))

    def _build_diorama(self) -> None:
        s = self.server
        R = diorama_rotation()
        s.scene.add_frame(
            "/diorama",
            show_axes=False,
            scale=DIORAMA_M,
            wxyz=vtf.SO3.from_matrix(R).wxyz,
            position=(self.half_width / 2 + 0.2, -0.4, 2.5)
            - R @ np.array([2.6, 0.0, 0.4]) * DIORAMA_M,
        )
        s.scene.add_grid(
            "/diorama/ground", 4.0, 3.0, plane="xy", cell_size=0.5, position=(2.4, 0.0, 0.0)
        )
        T = self.target.world_from_box
        c = self.target.corners_m @ T[:3, :3].T + T[:3, 3]
        lo, hi = c.min(axis=0), c.max(axis=0)
        s.scene.add_box(
            "/diorama/box", (240, 240, 240), tuple(hi - lo), position=tuple((lo + hi) / 2)
        )
        f = self.model
        self.fov = 2 * math.atan(f.height / 2 / f.fy)
        self.true_frustum = self._frustum("/diorama/true", (0, 200, 0))
        self.est_frustum = self._frustum("/diorama/estimate", (255, 120, 0))

    def _frustum(self, name: str, colour: tuple[int, int, int]):
        m = self.model
        return self.server.scene.add_camera_frustum(
            name, self.fov, m.width / m.height, scale=0.25, color=colour, visible=False
        )

    # ---------------------------------------------------------------- operator
    def freeze_frame(self) -> Still | None:
        with self._lock:
            if self.still is None:
                self.still = self.live
            self.clicks = []
            return self.still

    def clear_clicks(self) -> None:
        with self._lock:
            self.still, self.clicks = None, []

    def _undo(self) -> None:
        with self._lock:
            if self.clicks:
                self.clicks.pop()

    def _on_click(self, event) -> None:
        px = pixel_of_click(self.plane, event.ray_origin, event.ray_direction)
        if px is None:
            return  # off the image (the diorama, the margin): not a corner
        self.add_click(*px)

    def add_click(self, x_px: float, y_px: float) -> None:
        """One corner click, in image pixels; the first freezes the frame."""
        n = len(self.target.clicked_names)
        with self._lock:
            if self.still is None:
                self.still = self.live
            if self.still is None:
                return
            if len(self.clicks) >= n:
                self.clicks = []  # a sixth click starts a new set
            self.clicks.append((x_px, y_px))
            ready = len(self.clicks) == n
            still, clicks = self.still, np.array(self.clicks)
        if ready:
            refined = refine_clicks(still.image, clicks)
            self._solve(still, self.target.clicked_points_m, refined, "clicks")

    def detect_corners(self) -> Estimate | None:
        still = self.freeze_frame()
        if still is None:
            return None
        m = self.model
        try:
            det = find_box_corners(
                still.image,
                self.target.corners_m,
                0.5 * (m.fx + m.fy),
                (m.cx, m.cy),
                self.target.prior,
            )
        except CornersNotFound as exc:
            self._say(f"detector: {exc}")
            return None
        return self._solve(still, self.target.corners_m[det.labels], det.corners_px, "detector")

    def _solve(self, still: Still, object_m, image_px, source: str) -> Estimate | None:
        try:
            pose, est = vehicle_pose(
                self.target, object_m, image_px, self.model, self.vehicle_from_camera
            )
        except PoseError as exc:
            self._say(f"no pose from these corners: {exc}")
            return None
        e = Estimate(pose, still.truth, est.reprojection_rms_px, est.method, image_px, source)
        self.estimate = e
        if self.send is not None and self.send.value:
            try:
                self.vehicle.send_vision_pose(pose)
                self.estimates_sent += 1
            except VehicleError as exc:
                self._say(f"VISION_POSITION_ESTIMATE not sent: {exc}")
        return e

    def nudge(self, name: str) -> None:
        self._nudge = (NUDGES[name], time.monotonic() + NUDGE_S)

    def stop_vehicle(self) -> None:
        self._nudge = None
        self.vehicle.stop()

    def _flight(self, name: str, action) -> None:
        try:
            action()
        except VehicleError as exc:
            self._say(f"{name}: {exc}")

    def _say(self, text: str) -> None:
        self.messages.append(text)
        self.page.tell(text, seconds=5.0)

    # ---------------------------------------------------------------- loop
    def start(self) -> None:
        self._thread.start()

    def _loop(self) -> None:
        period = 1.0 / self.rate_hz
        last_draw = 0.0
        blind = False  # the camera is failing: said once, not every frame
        try:
            while not self._stop.is_set():
                try:
                    frame = self.camera.read()  # paces the loop (a real or realtime camera)
                except CameraError as exc:
                    self.camera_faults += 1
                    if not blind:
                        self._blind(exc)
                    blind = True
                    self._stop.wait(CAMERA_RETRY_S)  # (a live camera may come back)
                    continue
                if blind:
                    self._say("camera: frames again")
                    blind = False
                telemetry = self.vehicle.telemetry()
                truth = telemetry.pose if telemetry is not None else None
                self.live = Still(frame.image, truth, frame.stamp_s)
                self._drive()
                if time.monotonic() - last_draw >= period:
                    last_draw = time.monotonic()
                    try:
                        self.draw(telemetry)
                    except Exception:  # a drawing fault must not stop the loop
                        self.errors += 1
        except StopIteration:
            pass
        finally:
            self.vehicle.stop()

    def _blind(self, exc: CameraError) -> None:
        """The camera failed: no nudge goes on unseen, and no new still is taken from the
        last frame (the frozen one, if any, stays, with its stamp)."""
        self._nudge = None
        self.live = None
        try:
            self.vehicle.stop()
            tail = "vehicle stopped"
        except VehicleError as stop_exc:
            tail = f"and the stop failed: {stop_exc}"
        self._say(f"camera: {exc} — {tail}")

    def _drive(self) -> None:
        nudge = self._nudge
        if nudge is None:
            return
        cmd, until = nudge
        if time.monotonic() < until:
            self.vehicle.send(cmd)
        else:
            self._nudge = None
            self.vehicle.send(STOP)

    def draw(self, telemetry: Telemetry | None) -> None:
        with self._lock:
            still, clicks = self.still, list(self.clicks)
        shown = still if still is not None else self.live
        img = cv2.cvtColor(shown.image, cv2.COLOR_GRAY2RGB)
        for i, (x, y) in enumerate(clicks):
            cv2.drawMarker(img, (round(x), round(y)), (255, 60, 60), cv2.MARKER_CROSS, 14, 1)
            cv2.putText(
                img,
                str(i + 1),
                (round(x) + 5, round(y) - 5),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.4,
                (255, 60, 60),
                1,
            )
        e = self.estimate
        if e is not None and still is not None:
            for x, y in e.corners_px:
                cv2.circle(img, (round(x), round(y)), 4, (255, 140, 0), 1)
        self.image_handle.image = img
        self.frames_shown += 1
        n = len(self.target.clicked_names)
        nxt = self.target.clicked_names[len(clicks)] if len(clicks) < n else "done"
        t = telemetry
        self.status.content = (
            f"{'frozen frame' if still is not None else 'live'} · clicks {len(clicks)}/{n}"
            f" · next: **{nxt}**  \n"
            + (f"{t.mode or '—'} · {'armed' if t.armed else 'disarmed'}" if t else "")
        )
        self._draw_poses(e, shown.truth)

    def _draw_poses(self, e: Estimate | None, truth: Pose | None) -> None:
        for handle, pose in ((self.true_frustum, truth), (self.est_frustum, e.pose if e else None)):
            if pose is None:
                handle.visible = False
                continue
            T = homogeneous(pose.rotation, pose.position_m) @ self.vehicle_from_camera
            handle.wxyz = vtf.SO3.from_matrix(T[:3, :3]).wxyz
            handle.position = tuple(T[:3, 3])
            handle.visible = True
        if e is None:
            self.result.content = ""
            return
        rows = [f"**estimate** ({e.source}, {e.method}, {e.rms_px:.2f} px rms)", ""]
        rows.append("| | x (cm) | y (cm) | z (cm) | roll (°) | pitch (°) | yaw (°) |")
        rows.append("|---|---|---|---|---|---|---|")
        rows.append("| estimate | " + _fmt(e.pose) + " |")
        err = e.errors()
        if err is not None:
            rows.append(f"| {self.truth_label} | " + _fmt(e.truth) + " |")
            dp, da = err
            rows.append(
                "| error | "
                + " | ".join(f"{v * 100:.1f}" for v in dp)
                + " | "
                + " | ".join(f"{math.degrees(v):.2f}" for v in da)
                + " |"
            )
        rows.append(f"\nsent to the vehicle: {self.estimates_sent}")
        self.result.content = "\n".join(rows)

    def stop(self) -> None:
        self._stop.set()
        join_workers(self._thread)
        self.page.stop()


def _fmt(p: Pose) -> str:
    return " | ".join(
        [f"{v * 100:.1f}" for v in p.position_m]
        + [f"{math.degrees(v):.2f}" for v in (p.roll_rad, p.pitch_rad, p.yaw_rad)]
    )
