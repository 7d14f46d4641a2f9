"""Camera models: every model maps pixels to unit rays and back, in the vehicle frame of
shared/specs/omni-sequence.md (tracking/frames.py). Everything downstream (views, bank,
panorama, tracker, ground clicks) uses rays, never a model's pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from tracking.cameras.mounted import FORWARD_FRAME, MIRROR_FRAME, MountedCamera
from tracking.cameras.optical import OPTICAL_MODELS
from tracking.errors import CameraModelError
from tracking.frames import as_pixels, as_rays, ray_to_direction, unit_rays


class _OpticalFace:
    """pixel_to_ray / ray_to_pixel in the optical frame (x right, y down, z along the
    axis) of a model written in the vehicle frame, and its valid mask."""

    OPTICAL_FROM_VEHICLE: np.ndarray

    def pixel_to_ray(self, uv: Any) -> np.ndarray:
        """Unit optical-frame rays (..., 3) of pixels (..., 2)."""
        return self.lift(uv) @ self.OPTICAL_FROM_VEHICLE.T

    def ray_to_pixel(self, rays: Any) -> np.ndarray:
        """Pixels (..., 2) of optical-frame rays (..., 3); NaN for rays not imaged."""
        r = as_rays(rays) @ self.OPTICAL_FROM_VEHICLE
        uv = self.project(r)
        uv[~self._in_domain(r)] = np.nan
        return uv

    def valid_mask(self) -> np.ndarray:
        """(H, W) True where a pixel is imaged."""
        v, u = np.mgrid[0 : self.height, 0 : self.width].astype(np.float64)
        return self.imaged(self.lift(np.stack([u, v], axis=-1)))


def _check_fields(obj, positive: tuple[str, ...], finite: tuple[str, ...] = ("cx", "cy")) -> None:
    for n in positive + finite:
        v = getattr(obj, n)
        if not math.isfinite(v) or (n in positive and v <= 0):
            kind = "finite positive number" if n in positive else "finite number"
            raise CameraModelError(f"camera {n} must be a {kind}, got {v}")


@dataclass(frozen=True)
class UnifiedCamera(_OpticalFace):
    """Unified sphere model of a central catadioptric camera (xi = 1: paraboloid).

    A unit ray (x, y, z) lands at u = cx + gamma*y/(xi - z), v = cy - gamma*x/(xi - z).
    Only rays with elevation in [min_elevation_rad, max_elevation_rad] are imaged.
    """

    OPTICAL_FROM_VEHICLE = MIRROR_FRAME

    xi: float = 1.0
    gamma: float = 160.0
    cx: float = 319.5
    cy: float = 319.5
    width: int = 640
    height: int = 640
    min_elevation_rad: float = math.radians(-55.0)
    max_elevation_rad: float = math.radians(35.0)

    def __post_init__(self) -> None:
        _check_fields(self, ("gamma", "width", "height"))
        if not (0.0 < self.xi <= 1.0):
            raise CameraModelError(f"xi must be in (0, 1], got {self.xi}")
        if not self.min_elevation_rad < self.max_elevation_rad:
            raise CameraModelError("min_elevation must be below max_elevation")

    def project(self, rays: Any) -> np.ndarray:
        """Disc pixels (..., 2) = (u, v) of rays (..., 3) in the vehicle frame."""
        r = unit_rays(as_rays(rays))
        w = self.xi - r[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.cx + self.gamma * r[..., 1] / w
            v = self.cy - self.gamma * r[..., 0] / w
        return np.stack([u, v], axis=-1)

    def lift(self, pixels: Any) -> np.ndarray:
        """Unit rays (..., 3) of disc pixels (..., 2); the root on the mirror's side."""
        p = as_pixels(pixels)
        a = -(p[..., 1] - self.cy) / self.gamma  # x / (xi - z)
        b = (p[..., 0] - self.cx) / self.gamma  # y / (xi - z)
        r2 = a * a + b * b
        xi = self.xi
        w = (xi + np.sqrt(1.0 + r2 * (1.0 - xi * xi))) / (r2 + 1.0)
        return np.stack([a * w, b * w, xi - w], axis=-1)

    def imaged(self, rays: Any) -> np.ndarray:
        """True where a ray lies within the mirror's elevation range and the frame."""
        _, el = ray_to_direction(rays)
        uv = self.project(rays)
        inside = (
            (uv[..., 0] > -0.5)
            & (uv[..., 0] < self.width - 0.5)
            & (uv[..., 1] > -0.5)
            & (uv[..., 1] < self.height - 0.5)
        )
        # rays with z >= xi land on the model's other sheet: never imaged
        sheet = unit_rays(as_rays(rays))[..., 2] < self.xi
        return (el >= self.min_elevation_rad) & (el <= self.max_elevation_rad) & inside & sheet

    def _in_domain(self, r: np.ndarray) -> np.ndarray:
        _, el = ray_to_direction(r)
        sheet = unit_rays(r)[..., 2] < self.xi
        return (el >= self.min_elevation_rad) & (el <= self.max_elevation_rad) & sheet

    def nominal_pixel_angle_rad(self) -> float:
        """Angle one pixel spans at the horizon (for texture level-of-detail)."""
        return 1.0 / self.gamma * (2.0 / (1.0 + self.xi))

    @property
    def radial_centre_px(self) -> tuple[float, float]:
        """The disc's centre (straight down), about which bloom streaks are suppressed."""
        return (self.cx, self.cy)

    @classmethod
    def from_dict(cls, d: dict) -> UnifiedCamera:
        return cls(
            xi=float(d["xi"]),
            gamma=float(d["gamma"]),
            cx=float(d["cx"]),
            cy=float(d["cy"]),
            width=int(d["width"]),
            height=int(d["height"]),
            min_elevation_rad=math.radians(float(d.get("min_elevation_deg", -90.0))),
            max_elevation_rad=math.radians(float(d.get("max_elevation_deg", 90.0))),
        )

    def to_dict(self) -> dict:
        return {
            "model": "unified",
            "xi": self.xi,
            "gamma": self.gamma,
            "cx": self.cx,
            "cy": self.cy,
            "width": self.width,
            "height": self.height,
            "min_elevation_deg": math.degrees(self.min_elevation_rad),
            "max_elevation_deg": math.degrees(self.max_elevation_rad),
        }


