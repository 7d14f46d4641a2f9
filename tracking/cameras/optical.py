"""Camera models in the camera's optical frame (OpenCV's: x right, y down, z along the
optical axis), each reduced to two functions:

    pixel_to_ray(uv)   (N, 2) pixels -> (N, 3) unit rays, NaN where a pixel lifts to none
    ray_to_pixel(rays) (N, 3) rays   -> (N, 2) pixels, NaN where a ray is not imaged

plus `width`, `height` and `valid_mask()` (the pixels that lift to rays the model images:
its domain, and the mirror rim or the fisheye circle when the model bounds one).
Pixel centres at integers; u along columns, v along rows. The formulas and their domains,
and the files that hold each model, are in docs/cameras.md ("Models").

- MeiCamera: the unified model with radial-tangential distortion (cv2.omnidir, Kalibr
  omni-radtan; xi = 1 and no distortion is the paraboloid of the sequence format)
- DoubleSphereCamera (Usenko et al. 2018; Kalibr ds)
- EucmCamera, the extended unified model (Khomutenko et al. 2016; Kalibr eucm)
- KannalaBrandtCamera, equidistant fisheye (cv2.fisheye, Kalibr pinhole-equi), also
  beyond 90 degrees off the axis
- PinholeRadtanCamera (OpenCV's k1 k2 p1 p2 k3, Kalibr pinhole-radtan)
- OcamCamera, Scaramuzza's polynomial model (OCamCalib's calib_results.txt)

Distortion without a closed-form inverse is inverted by Newton's method from the
distorted point, and every lifted ray is checked by projecting it again: a pixel beyond
where the distortion stops being one-to-one lifts to NaN, not to a wrong ray.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from functools import cached_property

import numpy as np

from tracking.errors import CameraModelError

NEWTON_STEPS = 30


def _rays(rays) -> np.ndarray:
    r = np.asarray(rays, dtype=np.float64)
    if r.shape[-1:] != (3,):
        raise ValueError(f"rays must have shape (..., 3), got {r.shape}")
    return r


def _pixels(uv) -> np.ndarray:
    p = np.asarray(uv, dtype=np.float64)
    if p.shape[-1:] != (2,):
        raise ValueError(f"pixels must have shape (..., 2), got {p.shape}")
    return p


def _unit(r: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", divide="ignore"):
        return r / np.linalg.norm(r, axis=-1, keepdims=True)


def _positive(name: str, v: float) -> float:
    if not (math.isfinite(v) and v > 0):
        raise CameraModelError(f"camera {name} must be a finite positive number, got {v}")
    return float(v)


def _finite(name: str, v: float) -> float:
    if not math.isfinite(v):
        raise CameraModelError(f"camera {name} must be finite, got {v}")
    return float(v)


def _check_projection(cam) -> None:
    """The parameters every model here shares: focal lengths, centre, frame size."""
    _positive("fx", cam.fx), _positive("fy", cam.fy)
    _finite("cx", cam.cx), _finite("cy", cam.cy)
    _size(cam.width, cam.height)


def _size(width, height) -> tuple[int, int]:
    w, h = int(width), int(height)
    if w < 2 or h < 2 or w > 20000 or h > 20000:
        raise CameraModelError(f"camera size {w}x{h} is not an image size")
    return w, h


# ------------------------------------------------------------------ radial-tangential
def radtan(x, y, k1, k2, p1, p2, k3=0.0):
    """Distort normalised points (OpenCV's radial-tangential model)."""
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd


def undistort_radtan(xd, yd, k1, k2, p1, p2, k3=0.0):
    """Normalised points whose distortion is (xd, yd), by Newton's method (the analytic
    2 x 2 Jacobian), started at the distorted point; NaN where it does not converge."""
    if k1 == k2 == p1 == p2 == k3 == 0.0:
        return np.array(xd, dtype=np.float64), np.array(yd, dtype=np.float64)
    x, y = np.array(xd, dtype=np.float64), np.array(yd, dtype=np.float64)
    with np.errstate(all="ignore"):
        for _ in range(NEWTON_STEPS):
            r2 = x * x + y * y
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            dr = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
            ex = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x) - xd
            ey = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y - yd
            a = radial + 2.0 * x * x * dr + 2.0 * p1 * y + 6.0 * p2 * x
            b = 2.0 * x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y
            c = b
            d = radial + 2.0 * y * y * dr + 6.0 * p1 * y + 2.0 * p2 * x
            det = a * d - b * c
            sx, sy = (d * ex - b * ey) / det, (a * ey - c * ex) / det
            x, y = x - sx, y - sy
            if not np.nanmax(np.abs(sx) + np.abs(sy), initial=0.0) > 1e-15:
                break  # all converged (NaN where a point diverged: the check below)
        fx, fy = radtan(x, y, k1, k2, p1, p2, k3)
        # the round trip, and a Jacobian that still folds nothing: else no inverse here
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dr = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
        det = (radial + 2.0 * x * x * dr + 2.0 * p1 * y + 6.0 * p2 * x) * (
            radial + 2.0 * y * y * dr + 6.0 * p1 * y + 2.0 * p2 * x
        ) - (2.0 * x * y * dr + 2.0 * p1 * x + 2.0 * p2 * y) ** 2
        bad = ~((np.abs(fx - xd) < 1e-9) & (np.abs(fy - yd) < 1e-9) & (det > 0))
    return np.where(bad, np.nan, x), np.where(bad, np.nan, y)


