"""Virtual perspective views of a camera image by lookup table (built once, applied per
frame), the view bank, view transfer between views, and the panorama.

Frames and angles as tracking/frames.py writes them; pixel centres at integers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import cv2
import numpy as np

from tracking.cameras.models import Camera
from tracking.frames import (
    TWO_PI,
    as_pixels,
    as_rays,
    direction_to_ray,
    unit_rays,
    wrap_angle,
)


@dataclass(frozen=True)
class VirtualView:
    """A virtual perspective view looking along (azimuth_rad, altitude_rad).

    Columns run along r = (sin a, -cos a, 0), rows along d = c x r; principal point
    ((width-1)/2, (height-1)/2); focal length f in pixels.
    """

    azimuth_rad: float
    altitude_rad: float
    width: int = 300
    height: int = 200
    f: float = 175.0

    def __post_init__(self) -> None:
        for name in ("azimuth_rad", "altitude_rad", "f"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"view {name} must be finite")
        if self.width < 2 or self.height < 2 or self.f <= 0:
            raise ValueError("view width/height must be >= 2 and f > 0")
        if abs(self.altitude_rad) >= math.pi / 2:
            raise ValueError("view altitude must be within (-90, 90) degrees")

    @cached_property
    def rotation(self) -> np.ndarray:
        """R (3, 3), vehicle -> view: rows r (right), d (down), c (forward)."""
        a, e = self.azimuth_rad, self.altitude_rad
        c = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
        r = np.array([math.sin(a), -math.cos(a), 0.0])
        d = np.cross(c, r)
        return np.stack([r, d, c])

    @cached_property
    def K(self) -> np.ndarray:
        return np.array(
            [
                [self.f, 0.0, (self.width - 1) / 2.0],
                [0.0, self.f, (self.height - 1) / 2.0],
                [0.0, 0.0, 1.0],
            ]
        )

    def pixel_to_ray(self, pixels: Any) -> np.ndarray:
        """Unit rays (..., 3), vehicle frame, of view pixels (..., 2)."""
        p = as_pixels(pixels)
        cam = np.stack(
            [
                p[..., 0] - (self.width - 1) / 2.0,
                p[..., 1] - (self.height - 1) / 2.0,
                np.full(p.shape[:-1], self.f),
            ],
            axis=-1,
        )
        return unit_rays(cam @ self.rotation)

    def pixel_to_direction_fast(self, px: float, py: float) -> tuple[float, float]:
        """(azimuth, elevation) of one view pixel; no input checks (the per-frame path)."""
        R = self.rotation
        x, y = px - (self.width - 1) / 2.0, py - (self.height - 1) / 2.0
        vx = x * R[0, 0] + y * R[1, 0] + self.f * R[2, 0]
        vy = x * R[0, 1] + y * R[1, 1] + self.f * R[2, 1]
        vz = x * R[0, 2] + y * R[1, 2] + self.f * R[2, 2]
        return math.atan2(vy, vx), math.atan2(vz, math.hypot(vx, vy))

    def direction_to_pixel_fast(self, azimuth_rad: float, elevation_rad: float):
        """View pixel (px, py) of one direction, or None behind the view; no input checks."""
        ce = math.cos(elevation_rad)
        r = (ce * math.cos(azimuth_rad), ce * math.sin(azimuth_rad), math.sin(elevation_rad))
        R = self.rotation
        cx = R[0, 0] * r[0] + R[0, 1] * r[1] + R[0, 2] * r[2]
        cy = R[1, 0] * r[0] + R[1, 1] * r[1] + R[1, 2] * r[2]
        cz = R[2, 0] * r[0] + R[2, 1] * r[1] + R[2, 2] * r[2]
        if cz <= 1e-12:
            return None
        return (
            self.f * cx / cz + (self.width - 1) / 2.0,
            self.f * cy / cz + (self.height - 1) / 2.0,
        )

    def ray_to_pixel(self, rays: Any) -> np.ndarray:
        """View pixels (..., 2) of rays (..., 3); NaN for rays behind the view."""
        cam = as_rays(rays) @ self.rotation.T
        z = np.where(cam[..., 2] > 1e-12, cam[..., 2], np.nan)
        return np.stack(
            [
                self.f * cam[..., 0] / z + (self.width - 1) / 2.0,
                self.f * cam[..., 1] / z + (self.height - 1) / 2.0,
            ],
            axis=-1,
        )

    def contains(self, pixels: Any, margin_px: float = 0.0) -> np.ndarray:
        p = np.asarray(pixels, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            return (
                (p[..., 0] >= margin_px)
                & (p[..., 0] <= self.width - 1 - margin_px)
                & (p[..., 1] >= margin_px)
                & (p[..., 1] <= self.height - 1 - margin_px)
            )

    @classmethod
    def from_dict(cls, d: dict) -> VirtualView:
        """From init.json's view object (degrees)."""
        return cls(
            azimuth_rad=math.radians(float(d["azimuth_deg"])),
            altitude_rad=math.radians(float(d["altitude_deg"])),
            width=int(d.get("width", 300)),
            height=int(d.get("height", 200)),
            f=float(d.get("f", 175.0)),
        )

    def to_dict(self) -> dict:
        return {
            "azimuth_deg": math.degrees(self.azimuth_rad),
            "altitude_deg": math.degrees(self.altitude_rad),
            "width": self.width,
            "height": self.height,
            "f": self.f,
        }