@dataclass(frozen=True)
class PinholeCamera(_OpticalFace):
    """Pinhole camera looking along +x of its frame; image x to the right (-y), y down (-z)."""

    OPTICAL_FROM_VEHICLE = FORWARD_FRAME
    radial_centre_px = None  # no disc

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        _check_fields(self, ("fx", "fy", "width", "height"))

    def project(self, rays: Any) -> np.ndarray:
        """Pixels (..., 2) of rays (..., 3); NaN for rays not in front of the camera."""
        r = as_rays(rays)
        depth = np.where(r[..., 0] > 0, r[..., 0], np.nan)
        u = self.cx + self.fx * (-r[..., 1]) / depth
        v = self.cy + self.fy * (-r[..., 2]) / depth
        return np.stack([u, v], axis=-1)

    def lift(self, pixels: Any) -> np.ndarray:
        p = as_pixels(pixels)
        x = np.ones(p.shape[:-1])
        y = -(p[..., 0] - self.cx) / self.fx
        z = -(p[..., 1] - self.cy) / self.fy
        return unit_rays(np.stack([x, y, z], axis=-1))

    def imaged(self, rays: Any) -> np.ndarray:
        uv = self.project(rays)
        with np.errstate(invalid="ignore"):
            return (
                (uv[..., 0] > -0.5)
                & (uv[..., 0] < self.width - 0.5)
                & (uv[..., 1] > -0.5)
                & (uv[..., 1] < self.height - 0.5)
            )

    def _in_domain(self, r: np.ndarray) -> np.ndarray:
        return r[..., 0] > 0

    def nominal_pixel_angle_rad(self) -> float:
        return 1.0 / self.fx

    @classmethod
    def from_dict(cls, d: dict) -> PinholeCamera:
        return cls(
            fx=float(d["fx"]),
            fy=float(d["fy"]),
            cx=float(d["cx"]),
            cy=float(d["cy"]),
            width=int(d["width"]),
            height=int(d["height"]),
        )

    def to_dict(self) -> dict:
        return {
            "model": "pinhole",
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "width": self.width,
            "height": self.height,
        }


Camera = UnifiedCamera | PinholeCamera | MountedCamera


def camera_from_dict(d: dict) -> Camera:
    """Camera model from a camera.json dictionary (the sequence format's unified, pinhole,
    mei and equirectangular, and the other models of docs/cameras.md); CameraModelError on
    anything malformed or unknown, naming what is supported."""
    if not isinstance(d, dict):
        raise CameraModelError("camera.json must hold an object")
    model = d.get("model")
    try:
        if model == "unified":
            return UnifiedCamera.from_dict(d)
        if model == "pinhole":
            return PinholeCamera.from_dict(d)
        if model in OPTICAL_MODELS:
            return MountedCamera.from_dict(d)
    except (KeyError, TypeError, ValueError) as exc:
        raise CameraModelError(f"camera.json: missing or bad field {exc}") from exc
    raise CameraModelError(
        f"camera.json: unknown model {model!r} (supported: {', '.join(CAMERA_JSON_MODELS)})"
    )


CAMERA_JSON_MODELS = ("unified", "pinhole", *OPTICAL_MODELS)


def pixel_ray_grid(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Rays (H, W, 3) float32 of every pixel centre, and the imaged mask (H, W)."""
    v, u = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
    rays = camera.lift(np.stack([u, v], axis=-1))
    mask = camera.imaged(rays)
    return rays.astype(np.float32), mask