def radtan_max_r2(k1: float, k2: float, k3: float = 0.0) -> float:
    """The squared radius on the normalised plane out to which the radial distortion
    r (1 + k1 r^2 + k2 r^4 + k3 r^6) still grows (beyond it, it folds): inf if always."""
    r2 = np.linspace(0.0, 400.0, 400_001)
    grows = 1.0 + r2 * (3 * k1 + r2 * (5 * k2 + r2 * 7 * k3)) > 0
    bad = np.nonzero(~grows)[0]
    return float(r2[bad[0] - 1]) if len(bad) else math.inf


class OpticalCamera:
    """What every optical-frame model shares: the grids and the valid mask built on the
    two functions each defines (`_project`, `_lift`, `_ray_ok`)."""

    width: int
    height: int
    round_trip_px = 1e-3  # how well a lifted ray must project back (OCamCalib: a fit)

    def ray_to_pixel(self, rays) -> np.ndarray:
        """Pixels (..., 2) of rays (..., 3), optical frame; NaN for rays not imaged."""
        r = _rays(rays)
        with np.errstate(all="ignore"):
            uv = self._project(r)
            ok = self._ray_ok(r) & np.isfinite(uv).all(axis=-1)
        uv[~ok] = np.nan
        return uv

    def pixel_to_ray(self, uv) -> np.ndarray:
        """Unit rays (..., 3), optical frame, of pixels (..., 2); NaN where none."""
        p = _pixels(uv)
        with np.errstate(all="ignore"):
            r = _unit(self._lift(p))
        return r

    def ray_valid(self, rays) -> np.ndarray:
        r = _rays(rays)
        with np.errstate(all="ignore"):
            return self._ray_ok(r) & np.isfinite(self._project(r)).all(axis=-1)

    def valid_mask(self) -> np.ndarray:
        """(H, W) True where a pixel lifts to a ray that projects back onto it."""
        v, u = np.mgrid[0 : self.height, 0 : self.width].astype(np.float64)
        uv = np.stack([u, v], axis=-1)
        rays = self.pixel_to_ray(uv)
        back = self.ray_to_pixel(np.nan_to_num(rays))
        with np.errstate(invalid="ignore"):
            err = np.abs(back - uv).max(axis=-1)
        return np.isfinite(rays).all(axis=-1) & (err < self.round_trip_px)

    def nominal_pixel_angle_rad(self) -> float:
        """About the angle one pixel spans near the image centre."""
        c = np.array([[(self.width - 1) / 2, (self.height - 1) / 2]])
        a = self.pixel_to_ray(c)
        b = self.pixel_to_ray(c + [[1.0, 0.0]])
        ang = float(np.arccos(np.clip((a * b).sum(), -1, 1)))
        return ang if math.isfinite(ang) and ang > 0 else 1.0 / max(self.width, self.height)

    def _ray_ok(self, r: np.ndarray) -> np.ndarray:
        return np.ones(r.shape[:-1], bool)

    MODEL = ""  # the model's name in camera.json
    wraps_u = False  # the frame's left and right edges meet (a 360-degree camera)

    def to_dict(self) -> dict:
        """The model's parameters under their standard names (docs/cameras.md, "Models")."""
        d: dict = {"model": self.MODEL}
        for f in fields(self):
            v = getattr(self, f.name)
            d[f.name] = list(v) if isinstance(v, tuple) else v
        return d

    @classmethod
    def from_dict(cls, d: dict):
        """The model from its parameters; CameraModelError naming a missing or bad one."""
        kw = {}
        for f in fields(cls):
            if f.name not in d:
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                    raise CameraModelError(f"camera model {cls.MODEL!r} needs {f.name!r}")
                continue
            v = d[f.name]
            try:
                if f.name in ("width", "height"):
                    kw[f.name] = int(v)
                elif isinstance(v, (list, tuple)):
                    kw[f.name] = tuple(float(x) for x in v)
                else:
                    kw[f.name] = float(v)
            except (TypeError, ValueError) as exc:
                raise CameraModelError(f"camera {f.name!r} = {v!r} is not a number") from exc
        return cls(**kw)


