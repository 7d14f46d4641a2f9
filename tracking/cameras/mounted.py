"""A camera model on the vehicle: an optical model (tracking/cameras/optical.py) and its
mount, giving the vehicle-frame interface everything downstream uses (`project`, `lift`,
`imaged`, the elevation range, `to_dict`).

The mount: vehicle <- optical = R_mount . B, with B the camera's frame at mount zero and
R_mount = Rz(yaw) Ry(pitch) Rx(roll) (tracking/frames.py). B is one of two:

- "mirror": the omni-sequence spec's catadioptric camera, optical = (y, -x, -z) of the
  vehicle ray (the axis points down, the image shows the world reflected: forward up in
  the disc, left on the right). A determinant of -1: no rotation turns one into the
  other, which is why it is a choice of frame and not a mount angle.
- "forward": a camera looking forward, optical = (-y, -z, x) (x right, y down).

A model's valid pixels are its domain, the frame, the elevation range and, when given,
a mask of the area the camera really images (a mirror's rim, a fisheye's circle).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from tracking.cameras.optical import OpticalCamera
from tracking.errors import CameraModelError
from tracking.frames import as_pixels, as_rays, ray_to_direction, rotation_from_rpy

MIRROR_FRAME = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # optical <- vehicle
FORWARD_FRAME = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
FRAMES = {"mirror": MIRROR_FRAME, "forward": FORWARD_FRAME}


@dataclass(frozen=True, eq=False)
class MountedCamera:
    """An optical model mounted on the vehicle. Vehicle-frame rays in and out."""

    optical: OpticalCamera
    frame: str = "mirror"  # FRAMES: the camera's frame at mount zero
    mount_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    elevation_limits_deg: tuple[float, float] | None = None  # None: from the valid area
    # (u, v, inner, outer) px: the ring the camera really images (a mirror's rim and the
    # camera's own reflection, a fisheye's circle); None: the whole frame
    valid_circle_px: tuple[float, float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.frame not in FRAMES:
            raise CameraModelError(f"camera frame {self.frame!r}: expected one of {sorted(FRAMES)}")
        if len(self.mount_rpy_deg) != 3 or not all(map(math.isfinite, self.mount_rpy_deg)):
            raise CameraModelError(
                f"camera mount must be 3 finite angles, got {self.mount_rpy_deg}"
            )
        if self.elevation_limits_deg is not None:
            lo, hi = self.elevation_limits_deg
            if not (-90.0 <= lo < hi <= 90.0):
                raise CameraModelError(f"camera elevation limits {lo}, {hi} are not a range")
        if self.valid_circle_px is not None:
            c = self.valid_circle_px
            if len(c) != 4 or not all(map(math.isfinite, c)) or not 0 <= c[2] < c[3]:
                raise CameraModelError(f"camera valid circle (u, v, inner, outer) is {c}")

    # ------------------------------------------------------------------ the frames
    @cached_property
    def vehicle_from_optical(self) -> np.ndarray:
        """3 x 3: a ray in the optical frame -> the vehicle frame (r_v = M r_o)."""
        r, p, y = (math.radians(a) for a in self.mount_rpy_deg)
        return rotation_from_rpy(r, p, y) @ FRAMES[self.frame].T

    @property
    def wraps_u(self) -> bool:
        return self.optical.wraps_u

    @property
    def width(self) -> int:
        return self.optical.width

    @property
    def height(self) -> int:
        return self.optical.height

    def pixel_to_ray(self, uv: Any) -> np.ndarray:
        """Unit rays (..., 3) in the camera's optical frame of pixels (..., 2); NaN where none."""
        return self.optical.pixel_to_ray(uv)

    def ray_to_pixel(self, rays: Any) -> np.ndarray:
        """Pixels (..., 2) of optical-frame rays (..., 3); NaN for rays the model does not image."""
        return self.optical.ray_to_pixel(rays)

    # --------------------------------------------------------- the vehicle frame
    def project(self, rays: Any) -> np.ndarray:
        """Pixels (..., 2) of vehicle-frame rays (..., 3); NaN for rays not imaged."""
        r = as_rays(rays)
        return self.optical.ray_to_pixel(r @ self.vehicle_from_optical)

    def lift(self, pixels: Any) -> np.ndarray:
        """Unit vehicle-frame rays (..., 3) of pixels (..., 2); NaN where a pixel lifts to none."""
        return self.optical.pixel_to_ray(as_pixels(pixels)) @ self.vehicle_from_optical.T

    def imaged(self, rays: Any) -> np.ndarray:
        """True where a vehicle-frame ray lands on a valid pixel of the frame."""
        r = as_rays(rays)
        uv = self.project(r)
        with np.errstate(invalid="ignore"):
            ok = (
                np.isfinite(uv).all(axis=-1)
                & ((uv[..., 0] >= -0.5) & (uv[..., 0] <= self.width - 0.5) | self.wraps_u)
                & (uv[..., 1] > -0.5)
                & (uv[..., 1] < self.height - 0.5)
            )
        _, el = ray_to_direction(np.where(ok[..., None], r, 1.0))
        ok &= (el >= self.min_elevation_rad) & (el <= self.max_elevation_rad)
        return ok & self._in_circle(uv)

    def _in_circle(self, uv: np.ndarray) -> np.ndarray:
        if self.valid_circle_px is None:
            return np.ones(uv.shape[:-1], bool)
        u0, v0, inner, outer = self.valid_circle_px
        with np.errstate(invalid="ignore"):
            rr = np.hypot(uv[..., 0] - u0, uv[..., 1] - v0)
            return (rr >= inner) & (rr <= outer)

    @cached_property
    def _grid(self) -> tuple[np.ndarray, np.ndarray]:
        """Every pixel's vehicle-frame ray (H, W, 3), and where the model and the valid
        circle image one (H, W): computed once."""
        v, u = np.mgrid[0 : self.height, 0 : self.width].astype(np.float64)
        uv = np.stack([u, v], axis=-1)
        rays = self.optical.pixel_to_ray(uv)
        with np.errstate(invalid="ignore"):
            back = self.optical.ray_to_pixel(np.nan_to_num(rays))
            err = np.abs(back - uv).max(axis=-1)
        ok = np.isfinite(rays).all(axis=-1) & (err < self.optical.round_trip_px)
        return rays @ self.vehicle_from_optical.T, ok & self._in_circle(uv)

    @property
    def _model_valid(self) -> np.ndarray:
        return self._grid[1]

    @cached_property
    def _elevation_range_rad(self) -> tuple[float, float]:
        if self.elevation_limits_deg is not None:
            return tuple(math.radians(a) for a in self.elevation_limits_deg)
        rays, ok = self._grid
        if not ok.any():
            raise CameraModelError("the camera model images no pixel of its frame")
        _, el = ray_to_direction(rays[ok])
        return float(np.min(el)), float(np.max(el))

    @property
    def min_elevation_rad(self) -> float:
        return self._elevation_range_rad[0]

    @property
    def max_elevation_rad(self) -> float:
        return self._elevation_range_rad[1]

    def valid_mask(self) -> np.ndarray:
        """(H, W) True where a pixel images a ray within the camera's elevation range."""
        v, u = np.mgrid[0 : self.height, 0 : self.width].astype(np.float64)
        _, el = ray_to_direction(np.nan_to_num(self.lift(np.stack([u, v], axis=-1))))
        return self._model_valid & (el >= self.min_elevation_rad) & (el <= self.max_elevation_rad)

    def nominal_pixel_angle_rad(self) -> float:
        """The angle one pixel spans at the horizon straight ahead (or the image centre)."""
        for ray in ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]):
            a = np.array(ray)
            if bool(self.imaged(a)):
                uv = self.project(a)
                b = self.lift(uv + [1.0, 0.0])
                c = self.lift(uv + [0.0, 1.0])
                ang = [float(np.arccos(np.clip(a @ x, -1.0, 1.0))) for x in (b, c)]
                ang = [x for x in ang if math.isfinite(x) and x > 0]
                if ang:
                    return min(ang)
        return self.optical.nominal_pixel_angle_rad()

    @property
    def radial_centre_px(self) -> tuple[float, float] | None:
        """Where the vertical axis lands when the camera looks straight up or down (the
        centre of a disc image, about which a CCD's bloom streaks are suppressed)."""
        axis = self.vehicle_from_optical[:, 2]
        if abs(axis[2]) < math.cos(math.radians(2.0)):
            return None
        u, v = self.optical.ray_to_pixel(np.array([0.0, 0.0, 1.0]))
        return (float(u), float(v)) if math.isfinite(u) and math.isfinite(v) else None

    def to_dict(self) -> dict:
        """camera.json: the model's parameters under their standard names and the mount."""
        d = self.optical.to_dict()
        d["width"], d["height"] = self.width, self.height
        if self.frame != DEFAULT_FRAME.get(d["model"], "forward") or any(self.mount_rpy_deg):
            d["mount"] = {"frame": self.frame, "rpy_deg": list(self.mount_rpy_deg)}
        if self.elevation_limits_deg is not None:
            d["min_elevation_deg"], d["max_elevation_deg"] = self.elevation_limits_deg
        if self.valid_circle_px is not None:
            d["valid_circle_px"] = list(self.valid_circle_px)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> MountedCamera:
        """From camera.json (docs/cameras.md, "Models"): the optical model's parameters,
        optional "mount" {"frame", "rpy_deg"}, elevation limits and valid circle."""
        from tracking.cameras.optical import OPTICAL_MODELS

        model = OPTICAL_MODELS[d["model"]].from_dict(d)
        mount = d.get("mount", {})
        if not isinstance(mount, dict):
            raise CameraModelError('camera "mount" must be {"frame": ..., "rpy_deg": [r, p, y]}')
        lo, hi = d.get("min_elevation_deg"), d.get("max_elevation_deg")
        if (lo is None) != (hi is None):
            limits = (float(-90.0 if lo is None else lo), float(90.0 if hi is None else hi))
        else:
            limits = None if lo is None else (float(lo), float(hi))
        circle = d.get("valid_circle_px")
        return cls(
            model,
            frame=str(mount.get("frame", DEFAULT_FRAME.get(d["model"], "forward"))),
            mount_rpy_deg=tuple(float(a) for a in mount.get("rpy_deg", (0.0, 0.0, 0.0))),
            elevation_limits_deg=limits,
            valid_circle_px=None if circle is None else tuple(float(c) for c in circle),
        )

    def remounted(self, rpy_deg: tuple[float, float, float]) -> MountedCamera:
        """The same camera at another mount (the console's --mount)."""
        return dataclasses.replace(self, mount_rpy_deg=tuple(float(a) for a in rpy_deg))


# The frame a model's files mean at mount zero: the spec's mirror for the unified family
# (cv2.omnidir, Kalibr omni, the sequence format's mei); forward for the rest.
DEFAULT_FRAME = {"mei": "mirror"}
