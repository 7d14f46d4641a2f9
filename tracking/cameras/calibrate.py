"""Camera calibration from checkerboard views: Levenberg-Marquardt (scipy's trust-region
form, exact steps, the Jacobian by differences that use the problem's sparsity) over a
model's intrinsics and every view's pose, minimising the corners' reprojection error in
pixels.

The start needs no guess: a paraboloid (Mei, xi = 1) centred in the frame, its focal
length the best of a sweep (each view's pose fitted from the lifted rays), then the full
Mei model; every other model starts from a fit to the Mei model's rays. Corners whose
residual is far beyond the rest are left out, then views whose residual is (loudly).
Corner grids are the board's up to a reflection (a board seen through a mirror): each
view takes the handedness its pose fits.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from tracking.cameras.optical import (
    DoubleSphereCamera,
    EucmCamera,
    KannalaBrandtCamera,
    MeiCamera,
    OcamCamera,
    OpticalCamera,
)
from tracking.errors import CalibrationError

MODELS = ("mei", "ds", "eucm", "kb", "ocam")
KINDS = {
    "mei": MeiCamera,
    "ds": DoubleSphereCamera,
    "eucm": EucmCamera,
    "kb": KannalaBrandtCamera,
    "ocam": OcamCamera,
}
OUTLIER_CORNER_PX = 2.0  # and 5x the median: a corner beyond both is left out
OUTLIER_VIEW_PX = 1.0  # and 3x the median view: a view beyond both is dropped


@dataclass(frozen=True)
class BoardView:
    """One image's board: corner pixels (N, 2) and their grid coordinates (N, 2) int."""

    name: str
    uv: np.ndarray
    ij: np.ndarray


@dataclass(frozen=True)
class Calibration:
    """A calibrated model and how well it fits each view."""

    model: OpticalCamera
    rms_px: float
    view_rms_px: dict[str, float]
    dropped: dict[str, str]  # view name -> why it was left out
    poses: dict[str, tuple[np.ndarray, np.ndarray]]  # view -> (rvec, t) board -> optical
    reversed_views: tuple[str, ...]  # boards seen with the other handedness
    corners_used: dict[str, np.ndarray] = field(repr=False, default_factory=dict)  # masks


# ------------------------------------------------------------------ parametrisations
def _pack(model: OpticalCamera) -> np.ndarray:
    m = model
    if isinstance(m, MeiCamera):
        return np.array([m.xi, m.fx, m.fy, m.cx, m.cy, m.k1, m.k2, m.p1, m.p2])
    if isinstance(m, DoubleSphereCamera):
        return np.array([m.xi, m.alpha, m.fx, m.fy, m.cx, m.cy])
    if isinstance(m, EucmCamera):
        return np.array([m.alpha, m.beta, m.fx, m.fy, m.cx, m.cy])
    if isinstance(m, KannalaBrandtCamera):
        return np.array([m.fx, m.fy, m.cx, m.cy, m.k1, m.k2, m.k3, m.k4])
    if isinstance(m, OcamCamera):
        return np.array([*_ocam_ss(m), m.xc, m.yc, m.c, m.d, m.e])
    raise CalibrationError(f"cannot calibrate a {type(m).__name__}")


def _ocam_ss(m: OcamCamera) -> list[float]:
    ss = list(m.ss) + [0.0] * (5 - len(m.ss))
    return [ss[0], ss[2], ss[3], ss[4]]  # ss[1] is 0 by OCamCalib's construction


def _unpack(kind: type, x: np.ndarray, w: int, h: int) -> OpticalCamera:
    if kind is MeiCamera:
        return MeiCamera(x[0], x[1], x[2], x[3], x[4], w, h, x[5], x[6], x[7], x[8])
    if kind is DoubleSphereCamera:
        return DoubleSphereCamera(*x, w, h)
    if kind is EucmCamera:
        return EucmCamera(*x, w, h)
    if kind is KannalaBrandtCamera:
        return KannalaBrandtCamera(x[0], x[1], x[2], x[3], w, h, *x[4:8])
    if kind is OcamCamera:
        return _ocam(x, w, h)
    raise CalibrationError(f"cannot calibrate a {kind.__name__}")