# ----------------------------------------------------------------------- the models
@dataclass(frozen=True, eq=False)
class MeiCamera(OpticalCamera):
    """Unified model + radial-tangential distortion, as cv2.omnidir: the unit ray is
    shifted by xi along the axis, projected, distorted; u = fx xd + s yd + cx."""

    MODEL = "mei"

    xi: float
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    skew: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.xi) and self.xi >= 0):
            raise CameraModelError(f"camera xi must be a finite number >= 0, got {self.xi}")
        for n in ("fx", "fy"):
            _positive(n, getattr(self, n))
        for n in ("cx", "cy", "k1", "k2", "p1", "p2", "skew"):
            _finite(n, getattr(self, n))
        _size(self.width, self.height)

    @cached_property
    def _w(self) -> float:  # the domain: z > -w |ray|
        return self.xi if self.xi <= 1 else 1.0 / self.xi

    @cached_property
    def _max_r2(self) -> float:
        return radtan_max_r2(self.k1, self.k2)

    def _ray_ok(self, r):
        n = np.linalg.norm(r, axis=-1)
        den = r[..., 2] + self.xi * n
        with np.errstate(all="ignore"):
            r2 = (r[..., 0] ** 2 + r[..., 1] ** 2) / (den * den)
        return (r[..., 2] > -self._w * n) & (r2 < self._max_r2)

    def _project(self, r):
        s = _unit(r)
        den = s[..., 2] + self.xi
        mx, my = s[..., 0] / den, s[..., 1] / den
        xd, yd = radtan(mx, my, self.k1, self.k2, self.p1, self.p2)
        return np.stack([self.fx * xd + self.skew * yd + self.cx, self.fy * yd + self.cy], -1)

    def _lift(self, p):
        yd = (p[..., 1] - self.cy) / self.fy
        xd = (p[..., 0] - self.cx - self.skew * yd) / self.fx
        mx, my = undistort_radtan(xd, yd, self.k1, self.k2, self.p1, self.p2)
        r2 = mx * mx + my * my
        r2 = np.where(r2 < self._max_r2, r2, np.nan)
        root = 1.0 + (1.0 - self.xi * self.xi) * r2
        eta = (self.xi + np.sqrt(root)) / (1.0 + r2)  # NaN where root < 0 (xi > 1)
        return np.stack([eta * mx, eta * my, eta - self.xi], -1)