def view_transfer_homography(view_from: VirtualView, view_to: VirtualView) -> np.ndarray:
    """H (3, 3) mapping pixels of view_from to view_to: H = K2 R2 R1^T K1^-1."""
    return view_to.K @ view_to.rotation @ view_from.rotation.T @ np.linalg.inv(view_from.K)


def apply_homography(H: np.ndarray, pixels: Any) -> np.ndarray:
    p = as_pixels(pixels)
    h = p @ H[:, :2].T + H[:, 2]
    return h[..., :2] / h[..., 2:3]


def apply_maps(
    image: np.ndarray, map_x: np.ndarray, map_y: np.ndarray, out: np.ndarray | None = None
) -> np.ndarray:
    """Bilinear remap through lookup maps; pixels mapped outside the image come out black."""
    return cv2.remap(
        image,
        map_x,
        map_y,
        cv2.INTER_LINEAR,
        dst=out,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )


def lookup_maps(camera: Camera, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """cv2.remap maps (float32) into a camera image for a grid of rays (H, W, 3).

    Rays the camera does not image map far outside the image, so remap paints them black.
    """
    uv = camera.project(rays)
    if getattr(camera, "wraps_u", False):
        # the seam of a 360-degree frame: its last half pixel reads the edge column, not
        # the black beyond it (at most half a pixel off, in one column)
        uv[..., 0] = np.clip(uv[..., 0], 0.0, camera.width - 1.0)
    uv[~camera.imaged(rays)] = -1e4
    uv = np.nan_to_num(uv, nan=-1e4)
    return (
        np.ascontiguousarray(uv[..., 0], dtype=np.float32),
        np.ascontiguousarray(uv[..., 1], dtype=np.float32),
    )


@dataclass(frozen=True, eq=False)
class ViewLUT:
    """A virtual view with its lookup table into one camera's image (built once)."""

    view: VirtualView
    camera: Camera
    map_x: np.ndarray = field(repr=False)
    map_y: np.ndarray = field(repr=False)

    @classmethod
    def build(cls, camera: Camera, view: VirtualView) -> ViewLUT:
        v, u = np.mgrid[0 : view.height, 0 : view.width].astype(np.float64)
        return cls(view, camera, *lookup_maps(camera, view.pixel_to_ray(np.stack([u, v], axis=-1))))

    def render(self, image: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The whole view remapped from a camera image (bilinear)."""
        return apply_maps(image, self.map_x, self.map_y, out)

    def render_roi(
        self, image: np.ndarray, x0: int, y0: int, w: int, h: int, out: np.ndarray | None = None
    ) -> np.ndarray:
        """Only the sub-window [x0, x0+w) x [y0, y0+h) of the view (clipped to it)."""
        x0, y0 = max(0, x0), max(0, y0)
        x1, y1 = min(self.view.width, x0 + w), min(self.view.height, y0 + h)
        return apply_maps(image, self.map_x[y0:y1, x0:x1], self.map_y[y0:y1, x0:x1], out)

    @property
    def nbytes(self) -> int:
        return self.map_x.nbytes + self.map_y.nbytes


BANK_AZIMUTHS = 16
BANK_ALTITUDES_DEG = (-25.0, 0.0, 20.0)


class ViewBank:
    """Precomputed views: 16 azimuths x 3 altitudes (the paper's choice), built once."""

    def __init__(
        self,
        camera: Camera,
        azimuths: int = BANK_AZIMUTHS,
        altitudes_deg: tuple[float, ...] = BANK_ALTITUDES_DEG,
        width: int = 300,
        height: int = 200,
        f: float = 175.0,
    ) -> None:
        self.camera = camera
        self.luts: list[ViewLUT] = []
        for alt in altitudes_deg:
            for k in range(azimuths):
                az = float(wrap_angle(k * TWO_PI / azimuths))
                view = VirtualView(az, math.radians(alt), width, height, f)
                self.luts.append(ViewLUT.build(camera, view))
        self._axes = np.array([lut.view.rotation[2] for lut in self.luts])

    def nearest(self, ray: Any) -> ViewLUT:
        """The bank view whose optical axis is closest to a ray (3,)."""
        r = unit_rays(as_rays(ray).reshape(3))
        return self.luts[int(np.argmax(self._axes @ r))]

    @property
    def nbytes(self) -> int:
        return sum(lut.nbytes for lut in self.luts)

    def __len__(self) -> int:
        return len(self.luts)


# --------------------------------------------------------------------------- panorama
class Panorama:
    """Equirectangular unwrap of the camera image, 360 deg of azimuth, by lookup table.

    Column 0 is azimuth +180 deg (behind, on the left) and azimuth decreases to the right,
    so forward is in the middle and left is left; row 0 is the top elevation.
    """

    def __init__(
        self,
        camera: Camera,
        width: int = 1024,
        min_elevation_rad: float | None = None,
        max_elevation_rad: float | None = None,
    ) -> None:
        self.camera = camera
        self.min_el = (
            min_elevation_rad
            if min_elevation_rad is not None
            else getattr(camera, "min_elevation_rad", -math.pi / 4)
        )
        self.max_el = (
            max_elevation_rad
            if max_elevation_rad is not None
            else getattr(camera, "max_elevation_rad", math.pi / 4)
        )
        self.width = int(width)
        self.px_per_rad = self.width / TWO_PI
        self.height = max(2, int(round((self.max_el - self.min_el) * self.px_per_rad)))
        v, u = np.mgrid[0 : self.height, 0 : self.width].astype(np.float64)
        az, el = self.pixel_to_direction(np.stack([u, v], axis=-1))
        self.map_x, self.map_y = lookup_maps(camera, direction_to_ray(az, el))

    def pixel_to_direction(self, pixels: Any) -> tuple[np.ndarray, np.ndarray]:
        p = as_pixels(pixels)
        az = wrap_angle(math.pi - (p[..., 0] + 0.5) / self.px_per_rad)
        el = self.max_el - (p[..., 1] + 0.5) * (self.max_el - self.min_el) / self.height
        return az, el

    def direction_to_pixel(self, azimuth_rad: Any, elevation_rad: Any) -> np.ndarray:
        az = wrap_angle(azimuth_rad)
        u = (math.pi - az) * self.px_per_rad - 0.5
        v = (self.max_el - np.asarray(elevation_rad, dtype=np.float64)) * self.height / (
            self.max_el - self.min_el
        ) - 0.5
        return np.stack(np.broadcast_arrays(u, v), axis=-1)

    def render(self, image: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        return apply_maps(image, self.map_x, self.map_y, out)