def _bounds(kind: type, w: int, h: int) -> tuple[np.ndarray, np.ndarray]:
    big = 10.0 * max(w, h)
    if kind is MeiCamera:
        lo = [0.0, 1, 1, -w, -h, -2, -2, -0.2, -0.2]
        hi = [6.0, big, big, 2 * w, 2 * h, 2, 2, 0.2, 0.2]
    elif kind is DoubleSphereCamera:
        lo, hi = [-1, 0, 1, 1, -w, -h], [1, 1, big, big, 2 * w, 2 * h]
    elif kind is EucmCamera:
        lo, hi = [0, 0.05, 1, 1, -w, -h], [1, 20, big, big, 2 * w, 2 * h]
    elif kind is KannalaBrandtCamera:
        lo = [1, 1, -w, -h, -2, -2, -2, -2]
        hi = [big, big, 2 * w, 2 * h, 2, 2, 2, 2]
    else:  # OCamCalib: ss0 < 0, centre, affine near identity
        lo = [-big, -big, -big, -big, -h, -w, 0.5, -0.5, -0.5]
        hi = [-1, big, big, big, 2 * h, 2 * w, 1.5, 0.5, 0.5]
    return np.array(lo, float), np.array(hi, float)


# ------------------------------------------------------------------------- OCamCalib
class _OcamExact(OcamCamera):
    """OCamCalib's model with world2cam solved exactly (its cam2world inverted by
    Newton's method): what the optimiser fits before an inverse polynomial exists."""

    def _radius(self, zo, n):
        with np.errstate(all="ignore"):
            t = zo / np.where(n > 0, n, 1e-12)  # ss(rho) = rho t
            ss = np.array(self.ss)
            # the start: the root of the polynomial's first two terms, ss0 + ss2 rho^2
            a0, a2 = ss[0], ss[2] if len(ss) > 2 else 0.0
            if abs(a2) > 1e-15:
                disc = np.sqrt(np.maximum(t * t - 4 * a2 * a0, 0.0))
                rho = (t + disc) / (2 * a2)
            else:
                rho = a0 / np.where(np.abs(t) > 1e-12, t, -1e-12)
            limit = 4.0 * max(self.width, self.height)
            rho = np.clip(np.nan_to_num(rho, nan=limit / 8), 0.0, limit)
            d_ss = np.polyder(ss[::-1])
            for _ in range(8):
                f = np.polyval(ss[::-1], rho) - rho * t
                df = np.polyval(d_ss, rho) - t
                rho = np.clip(rho - f / df, 0.0, limit)
        return rho

    def _ray_ok(self, r):
        return np.ones(r.shape[:-1], bool)


def _ocam(x, w, h, exact: bool = True) -> OcamCamera:
    R = max(w, h) / 2.0  # ss_k = x_k / R^(k-1): every term in pixels at the image's edge
    ss = (x[0], 0.0, x[1] / R, x[2] / R**2, x[3] / R**3)
    cls = _OcamExact if exact else OcamCamera
    return cls(
        ss=ss, invpol=(1.0, 1.0), xc=x[4], yc=x[5], c=x[6], d=x[7], e=x[8], width=w, height=h
    )


def _ocam_pack(model: OcamCamera) -> np.ndarray:
    ss = list(model.ss) + [0.0] * (5 - len(model.ss))
    R = max(model.width, model.height) / 2.0
    return np.array(
        [
            ss[0],
            ss[2] * R,
            ss[3] * R**2,
            ss[4] * R**3,
            model.xc,
            model.yc,
            model.c,
            model.d,
            model.e,
        ]
    )


def fit_invpol(model: OcamCamera, max_error_px: float = 0.01) -> OcamCamera:
    """The model with its inverse polynomial (world2cam, in theta) fitted to its cam2world
    over the image, the degree grown until it is within max_error_px (as OCamCalib)."""
    rmax = math.hypot(model.width, model.height) / 2
    rho = np.linspace(0.0, rmax, 2000)
    z = np.polyval(np.array(model.ss)[::-1], rho)
    theta = np.arctan2(z, rho)
    grows = np.diff(theta) > 0
    last = int(np.argmin(grows)) + 1 if not grows.all() else len(rho)
    theta, rho = theta[:last], rho[:last]
    for degree in range(3, 16):
        coef = np.polynomial.polynomial.polyfit(theta, rho, degree)
        err = np.abs(np.polynomial.polynomial.polyval(theta, coef) - rho).max()
        if err < max_error_px:
            break
    fields = {f.name: getattr(model, f.name) for f in dataclasses.fields(OcamCamera)}
    return OcamCamera(**{**fields, "invpol": tuple(float(c) for c in coef)})