@dataclass(frozen=True, eq=False)
class DoubleSphereCamera(OpticalCamera):
    """Double sphere (Usenko, Demmel & Cremers 2018): closed form both ways."""

    MODEL = "ds"

    xi: float
    alpha: float
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        if not (-1 <= self.xi <= 1 and 0 <= self.alpha <= 1):
            raise CameraModelError(
                "double sphere needs xi in [-1, 1] and alpha in [0, 1],"
                f" got {self.xi}, {self.alpha}"
            )
        _check_projection(self)

    def _ray_ok(self, r):
        a, xi = self.alpha, self.xi
        w1 = a / (1 - a) if a <= 0.5 else (1 - a) / a
        w2 = (w1 + xi) / math.sqrt(2 * w1 * xi + xi * xi + 1)
        return r[..., 2] > -w2 * np.linalg.norm(r, axis=-1)

    def _project(self, r):
        x, y, z = r[..., 0], r[..., 1], r[..., 2]
        d1 = np.sqrt(x * x + y * y + z * z)
        k = self.xi * d1 + z
        d2 = np.sqrt(x * x + y * y + k * k)
        den = self.alpha * d2 + (1 - self.alpha) * k
        return np.stack([self.fx * x / den + self.cx, self.fy * y / den + self.cy], -1)

    def _lift(self, p):
        a, xi = self.alpha, self.xi
        mx, my = (p[..., 0] - self.cx) / self.fx, (p[..., 1] - self.cy) / self.fy
        r2 = mx * mx + my * my
        mz = (1 - a * a * r2) / (a * np.sqrt(1 - (2 * a - 1) * r2) + 1 - a)
        s = (mz * xi + np.sqrt(mz * mz + (1 - xi * xi) * r2)) / (mz * mz + r2)
        return np.stack([s * mx, s * my, s * mz - xi], -1)


@dataclass(frozen=True, eq=False)
class EucmCamera(OpticalCamera):
    """Extended unified model (Khomutenko, Garcia & Martinet 2016): closed form."""

    MODEL = "eucm"

    alpha: float
    beta: float
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        if not (0 <= self.alpha <= 1 and self.beta > 0 and math.isfinite(self.beta)):
            raise CameraModelError(
                f"EUCM needs alpha in [0, 1] and beta > 0, got {self.alpha}, {self.beta}"
            )
        _check_projection(self)

    def _rho(self, r):
        return np.sqrt(self.beta * (r[..., 0] ** 2 + r[..., 1] ** 2) + r[..., 2] ** 2)

    def _ray_ok(self, r):
        a = self.alpha
        w = a / (1 - a) if a <= 0.5 else (1 - a) / a
        return r[..., 2] > -w * self._rho(r)

    def _project(self, r):
        den = self.alpha * self._rho(r) + (1 - self.alpha) * r[..., 2]
        return np.stack(
            [self.fx * r[..., 0] / den + self.cx, self.fy * r[..., 1] / den + self.cy], -1
        )

    def _lift(self, p):
        a, b = self.alpha, self.beta
        mx, my = (p[..., 0] - self.cx) / self.fx, (p[..., 1] - self.cy) / self.fy
        r2 = mx * mx + my * my
        mz = (1 - b * a * a * r2) / (a * np.sqrt(1 - (2 * a - 1) * b * r2) + 1 - a)
        return np.stack([mx, my, mz], -1)


@dataclass(frozen=True, eq=False)
class KannalaBrandtCamera(OpticalCamera):
    """Equidistant fisheye (Kannala & Brandt; cv2.fisheye, Kalibr pinhole-equi):
    theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8), theta the
    angle off the axis (atan2: rays beyond 90 degrees too, unlike cv2.fisheye)."""

    MODEL = "kb"

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    k1: float = 0.0
    k2: float = 0.0
    k3: float = 0.0
    k4: float = 0.0
    skew: float = 0.0  # cv2.fisheye's alpha: u = fx (xd + skew yd) + cx

    def __post_init__(self) -> None:
        _check_projection(self)
        for n in ("k1", "k2", "k3", "k4", "skew"):
            _finite(n, getattr(self, n))

    def _poly(self, t):
        t2 = t * t
        return t * (1 + t2 * (self.k1 + t2 * (self.k2 + t2 * (self.k3 + t2 * self.k4))))

    def _dpoly(self, t):
        t2 = t * t
        return 1 + t2 * (3 * self.k1 + t2 * (5 * self.k2 + t2 * (7 * self.k3 + t2 * 9 * self.k4)))

    @cached_property
    def max_theta(self) -> float:
        """The largest angle off the axis before theta_d stops growing (<= pi)."""
        t = np.linspace(0, math.pi, 3601)
        bad = np.nonzero(self._dpoly(t) <= 0)[0]
        return float(t[bad[0] - 1]) if len(bad) else math.pi

    def _ray_ok(self, r):
        theta = np.arctan2(np.hypot(r[..., 0], r[..., 1]), r[..., 2])
        return theta < self.max_theta

    def _project(self, r):
        rr = np.hypot(r[..., 0], r[..., 1])
        theta = np.arctan2(rr, r[..., 2])
        td = self._poly(theta)
        scale = np.where(rr > 0, td / np.where(rr > 0, rr, 1.0), 0.0)
        xd, yd = r[..., 0] * scale, r[..., 1] * scale
        return np.stack([self.fx * (xd + self.skew * yd) + self.cx, self.fy * yd + self.cy], -1)

    def _lift(self, p):
        yd = (p[..., 1] - self.cy) / self.fy
        xd = (p[..., 0] - self.cx) / self.fx - self.skew * yd
        td = np.hypot(xd, yd)
        theta = td.copy()
        for _ in range(NEWTON_STEPS):
            step = (self._poly(theta) - td) / self._dpoly(theta)
            theta = theta - step
            if not np.nanmax(np.abs(step), initial=0.0) > 1e-15:
                break
        ok = (np.abs(self._poly(theta) - td) < 1e-9) & (theta >= 0) & (theta < self.max_theta)
        s = np.where(td > 0, np.sin(theta) / np.where(td > 0, td, 1.0), 0.0)
        out = np.stack([xd * s, yd * s, np.cos(theta)], -1)
        out[~ok] = np.nan
        return out


