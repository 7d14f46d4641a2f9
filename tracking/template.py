"""The template tracker: normalised-correlation search, then affine inverse-compositional
SSD refinement, in a virtual perspective view of the omnicam image (the paper's tracker).

All work happens in the view's pixel frame. The template is sampled once, at start, on a
grid of at most `template_px` samples a side; the warp W maps template coordinates
(centred, in samples) to view pixels: W(x) = A x + b. Each cycle:
1. only the view window around the predicted template is remapped from the disc;
2. correlation search of +-search_radius samples bootstraps the translation;
3. `affine_iterations` of inverse-compositional updates (Hessian once per template);
4. the result is accepted when the variance-normalised residual and the correlation
   pass their thresholds, else the previous warp is kept and the state says so;
5. when the window nears the view's edge the track moves to the bank view nearest the
   target through the homography between the two views (view transfer).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from tracking.omnicam import (
    Camera,
    ViewBank,
    ViewLUT,
    VirtualView,
    angle_between,
    apply_homography,
    ray_to_direction,
    view_transfer_homography,
)

TRACKING, RECOVERING, LOST = "tracking", "recovering", "lost"


@dataclass(frozen=True)
class TrackerParams:
    template_px: int = 40  # largest template side, in samples
    search_radius_px: int = 16  # correlation search, +- view pixels
    affine_iterations: int = 10
    max_residual: float = 1.0  # variance-normalised SSD per sample
    min_correlation: float = 0.8  # rho_min of the correlation search
    edge_margin_px: float = 8.0  # transfer views when the window comes this close to the edge
    lost_after_s: float = 2.0  # not tracked this long: lost
    max_growth: float = 0.3  # re-cut the template when it has grown by this much (SRmax)


@dataclass(frozen=True, eq=False)
class TrackState:
    """What the tracker believes after one frame. Angles in radians, vehicle frame."""

    status: str
    stamp_s: float
    azimuth_rad: float
    elevation_rad: float
    corners_rad: np.ndarray = field(repr=False)  # (4, 2) az, el: TL, TR, BR, BL
    corners_view_px: np.ndarray = field(repr=False)  # (4, 2) designated box in `view`
    search_box_view_px: tuple[float, float, float, float]  # x0, y0, x1, y1
    view: VirtualView
    residual: float
    correlation: float
    template_size_px: tuple[float, float]  # width, height in view pixels
    subtended_rad: float  # the larger angle across the designated box
    time_s: float  # this cycle's tracker time

    @property
    def tracking(self) -> bool:
        return self.status == TRACKING


def _affine3(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    M = np.eye(3)
    M[:2, :2], M[:2, 2] = A, b
    return M


class TemplateTracker:
    """Tracks one template designated in a virtual view of the camera image."""

    def __init__(
        self, camera: Camera, params: TrackerParams | None = None, bank: ViewBank | None = None
    ) -> None:
        self.camera = camera
        self.params = params or TrackerParams()
        self.bank = bank
        self.lut: ViewLUT | None = None
        self.state: TrackState | None = None
        self.transfers = 0

    # ----------------------------------------------------------------- start
    def start(self, image: np.ndarray, lut: ViewLUT, box_xywh, stamp_s: float = 0.0) -> TrackState:
        """Cut the template from box [x, y, w, h] (view pixels) of `lut`'s view of image."""
        x, y, w, h = (float(v) for v in box_xywh)
        view = lut.view
        if not all(math.isfinite(v) for v in (x, y, w, h)) or w < 4 or h < 4:
            raise ValueError(f"template box must be finite and at least 4x4 px, got {box_xywh}")
        if x < 0 or y < 0 or x + w > view.width - 1 or y + h > view.height - 1:
            raise ValueError(
                f"template box {box_xywh} is not inside the {view.width}x{view.height} view"
            )
        p = self.params
        scale = max(1.0, max(w, h) / (p.template_px - 1))
        self.n = (int(round(w / scale)) + 1, int(round(h / scale)) + 1)
        self.half = np.array([w / (2 * scale), h / (2 * scale)])
        self.lut = lut
        self.ref_scale = scale
        self.growth = 1.0  # how much the designated template has grown in re-cuts
        self.D = np.eye(2)  # current template coordinates -> the designated template's
        self.recuts = 0
        self.A = np.eye(2) * scale
        self.b = np.array([x + w / 2, y + h / 2])
        roi, origin = self._roi(image, pad=2)
        self._cut_template(roi, origin)
        self._last_good_s = stamp_s
        self.state = self._state(TRACKING, stamp_s, 0.0, 1.0, 0.0, self._window_box())
        return self.state

    def _cut_template(self, roi: np.ndarray, origin: np.ndarray) -> None:
        """Sample the template at the current warp; precompute its steepest descent images."""
        nx, ny = self.n
        # template with a one-sample border, for central-difference gradients
        T = self._sample(roi, origin, nx + 2, ny + 2).astype(np.float64)
        Tn = (T - T.mean()) / max(T.std(), 1e-6)
        gx = (Tn[1:-1, 2:] - Tn[1:-1, :-2]) / 2
        gy = (Tn[2:, 1:-1] - Tn[:-2, 1:-1]) / 2
        core = T[1:-1, 1:-1]
        xs, ys = self._grid()
        sd = np.stack([gx * xs, gy * xs, gx * ys, gy * ys, gx, gy], axis=-1).reshape(-1, 6)
        Hm = sd.T @ sd
        if core.std() < 2.0 or np.linalg.cond(Hm) > 1e10:
            raise ValueError("template has too little texture to track")
        self.T = ((core - core.mean()) / max(core.std(), 1e-6)).astype(np.float32)
        self.T_u8 = np.clip(core, 0, 255).astype(np.float32)
        self.sd = sd
        self.H_inv = np.linalg.inv(Hm)

    def _maybe_recut(self, roi: np.ndarray, origin: np.ndarray) -> None:
        """Grown past max_growth since the last cut: re-cut at the reference size, same centre."""
        scale = math.sqrt(float(np.linalg.det(self.A)))
        if scale <= self.ref_scale * (1.0 + self.params.max_growth):
            return
        A_old = self.A
        self.A = np.eye(2) * self.ref_scale
        try:
            self._cut_template(roi, origin)
        except ValueError:
            self.A = A_old  # keep the old template rather than a blank one
            return
        self.D = np.linalg.inv(self.A) @ A_old @ self.D
        self.growth *= scale / self.ref_scale
        self.recuts += 1

    def _grid(self) -> tuple[np.ndarray, np.ndarray]:
        nx, ny = self.n
        xs = np.arange(nx) - (nx - 1) / 2.0
        ys = np.arange(ny) - (ny - 1) / 2.0
        return np.meshgrid(xs, ys)

    # ------------------------------------------------------------- per frame
    def update(self, image: np.ndarray, stamp_s: float) -> TrackState:
        """Track into a new camera image; returns (and keeps) the new state."""
        if self.lut is None:
            raise RuntimeError("start() the tracker before update()")
        t0 = time.perf_counter()
        p = self.params
        self._maybe_transfer()
        A0, b0 = self.A.copy(), self.b.copy()
        scale = math.sqrt(abs(np.linalg.det(self.A)))
        R = self._search_samples(scale)
        roi, origin = self._roi(image, pad=R + 2)
        if scale > 1.5:  # sampling sparser than the view's pixels: low-pass first
            roi = cv2.GaussianBlur(roi, (0, 0), 0.5 * scale)
        nx, ny = self.n
        window = self._sample(roi, origin, nx + 2 * R, ny + 2 * R)
        score = cv2.matchTemplate(window, self.T_u8, cv2.TM_CCOEFF_NORMED)
        _, rho, _, loc = cv2.minMaxLoc(score)
        dx, dy = loc[0] - R + _peak(score, loc, 0), loc[1] - R + _peak(score, loc, 1)
        self.b = self.b + self.A @ np.array([dx, dy])
        residual = self._refine(roi, origin)
        ok = rho >= p.min_correlation and residual <= p.max_residual and self._sane()
        if ok:
            self._last_good_s = stamp_s
            status = TRACKING
            self._maybe_recut(roi, origin)
        else:
            self.A, self.b = A0, b0
            status = LOST if stamp_s - self._last_good_s > p.lost_after_s else RECOVERING
        box = self._window_box()
        self.state = self._state(
            status, stamp_s, residual, float(rho), time.perf_counter() - t0, box
        )
        return self.state

    def _refine(self, roi: np.ndarray, origin: np.ndarray) -> float:
        nx, ny = self.n
        e = None
        for _ in range(self.params.affine_iterations):
            I = self._sample(roi, origin, nx, ny)
            std = float(I.std())
            if std < 1e-6:
                return math.inf
            e = (I - I.mean()) / std - self.T
            dp = self.H_inv @ (self.sd.T @ e.reshape(-1).astype(np.float64))
            dW = np.array([[1 + dp[0], dp[2], dp[4]], [dp[1], 1 + dp[3], dp[5]], [0, 0, 1]])
            M = _affine3(self.A, self.b) @ np.linalg.inv(dW)
            self.A, self.b = M[:2, :2], M[:2, 2]
            if abs(dp[4]) < 1e-3 and abs(dp[5]) < 1e-3:
                break
        I = self._sample(roi, origin, nx, ny)
        std = float(I.std())
        if std < 1e-6:
            return math.inf
        e = (I - I.mean()) / std - self.T
        return float(np.mean(e * e))

    def _sane(self) -> bool:
        det = float(np.linalg.det(self.A))
        if not det > 0 or not np.all(np.isfinite(self.A)):
            return False
        return self.lut.view.contains(self.b)

    # --------------------------------------------------------------- windows
    def _window_corners(self, pad: float) -> np.ndarray:
        hx, hy = self.half + pad
        c = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        return c @ self.A.T + self.b

    def designated_corners(self) -> np.ndarray:
        """(4, 2) view pixels of the box the operator designated, carried through re-cuts."""
        hx, hy = self.half
        c = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        return c @ (self.A @ self.D).T + self.b

    def _search_samples(self, scale: float) -> int:
        """The search radius in template samples (it is set in view pixels)."""
        return max(2, math.ceil(self.params.search_radius_px / max(scale, 1e-6)))

    def _window_box(self) -> tuple[float, float, float, float]:
        scale = math.sqrt(abs(np.linalg.det(self.A)))
        c = self._window_corners(self._search_samples(scale))
        return (
            float(c[:, 0].min()),
            float(c[:, 1].min()),
            float(c[:, 0].max()),
            float(c[:, 1].max()),
        )

    def _roi(self, image: np.ndarray, pad: float) -> tuple[np.ndarray, np.ndarray]:
        """The view's pixels around the warped template (+pad samples), as float32."""
        c = self._window_corners(pad + 1)
        view = self.lut.view
        x0 = int(max(0, math.floor(c[:, 0].min())))
        y0 = int(max(0, math.floor(c[:, 1].min())))
        x1 = int(min(view.width, math.ceil(c[:, 0].max()) + 1))
        y1 = int(min(view.height, math.ceil(c[:, 1].max()) + 1))
        if x1 - x0 < 2 or y1 - y0 < 2:
            x0, y0, x1, y1 = 0, 0, view.width, view.height
        roi = self.lut.render_roi(image, x0, y0, x1 - x0, y1 - y0)
        return roi.astype(np.float32), np.array([x0, y0], dtype=np.float64)

    def _sample(self, roi: np.ndarray, origin: np.ndarray, nx: int, ny: int) -> np.ndarray:
        """roi sampled on an nx x ny grid of template coordinates centred on the warp."""
        off = np.array([(nx - 1) / 2.0, (ny - 1) / 2.0])
        t = self.b - origin - self.A @ off
        M = np.hstack([self.A, t[:, None]])
        return cv2.warpAffine(
            roi,
            M,
            (nx, ny),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_REPLICATE,
        )

    # ---------------------------------------------------------- view transfer
    def _maybe_transfer(self) -> None:
        view = self.lut.view
        x0, y0, x1, y1 = self._window_box()
        m = self.params.edge_margin_px
        if x0 >= m and y0 >= m and x1 <= view.width - 1 - m and y1 <= view.height - 1 - m:
            return
        ray = view.pixel_to_ray(self.b)
        if self.bank is not None:
            new = self.bank.nearest(ray)
        else:
            az, el = ray_to_direction(ray)
            new = ViewLUT.build(
                self.camera, VirtualView(float(az), float(el), view.width, view.height, view.f)
            )
        if new.view == view or _clearance(self._window_box(), view) >= _clearance(
            self._window_box_in(new.view), new.view
        ):
            return  # only move when the new view holds the window better (no ping-pong)
        self.transfer_to(new)

    def _window_box_in(self, view: VirtualView) -> tuple[float, float, float, float]:
        H = view_transfer_homography(self.lut.view, view)
        scale = math.sqrt(abs(np.linalg.det(self.A)))
        c = apply_homography(H, self._window_corners(self._search_samples(scale)))
        return (
            float(c[:, 0].min()),
            float(c[:, 1].min()),
            float(c[:, 0].max()),
            float(c[:, 1].max()),
        )

    def transfer_to(self, lut: ViewLUT) -> None:
        """Move the track into another view: W' = H o W, linearised at the template centre."""
        H = view_transfer_homography(self.lut.view, lut.view)
        c = self.b
        h = H @ np.array([c[0], c[1], 1.0])
        J = (H[:2, :2] * h[2] - np.outer(h[:2], H[2, :2])) / (h[2] * h[2])
        self.A = J @ self.A
        self.b = apply_homography(H, c)
        self.lut = lut
        self.transfers += 1

    # ----------------------------------------------------------------- state
    def _state(
        self, status: str, stamp_s: float, residual: float, rho: float, dt: float, box
    ) -> TrackState:
        view = self.lut.view
        corners = self.designated_corners()
        rays = view.pixel_to_ray(corners)
        caz, cel = ray_to_direction(rays)
        centre = view.pixel_to_ray(self.b)
        az, el = ray_to_direction(centre)
        mids = view.pixel_to_ray((corners + np.roll(corners, -1, axis=0)) / 2)  # T, R, B, L
        across = max(float(angle_between(mids[1], mids[3])), float(angle_between(mids[0], mids[2])))
        size = (
            float(np.linalg.norm(corners[1] - corners[0])),
            float(np.linalg.norm(corners[3] - corners[0])),
        )
        return TrackState(
            status,
            stamp_s,
            float(az),
            float(el),
            np.stack([caz, cel], axis=-1),
            corners,
            box,
            view,
            residual,
            rho,
            size,
            across,
            dt,
        )


def _clearance(box, view: VirtualView) -> float:
    """Smallest distance (px) from a box to the view's edges; negative when outside."""
    x0, y0, x1, y1 = box
    if not all(math.isfinite(v) for v in box):
        return -math.inf
    return min(x0, y0, view.width - 1 - x1, view.height - 1 - y1)


def _peak(score: np.ndarray, loc: tuple[int, int], axis: int) -> float:
    """Sub-sample offset of a correlation peak by a parabola through its neighbours."""
    x, y = loc
    if axis == 0:
        if x <= 0 or x >= score.shape[1] - 1:
            return 0.0
        a, b, c = score[y, x - 1], score[y, x], score[y, x + 1]
    else:
        if y <= 0 or y >= score.shape[0] - 1:
            return 0.0
        a, b, c = score[y - 1, x], score[y, x], score[y + 1, x]
    d = a - 2 * b + c
    return float(0.5 * (a - c) / d) if d < 0 else 0.0