# ------------------------------------------------------------------------ the poses
def _board_points(ij: np.ndarray, square_m: float, reversed_: bool) -> np.ndarray:
    i, j = ij[:, 0].astype(float), ij[:, 1].astype(float)
    if reversed_:
        j = -j
    return np.stack([i * square_m, j * square_m, np.zeros_like(i)], axis=1)


def pose_from_rays(points: np.ndarray, rays: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """A planar board's pose (rvec, t: board -> optical) from its points (N, 3) and their
    unit rays (N, 3), and the RMS angle (rad) it leaves. The rays are turned so their
    mean is the axis and met by a perspective pose solver (IPPE, both solutions)."""
    ok = np.isfinite(rays).all(axis=1)
    if ok.sum() < 6:
        return np.zeros(3), np.array([0, 0, 1.0]), math.inf
    P, r = points[ok], rays[ok]
    axis = r.mean(axis=0)
    axis /= np.linalg.norm(axis)
    # R0: the optical frame -> a frame whose z is the rays' mean
    x = np.cross([0.0, 1.0, 0.0], axis) if abs(axis[1]) < 0.9 else np.cross([1.0, 0, 0], axis)
    x /= np.linalg.norm(x)
    y = np.cross(axis, x)
    R0 = np.stack([x, y, axis])
    q = r @ R0.T
    if np.any(q[:, 2] < 0.05):
        return np.zeros(3), np.array([0, 0, 1.0]), math.inf
    m = (q[:, :2] / q[:, 2:3]).reshape(-1, 1, 2)
    try:
        n, rvecs, tvecs, _ = cv2.solvePnPGeneric(
            P.reshape(-1, 1, 3), m, np.eye(3), None, flags=cv2.SOLVEPNP_IPPE
        )
    except cv2.error:
        return np.zeros(3), np.array([0, 0, 1.0]), math.inf
    best = (np.zeros(3), np.array([0, 0, 1.0]), math.inf)
    for rv, tv in zip(rvecs[:n], tvecs[:n], strict=True):
        Rv = cv2.Rodrigues(rv)[0]
        R = R0.T @ Rv
        t = R0.T @ tv.ravel()
        Xc = P @ R.T + t
        u = Xc / np.linalg.norm(Xc, axis=1, keepdims=True)
        ang = np.arccos(np.clip((u * r).sum(axis=1), -1.0, 1.0))
        e = float(np.sqrt(np.mean(ang**2)))
        if e < best[2]:
            best = (cv2.Rodrigues(R)[0].ravel(), t, e)
    return best


# -------------------------------------------------------------------- the optimiser
class _Problem:
    def __init__(self, kind, views, square_m, reversed_, masks, w, h):
        self.kind, self.w, self.h = kind, w, h
        self.views = views
        self.pts = [
            _board_points(v.ij[m], square_m, rev)
            for v, rev, m in zip(views, reversed_, masks, strict=True)
        ]
        self.obs = [v.uv[m] for v, m in zip(views, masks, strict=True)]
        self.counts = [len(o) for o in self.obs]
        self.n_int = len(_bounds(kind, w, h)[0])

    def residuals(self, x: np.ndarray) -> np.ndarray:
        model = _unpack(self.kind, x[: self.n_int], self.w, self.h)
        poses = x[self.n_int :].reshape(-1, 6)
        Rs = Rotation.from_rotvec(poses[:, :3]).as_matrix()
        out = []
        for k, (P, obs) in enumerate(zip(self.pts, self.obs, strict=True)):
            Xc = P @ Rs[k].T + poses[k, 3:]
            with np.errstate(all="ignore"):
                uv = model._project(Xc)
            out.append((uv - obs).ravel())
        r = np.concatenate(out)
        return np.where(np.isfinite(r), r, 1e3)

    def jacobian(self, x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Forward differences in n_int + 7 evaluations, not one per parameter: a view's
        residuals depend on the intrinsics and its own pose only, so the k-th pose
        parameter of every view is stepped at once. Steps turn back at a bound."""
        r0 = self.residuals(x)
        J = np.zeros((len(r0), len(x)))
        h = np.sqrt(np.finfo(float).eps) * np.maximum(1.0, np.abs(x))
        h = np.where(x + h > hi, -h, h)
        for i in range(self.n_int):
            xs = x.copy()
            xs[i] += h[i]
            J[:, i] = (self.residuals(xs) - r0) / h[i]
        rows = np.repeat(np.arange(len(self.counts)), 2 * np.array(self.counts))
        for j in range(6):
            cols = self.n_int + 6 * np.arange(len(self.counts)) + j
            xs = x.copy()
            xs[cols] += h[cols]
            d = self.residuals(xs) - r0
            J[np.arange(len(r0)), cols[rows]] = d / h[cols][rows]
        return J

    def solve(self, x0: np.ndarray, max_nfev: int = 200, bounds=None) -> np.ndarray:
        """The least-squares solution from x0, the intrinsics within `bounds` (the
        model's own by default), the poses free."""
        lo, hi = bounds if bounds is not None else _bounds(self.kind, self.w, self.h)
        lo = np.concatenate([lo, np.full(len(x0) - self.n_int, -np.inf)])
        hi = np.concatenate([hi, np.full(len(x0) - self.n_int, np.inf)])
        with np.errstate(invalid="ignore"):
            gap = np.where(np.isfinite(hi - lo), 1e-9 * (hi - lo), 0.0)
        x0 = np.clip(x0, lo + gap, hi - gap)
        res = least_squares(
            self.residuals,
            x0,
            jac=lambda x: self.jacobian(x, lo, hi),
            tr_solver="exact",  # a few hundred columns: exact steps converge, lsmr's crawl
            bounds=(lo, hi),
            x_scale="jac",
            method="trf",
            max_nfev=max_nfev,
            xtol=1e-10,
            ftol=1e-10,
        )
        return res.x

    def per_view(self, x: np.ndarray) -> list[np.ndarray]:
        r = self.residuals(x).reshape(-1, 2)
        out, row = [], 0
        for c in self.counts:
            out.append(np.hypot(r[row : row + c, 0], r[row : row + c, 1]))
            row += c
        return out


def _initial_poses(model, views, square_m, reversed_=None):
    """Each view's pose from the model's rays, and its handedness when not given."""
    poses, revs, errs = [], [], []
    for k, v in enumerate(views):
        rays = model.pixel_to_ray(v.uv)
        options = (False, True) if reversed_ is None else (reversed_[k],)
        best = None
        for rev in options:
            rv, t, e = pose_from_rays(_board_points(v.ij, square_m, rev), rays)
            if best is None or e < best[3]:
                best = (rv, t, rev, e)
        poses.append(np.concatenate([best[0], best[1]]))
        revs.append(best[2])
        errs.append(best[3])
    return poses, revs, errs


def _start_model(views, w, h, square_m):
    """The paraboloid whose focal length best explains every view (a sweep)."""
    best = None
    half = min(w, h) / 2.0
    for f in half * np.geomspace(0.1, 2.0, 24):
        model = MeiCamera(1.0, f, f, (w - 1) / 2.0, (h - 1) / 2.0, w, h)
        _, _, errs = _initial_poses(model, views, square_m)
        e = float(np.median(errs))
        if best is None or e < best[0]:
            best = (e, model)
    return best[1]


def _fit_to_rays(kind: type, ref: OpticalCamera, w: int, h: int) -> OpticalCamera:
    """A model of another kind fitted to a reference model's rays over its valid image."""
    v, u = np.mgrid[0:h:8, 0:w:8].astype(float)
    uv = np.stack([u.ravel(), v.ravel()], 1)
    rays = ref.pixel_to_ray(uv)
    ok = np.isfinite(rays).all(axis=1)
    uv, rays = uv[ok], rays[ok]
    m = ref
    f, cx, cy = (m.fx + m.fy) / 2, m.cx, m.cy
    xi = getattr(m, "xi", 1.0)
    if kind is DoubleSphereCamera:
        x0 = np.array([min(0.99, max(-0.99, xi - 1.0)), 0.5, f, f, cx, cy])
        x0 = np.array([0.0, min(0.9, xi / (1 + xi)), f, f, cx, cy])
    elif kind is EucmCamera:
        x0 = np.array([min(0.99, xi / (1 + xi)), 1.0, f / (1 + xi), f / (1 + xi), cx, cy])
    elif kind is KannalaBrandtCamera:
        x0 = np.array([f / 2, f / 2, cx, cy, 0, 0, 0, 0])
    elif kind is OcamCamera:
        x0 = np.array([-f, 0.0, 0.0, 0.0, cy, cx, 1.0, 0.0, 0.0])
    else:
        return ref
    lo, hi = _bounds(kind, w, h)
    x0 = np.clip(x0, lo + 1e-6, hi - 1e-6)

    def res(x):
        with np.errstate(all="ignore"):
            p = _unpack(kind, x, w, h)._project(rays)
        r = (p - uv).ravel()
        return np.where(np.isfinite(r), r, 1e3)

    return _unpack(kind, least_squares(res, x0, bounds=(lo, hi), x_scale="jac").x, w, h)


def _steps(m: np.ndarray, ok: np.ndarray, ij: np.ndarray) -> np.ndarray:
    """Distances between grid neighbours (N, 2) points, both valid."""
    key = {tuple(g): k for k, g in enumerate(ij) if ok[k]}
    out = []
    for (i, j), k in key.items():
        for n in ((i + 1, j), (i, j + 1)):
            if n in key:
                out.append(np.hypot(*(m[k] - m[key[n]])))
    return np.array(out)


def board_plane(model: OpticalCamera, view: BoardView):
    """The view's corners in a perspective view about the board: its plane's coordinates
    (N, 2), which are valid (N,), the raw image's pixels per unit of that plane near the
    board, and the rotation optical -> that view. None when the board cannot be seen so."""
    rays = model.pixel_to_ray(view.uv)
    ok = np.isfinite(rays).all(axis=1)
    if ok.sum() < 4:
        return None
    axis = rays[ok].mean(axis=0)
    axis /= np.linalg.norm(axis)
    x = np.cross([0.0, 1.0, 0.0], axis) if abs(axis[1]) < 0.9 else np.cross([1.0, 0, 0], axis)
    x /= np.linalg.norm(x)
    R0 = np.stack([x, np.cross(axis, x), axis])
    q = rays @ R0.T
    if np.any(q[ok, 2] < 0.2):
        return None
    m = q[:, :2] / q[:, 2:3]
    raw, plane = _steps(view.uv, ok, view.ij), _steps(m, ok, view.ij)
    if len(raw) == 0:
        return None
    return m, ok, float(np.median(raw / plane)), R0


def straightness_px(model: OpticalCamera, view: BoardView) -> float:
    """How straight the board's rows and columns are in a perspective view rectified by
    the model: the RMS distance (raw-image pixels) of the corners from the line fitted to
    each row and column of three or more. A model that bends lines fails this whatever
    its reprojection error."""
    plane = board_plane(model, view)
    if plane is None:
        return math.nan
    m, ok, px, _ = plane
    d2 = []
    for axis in (0, 1):
        for value in np.unique(view.ij[:, axis]):
            sel = ok & (view.ij[:, axis] == value)
            if sel.sum() < 3:
                continue
            p = m[sel] * px
            c = p - p.mean(axis=0)
            normal = np.linalg.svd(c, full_matrices=False)[2][1]
            d2.extend((c @ normal) ** 2)
    return float(np.sqrt(np.mean(d2))) if d2 else math.nan


def refine_in_view(
    grey: np.ndarray,
    view: BoardView,
    model: OpticalCamera,
    upsample: float = 2.0,
    window: float = 0.3,
) -> BoardView:
    """The view's corners refined in a perspective view rectified by the model about the
    board (the board's lines straight there, its squares square), and mapped back to the
    raw image exactly (the rectified view is the raw image resampled through the model,
    so its pixels' rays are known). A corner that moves more than a third of a square is
    left where it was."""
    plane = board_plane(model, view)
    if plane is None:
        return view
    m, ok, px_per_unit, R0 = plane
    f = upsample * px_per_unit
    step = float(np.median(_steps(m, ok, view.ij)))
    lo, hi = m[ok].min(axis=0), m[ok].max(axis=0)
    pad = 1.5 * step
    lo, hi = lo - pad, hi + pad
    W, H = int((hi[0] - lo[0]) * f) + 1, int((hi[1] - lo[1]) * f) + 1
    if W * H > 4_000_000 or W < 8 or H < 8:
        return view
    gv, gu = np.mgrid[0:H, 0:W].astype(np.float64)
    grid = np.stack([gu / f + lo[0], gv / f + lo[1], np.ones_like(gu)], axis=-1)
    src = model.ray_to_pixel(grid @ R0)  # view plane -> optical -> raw
    src = np.nan_to_num(src, nan=-1e4).astype(np.float32)
    img = cv2.remap(grey, src[..., 0], src[..., 1], cv2.INTER_CUBIC, borderValue=0)
    p = ((m - lo) * f).astype(np.float32)
    square_px = step * f
    win = int(max(2, min(12, round(window * square_px))))
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-3)
    refined = cv2.cornerSubPix(img, p[ok].reshape(-1, 1, 2).copy(), (win, win), (-1, -1), crit)
    refined = refined.reshape(-1, 2).astype(np.float64)
    moved = np.hypot(*(refined - p[ok]).T)
    back = np.concatenate([refined / f + lo, np.ones((len(refined), 1))], axis=1) @ R0
    uv = view.uv.copy()
    new = model.ray_to_pixel(back)
    good = (moved < square_px / 3) & np.isfinite(new).all(axis=1)
    idx = np.nonzero(ok)[0]
    uv[idx[good]] = new[good]
    return BoardView(view.name, uv, view.ij)


def calibrate(
    views: list[BoardView],
    model: str,
    size: tuple[int, int],
    square_m: float,
    start: OpticalCamera | None = None,
    log=print,
    images: dict[str, np.ndarray] | None = None,
    refine_rounds: int = 1,
) -> Calibration:
    """Calibrate `model` (MODELS) from board views of frames of `size` (width, height).
    With the `images` (name -> grey), the corners are refined in views rectified by the
    model, `refine_rounds` times, the model fitted again after each."""
    result = _calibrate(views, model, size, square_m, start, log)
    for _ in range(refine_rounds if images else 0):
        views = [
            refine_in_view(images[v.name], v, result.model) if v.name in images else v
            for v in views
        ]
        again = _calibrate(views, model, size, square_m, None, log)
        log(
            f"calibrate: corners refined in rectified views: RMS {result.rms_px:.3f}"
            f" -> {again.rms_px:.3f} px"
        )
        if again.rms_px >= result.rms_px:
            break
        result = again
    return result


def _calibrate(views, model, size, square_m, start, log) -> Calibration:
    if model not in MODELS:
        raise CalibrationError(f"model {model!r}: expected one of {', '.join(MODELS)}")
    if not square_m > 0:
        raise CalibrationError(f"the square size must be > 0 m, got {square_m}")
    views = [v for v in views if len(v.uv) >= 8]
    if len(views) < 3:
        raise CalibrationError(f"{len(views)} views with a board: at least 3 are needed")
    w, h = size
    kind = KINDS[model]
    dropped: dict[str, str] = {}
    mei = start if isinstance(start, MeiCamera) else _start_model(views, w, h, square_m)
    poses, revs, _ = _initial_poses(mei, views, square_m)
    masks = [np.ones(len(v.uv), bool) for v in views]
    # the paraboloid, then the whole Mei model: the start of everything else
    for stage in (False, True):
        x = np.concatenate([_pack(mei)] + poses)
        prob = _Problem(MeiCamera, views, square_m, revs, masks, w, h)
        if not stage:
            lo, hi = _bounds(MeiCamera, w, h)
            for i in (5, 6, 7, 8):  # no distortion yet
                lo[i], hi[i] = -1e-9, 1e-9
            prob_bounds = (lo, hi)
            x = prob.solve(x, bounds=prob_bounds)
        else:
            x = prob.solve(x)
        mei = _unpack(MeiCamera, x[:9], w, h)
        poses = list(x[9:].reshape(-1, 6))
        # the handedness again, now the model is nearer: a view may change its mind
        _, revs2, _ = _initial_poses(mei, views, square_m)
        if revs2 != revs:
            revs = revs2
            poses, _, _ = _initial_poses(mei, views, square_m, revs)
    current = mei if kind is MeiCamera else _fit_to_rays(kind, mei, w, h)
    if kind is not MeiCamera:
        poses, _, _ = _initial_poses(current, views, square_m, revs)
    n_int = len(_bounds(kind, w, h)[0])
    pack = _ocam_pack if kind is OcamCamera else _pack
    keep = list(range(len(views)))
    for _round in range(4):
        vs = [views[k] for k in keep]
        prob = _Problem(kind, vs, square_m, [revs[k] for k in keep], [masks[k] for k in keep], w, h)
        x = prob.solve(np.concatenate([pack(current)] + [poses[k] for k in keep]))
        current = _unpack(kind, x[:n_int], w, h)
        for k, p in zip(keep, x[n_int:].reshape(-1, 6), strict=True):
            poses[k] = p
        errs = prob.per_view(x)
        allr = np.concatenate(errs)
        med = float(np.median(allr))
        changed = False
        for k, e in zip(keep, errs, strict=True):
            idx = np.nonzero(masks[k])[0]
            bad = e > max(OUTLIER_CORNER_PX, 5 * med)
            if bad.any():
                masks[k][idx[bad]] = False
                changed = True
        rms = {
            views[k].name: float(np.sqrt(np.mean(e**2))) for k, e in zip(keep, errs, strict=True)
        }
        med_view = float(np.median(list(rms.values())))
        worst = max(rms, key=rms.get)
        if rms[worst] > max(OUTLIER_VIEW_PX, 3 * med_view) and len(keep) > 3:
            dropped[worst] = f"RMS {rms[worst]:.2f} px against a median view's {med_view:.2f} px"
            log(f"calibrate: view {worst} dropped: {dropped[worst]}")
            keep = [k for k in keep if views[k].name != worst]
            changed = True
        if not changed:
            break
    vs = [views[k] for k in keep]
    prob = _Problem(kind, vs, square_m, [revs[k] for k in keep], [masks[k] for k in keep], w, h)
    x = np.concatenate([pack(current)] + [poses[k] for k in keep])
    errs = prob.per_view(x)
    if kind is OcamCamera:
        current = fit_invpol(_ocam(x[:n_int], w, h, exact=False))
    allr = np.concatenate(errs)
    return Calibration(
        model=current,
        rms_px=float(np.sqrt(np.mean(allr**2))),
        view_rms_px={v.name: float(np.sqrt(np.mean(e**2))) for v, e in zip(vs, errs, strict=True)},
        dropped=dropped,
        poses={views[k].name: (poses[k][:3], poses[k][3:]) for k in keep},
        reversed_views=tuple(views[k].name for k in keep if revs[k]),
        corners_used={views[k].name: masks[k].copy() for k in keep},
    )


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e**2)))


def reprojected(result: Calibration, view: BoardView, square_m: float) -> np.ndarray:
    """Where the calibrated model and the view's pose put its corners (N, 2) pixels."""
    rvec, t = result.poses[view.name]
    P = _board_points(view.ij, square_m, view.name in result.reversed_views)
    X = P @ Rotation.from_rotvec(rvec).as_matrix().T + t
    return result.model.ray_to_pixel(X)


def held_out_straightness_px(
    views: list[BoardView], result: Calibration, square_m: float
) -> dict[str, float]:
    """Each kept view's line straightness under a model calibrated without it: a check
    its own corners did not decide."""
    out = {}
    size = (result.model.width, result.model.height)
    kind = {v: k for k, v in KINDS.items()}[type(result.model)]
    for v in views:
        if v.name not in result.view_rms_px:
            continue
        rest = [u for u in views if u.name != v.name and u.name in result.view_rms_px]
        start = result.model if isinstance(result.model, MeiCamera) else None
        fit = _calibrate(rest, kind, size, square_m, start, lambda *_: None)
        out[v.name] = straightness_px(fit.model, v)
    return out