@dataclass(frozen=True, eq=False)
class PinholeRadtanCamera(OpticalCamera):
    """Pinhole + OpenCV's radial-tangential distortion (k1 k2 p1 p2 k3)."""

    MODEL = "pinhole-radtan"

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0

    def __post_init__(self) -> None:
        _check_projection(self)
        for n in ("k1", "k2", "p1", "p2", "k3"):
            _finite(n, getattr(self, n))

    @cached_property
    def _max_r2(self) -> float:
        return radtan_max_r2(self.k1, self.k2, self.k3)

    def _ray_ok(self, r):
        front = r[..., 2] > 1e-9 * np.linalg.norm(r, axis=-1)
        with np.errstate(all="ignore"):
            r2 = (r[..., 0] ** 2 + r[..., 1] ** 2) / r[..., 2] ** 2
        return front & (r2 < self._max_r2)

    def _project(self, r):
        x, y = r[..., 0] / r[..., 2], r[..., 1] / r[..., 2]
        xd, yd = radtan(x, y, self.k1, self.k2, self.p1, self.p2, self.k3)
        return np.stack([self.fx * xd + self.cx, self.fy * yd + self.cy], -1)

    def _lift(self, p):
        xd, yd = (p[..., 0] - self.cx) / self.fx, (p[..., 1] - self.cy) / self.fy
        x, y = undistort_radtan(xd, yd, self.k1, self.k2, self.p1, self.p2, self.k3)
        one = np.where(x * x + y * y < self._max_r2, 1.0, np.nan)
        return np.stack([x, y, one], -1)


