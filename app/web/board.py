"""A page of images the operator clicks on: image planes in the 3D scene before a fixed
camera, so a scene click or a rectangle drag gives exact image pixels
(shared/notes/viser-in-the-browser.md). Shared by the console and the pose room."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import viser

CAMERA_FOV_RAD = math.radians(60.0)


@dataclass(frozen=True)
class ImagePlane:
    """An image shown on the scene plane z = 0: +x image right, +y image down."""

    name: str
    width_px: int
    height_px: int
    centre_xy: tuple[float, float]
    units_per_px: float

    def _top_left(self) -> tuple[float, float]:
        return (
            self.centre_xy[0] - self.width_px * self.units_per_px / 2,
            self.centre_xy[1] - self.height_px * self.units_per_px / 2,
        )

    def pixel_of(self, x: float, y: float) -> tuple[float, float]:
        """Image pixel (pixel centres at integers) of a point on the plane."""
        left, top = self._top_left()
        return (x - left) / self.units_per_px - 0.5, (y - top) / self.units_per_px - 0.5

    def point_of(self, px: float, py: float) -> tuple[float, float]:
        left, top = self._top_left()
        return left + (px + 0.5) * self.units_per_px, top + (py + 0.5) * self.units_per_px

    def contains(self, px: float, py: float) -> bool:
        return -0.5 <= px <= self.width_px - 0.5 and -0.5 <= py <= self.height_px - 0.5


def screen_ray(wxyz, position, fov_rad: float, aspect: float, u: float, v: float):
    """World ray (origin, direction) through screen point (u, v) in 0..1 (OpenCV style)."""
    w, x, y, z = wxyz
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    t = math.tan(fov_rad / 2)
    d = R @ np.array([(2 * u - 1) * t * aspect, (2 * v - 1) * t, 1.0])
    return np.asarray(position, dtype=np.float64), d / np.linalg.norm(d)


def plane_point(origin: np.ndarray, direction: np.ndarray) -> tuple[float, float] | None:
    """Where a ray meets the image plane z = 0, or None if it does not."""
    if abs(direction[2]) < 1e-12:
        return None
    t = -origin[2] / direction[2]
    if t <= 0:
        return None
    p = origin + t * direction
    return float(p[0]), float(p[1])


def hold_camera(
    client: viser.ClientHandle,
    distance_of_aspect: Callable[[float], float],
    held: Callable[[], bool] = lambda: True,
) -> Callable:
    """Keep the client's camera at (0, 0, -distance) looking at the origin, image up -y:
    the page is a flat board of images, whatever the mouse wheel or a drag tries; while
    held() says so. Returns the snap-back, to call when held() turns true again."""

    def snap_back(cam) -> None:
        if not held():
            return
        home = np.array([0.0, 0.0, -distance_of_aspect(cam.aspect)])
        if (
            np.linalg.norm(np.asarray(cam.position) - home) > 1e-4
            or abs(cam.fov - CAMERA_FOV_RAD) > 1e-6
        ):
            with client.atomic():
                cam.fov = CAMERA_FOV_RAD
                cam.position, cam.look_at, cam.up_direction = home, (0, 0, 0), (0, -1, 0)

    client.camera.on_update(snap_back)
    snap_back(client.camera)
    return snap_back


def pixel_of_click(plane: ImagePlane, origin, direction) -> tuple[float, float] | None:
    """The image pixel a scene click's ray lands on, or None if it misses the image."""
    hit = plane_point(np.asarray(origin, np.float64), np.asarray(direction, np.float64))
    if hit is None:
        return None
    px, py = plane.pixel_of(*hit)
    return (px, py) if plane.contains(px, py) else None


def board_camera(server: viser.ViserServer, distance: float) -> None:
    """Set a board page's scene up: image up is -y, the panel docked right, the initial
    camera (and "Reset View") at (0, 0, -distance) looking at the origin."""
    s = server
    s.scene.set_up_direction("-y")
    s.gui.main_panel.dock_right()
    s.initial_camera.position = (0.0, 0.0, -distance)
    s.initial_camera.look_at = (0.0, 0.0, 0.0)
    s.initial_camera.up = (0.0, -1.0, 0.0)
    s.initial_camera.fov = CAMERA_FOV_RAD