@dataclass(frozen=True, eq=False)
class OcamCamera(OpticalCamera):
    """Scaramuzza's omnidirectional model (OCamCalib): a pixel's distance rho from the
    centre (after the affine c d e) lifts to (x', y', ss(rho)) in OCamCalib's own frame
    (x down the rows, y along the columns, the camera looking along -z); the inverse
    polynomial (invpol, in theta = atan(z / n)) maps rays back. Here in the optical
    frame: X = y', Y = x', Z = -z'."""

    MODEL = "ocam"

    round_trip_px = 0.05  # invpol is a fit of the inverse (OCamCalib: to 0.01 px)

    ss: tuple[float, ...] = field()  # cam2world, ascending powers of rho
    invpol: tuple[float, ...] = field()  # world2cam, ascending powers of theta
    xc: float = 0.0  # the centre's row
    yc: float = 0.0  # the centre's column
    c: float = 1.0
    d: float = 0.0
    e: float = 0.0
    width: int = 0
    height: int = 0

    def __post_init__(self) -> None:
        if len(self.ss) < 2 or not all(math.isfinite(v) for v in self.ss):
            raise CameraModelError("OCamCalib: the polynomial ss needs >= 2 finite coefficients")
        if len(self.invpol) < 2 or not all(math.isfinite(v) for v in self.invpol):
            raise CameraModelError("OCamCalib: invpol needs >= 2 finite coefficients")
        if not self.ss[0] < 0:
            raise CameraModelError("OCamCalib: ss[0] must be negative (the camera looks along -z)")
        for n in ("xc", "yc", "c", "d", "e"):
            _finite(n, getattr(self, n))
        if abs(self.c - self.d * self.e) < 1e-12:
            raise CameraModelError("OCamCalib: the affine c d e is singular")
        _size(self.width, self.height)

    @cached_property
    def _theta_range(self) -> tuple[float, float]:
        """Where invpol was fitted (OCamCalib: theta from -pi/2 to where ss(rho) = rho
        tan(theta) has one root inside the image): beyond it, world2cam extrapolates."""
        rmax = math.hypot(self.width / 2, self.height / 2)
        rho = np.linspace(0, rmax, 4000)
        z = np.polyval(self.ss[::-1], rho)
        theta = np.arctan2(z, rho)  # elevation above the sensor plane (-pi/2 on the axis)
        grows = np.diff(theta) > 0
        last = int(np.argmin(grows)) if not grows.all() else len(grows)
        return -math.pi / 2, float(theta[last])

    def _ray_ok(self, r):
        n = np.hypot(r[..., 0], r[..., 1])
        theta = np.arctan2(-r[..., 2], n)  # OCamCalib's z is -Z
        lo, hi = self._theta_range
        return (theta >= lo - 1e-9) & (theta <= hi)

    def _project(self, r):
        xo, yo, zo = r[..., 1], r[..., 0], -r[..., 2]  # into OCamCalib's frame
        n = np.hypot(xo, yo)
        rho = self._radius(zo, n)
        s = np.where(n > 0, rho / np.where(n > 0, n, 1.0), 0.0)
        xs, ys = xo * s, yo * s
        row = self.c * xs + self.d * ys + self.xc
        col = self.e * xs + ys + self.yc
        return np.stack([col, row], -1)

    def _radius(self, zo: np.ndarray, n: np.ndarray) -> np.ndarray:
        """The distance from the centre (px, before the affine) of a ray (n, zo) in
        OCamCalib's frame: world2cam, the inverse polynomial in theta."""
        return np.polyval(self.invpol[::-1], np.arctan2(zo, n))

    def _lift(self, p):
        row, col = p[..., 1] - self.xc, p[..., 0] - self.yc
        det = self.c - self.d * self.e
        x = (row - self.d * col) / det
        y = (-self.e * row + self.c * col) / det
        rho = np.hypot(x, y)
        z = np.polyval(self.ss[::-1], rho)
        return np.stack([y, x, -z], -1)  # back to the optical frame


@dataclass(frozen=True, eq=False)
class EquirectangularCamera(OpticalCamera):
    """A 360-degree camera's stitched 2:1 frame (the sequence format's `equirectangular`):
    azimuth 180 - 360 (u + 0.5) / width degrees, elevation 90 - 180 (v + 0.5) / height,
    about the camera's forward frame (optical = (-y, -z, x) of its forward-left-up axes)."""

    MODEL = "equirectangular"
    wraps_u = True

    width: int
    height: int

    def __post_init__(self) -> None:
        _size(self.width, self.height)

    def _project(self, r):
        fwd, left, up = r[..., 2], -r[..., 0], -r[..., 1]
        az = np.arctan2(left, fwd)
        el = np.arctan2(up, np.hypot(fwd, left))
        u = (math.pi - az) * self.width / (2 * math.pi) - 0.5
        v = (math.pi / 2 - el) * self.height / math.pi - 0.5
        return np.stack([u, v], -1)

    def _lift(self, p):
        az = math.pi - 2 * math.pi * (p[..., 0] + 0.5) / self.width
        el = math.pi / 2 - math.pi * (p[..., 1] + 0.5) / self.height
        c = np.cos(el)
        return np.stack([-c * np.sin(az), -np.sin(el), c * np.cos(az)], -1)

    def valid_mask(self) -> np.ndarray:
        return np.ones((self.height, self.width), bool)

    def nominal_pixel_angle_rad(self) -> float:
        return 2 * math.pi / self.width


OPTICAL_MODELS = {
    c.MODEL: c
    for c in (
        MeiCamera,
        DoubleSphereCamera,
        EucmCamera,
        KannalaBrandtCamera,
        PinholeRadtanCamera,
        OcamCamera,
        EquirectangularCamera,
    )
}
