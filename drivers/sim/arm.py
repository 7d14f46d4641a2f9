"""A simulated arm watched by a fixed camera: the machine (joint trajectories that
sometimes leave the safe envelope, a stop, a move to a recovery position) and the camera
(z-buffered shaded solids over a cluttered background with a calibration chessboard on
the table, blurred edges and noise). The true joint angles are the ground truth.

Frames as tracking/arm_model.py: base frame z up, camera frame OpenCV's.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

import cv2
import numpy as np

from tracking.arm.install import Board
from tracking.arm.model import (
    ArmModel,
    FixedCamera,
    camera_from_chessboard,
    envelope_joint_limits,
    link_transforms,
    look_at_camera,
)

# --------------------------------------------------------------------------- machine


@dataclass(frozen=True)
class Excursion:
    """A smooth push of one joint by amount_rad, peaking at peak_s, lasting width_s."""

    joint: int
    peak_s: float
    width_s: float
    amount_rad: float


@dataclass(frozen=True, eq=False)
class ArmTrajectory:
    """q(t) = centre + sum_k amp_k sin(2 pi f_k t + phase_k), plus excursions (rad, s)."""

    centre_rad: np.ndarray
    amplitude_rad: np.ndarray  # (J, H) harmonics per joint
    frequency_hz: np.ndarray  # (J, H)
    phase_rad: np.ndarray  # (J, H)
    excursions: tuple[Excursion, ...] = ()

    def at(self, t_s: float) -> np.ndarray:
        w = 2 * math.pi * self.frequency_hz * t_s + self.phase_rad
        q = self.centre_rad + (self.amplitude_rad * np.sin(w)).sum(axis=1)
        for e in self.excursions:
            x = (t_s - e.peak_s) / (e.width_s / 2)
            if abs(x) < 1:
                q[e.joint] += e.amount_rad * 0.5 * (1 + math.cos(math.pi * x))
        return q


def random_trajectory(
    model: ArmModel,
    rng: np.random.Generator,
    duration_s: float,
    excursions: int = 0,
    margin_rad: float = math.radians(6),
    speed_scale: float = 1.0,
    inside=None,
) -> ArmTrajectory:
    """Smooth motion that stays inside the envelope's joint limits by margin_rad (and,
    when given, satisfies inside(q) all along: drawn again until it does), with
    `excursions` pushes past a joint limit (each exit lasting about a second)."""
    for _ in range(100):
        traj = _random_trajectory(model, rng, duration_s, excursions, margin_rad, speed_scale)
        plain = ArmTrajectory(
            traj.centre_rad, traj.amplitude_rad, traj.frequency_hz, traj.phase_rad
        )
        if inside is None or all(inside(plain.at(t)) for t in np.arange(0.0, duration_s, 0.1)):
            return traj
    raise RuntimeError("no trajectory inside the envelope after 100 draws")


def _random_trajectory(
    model, rng, duration_s, excursions, margin_rad, speed_scale
) -> ArmTrajectory:
    lim = envelope_joint_limits(model)
    lo, hi = lim[:, 0] + margin_rad, lim[:, 1] - margin_rad
    centre = (lo + hi) / 2
    half = (hi - lo) / 2
    H = 3
    share = rng.dirichlet(np.ones(H), size=len(centre))
    amp = half[:, None] * share * 0.95
    freq = rng.uniform(0.03, 0.12, (len(centre), H)) * speed_scale
    phase = rng.uniform(0, 2 * math.pi, (len(centre), H))
    ex = []
    if excursions:
        times = np.sort(rng.uniform(0.15, 0.85, excursions)) * duration_s
        for t in times:
            j = int(rng.integers(len(centre)))
            base = ArmTrajectory(centre, amp, freq, phase).at(float(t))[j]
            side = 1.0 if rng.random() < 0.5 else -1.0
            limit = lim[j, 1] if side > 0 else lim[j, 0]
            amount = (limit - base) + side * math.radians(rng.uniform(5, 12))
            ex.append(Excursion(j, float(t), float(rng.uniform(1.5, 2.5)), float(amount)))
    return ArmTrajectory(centre, amp, freq, phase, tuple(ex))


class SimulatedArm:
    """The watched machine: follows its trajectory until stopped; a stop freezes it where
    it is, always (also during a commanded move); move_to goes to a position at a
    bounded joint speed, then holds. Thread-safe: the page and the loop both use it."""

    def __init__(self, model: ArmModel, trajectory: ArmTrajectory, max_speed_rad_s: float = 0.8):
        self.model = model
        self.trajectory = trajectory
        self.max_speed_rad_s = max_speed_rad_s
        self.stopped_at_s: float | None = None
        self._lock = threading.Lock()
        self._hold: np.ndarray | None = None  # held still here
        self._move: tuple[float, np.ndarray, np.ndarray] | None = None  # (t0, from, to)

    def joints_at(self, t_s: float) -> np.ndarray:
        """True joint angles (rad) at time t_s (non-decreasing calls)."""
        with self._lock:
            return self._at(t_s)

    def _at(self, t_s: float) -> np.ndarray:
        if self._move is not None:
            t0, q0, q1 = self._move
            dur = float(np.abs(q1 - q0).max()) / self.max_speed_rad_s
            x = 1.0 if dur <= 0 else min(1.0, max(0.0, (t_s - t0) / dur))
            return q0 + (q1 - q0) * (0.5 - 0.5 * math.cos(math.pi * x))
        if self._hold is not None:
            return self._hold.copy()
        return self.trajectory.at(t_s)

    def stop(self, t_s: float) -> None:
        """Stop where it is at t_s (the monitor's fault response, the operator's STOP)."""
        with self._lock:
            if self._hold is not None and self._move is None:
                return  # already still
            self._hold = self._at(t_s)
            self._move = None
            if self.stopped_at_s is None or self.stopped_at_s < t_s:
                self.stopped_at_s = t_s

    def move_to(self, joints_rad, t_s: float) -> None:
        """Go to joints_rad from where the arm is at t_s, then hold there."""
        with self._lock:
            q0 = self._at(t_s)
            self._move = (t_s, q0, np.asarray(joints_rad, dtype=np.float64).copy())
            self._hold = self._move[2]


# ---------------------------------------------------------------------------- camera
BOARD_INNER = (7, 6)  # inner corners (columns, rows): odd by even, so no 180° ambiguity
BOARD_SQUARE_M = 0.045
# the board lies on the table, its first inner corner here in the base frame, its
# columns along base -y and rows along base +x (surveyed once, like the seed's Tsai step)
BOARD_ORIGIN_M = np.array([0.30, -0.16, 0.0])
BOARD = Board(BOARD_INNER, BOARD_SQUARE_M, BOARD_ORIGIN_M)


def board_points_base() -> np.ndarray:
    """(N, 3) the chessboard's inner corners in the base frame, OpenCV's order."""
    return BOARD.points_base()


@dataclass
class ArmScene:
    """What the simulated camera sees and how the picture is spoiled."""

    camera: FixedCamera
    blur_sigma_px: float = 1.2
    noise_std: float = 5.0
    clutter: int = 40  # random lines and boxes on the wall and table
    seed: int = 0
    albedo: tuple[float, ...] = (0.55, 0.75, 0.85, 0.65)  # per link
    light: np.ndarray = field(default_factory=lambda: np.array([0.5, -0.8, 0.9]))  # to the lamp
    background: np.ndarray | None = field(default=None, repr=False)


def default_camera(width: int = 640, height: int = 480) -> FixedCamera:
    return look_at_camera([1.25, -0.95, 0.75], [0.15, -0.05, 0.25], 560.0, width, height)


def _background(scene: ArmScene) -> np.ndarray:
    """The static picture: a wall and a table with clutter, the chessboard on the table."""
    cam = scene.camera
    h, w = cam.height, cam.width
    rng = np.random.default_rng(scene.seed)
    img = np.full((h, w), 70.0, np.float32)
    # the table z = 0: rows below the horizon of the table plane are lighter
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    rays = np.stack(
        [(xx - cam.K[0, 2]) / cam.K[0, 0], (yy - cam.K[1, 2]) / cam.K[1, 1], np.ones_like(xx)], -1
    )
    R, t = cam.T_cam_base[:3, :3], cam.T_cam_base[:3, 3]
    eye = -R.T @ t
    dirs = rays @ R  # base-frame ray directions
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -eye[2] / dirs[..., 2]
    on_table = (s > 0) & np.isfinite(s)
    img[on_table] = 105.0 + 10.0 * np.sin(0.05 * xx[on_table])
    for _ in range(scene.clutter):
        c = float(rng.uniform(20, 200))
        if rng.random() < 0.5:
            p = rng.uniform([0, 0], [w, h]).astype(int)
            q = (p + rng.uniform(-120, 120, 2)).astype(int)
            cv2.line(
                img, tuple(int(v) for v in p), tuple(int(v) for v in q), c, int(rng.integers(1, 4))
            )
        else:
            p = rng.uniform([0, 0], [w, h]).astype(int)
            q = (p + rng.uniform(10, 70, 2)).astype(int)
            cv2.rectangle(img, tuple(int(v) for v in p), tuple(int(v) for v in q), c, -1)
    # the chessboard, through the table plane's homography
    cols, rows = BOARD_INNER
    sq = 24  # texture px per square
    tex = np.zeros(((rows + 1) * sq, (cols + 1) * sq), np.float32)
    for r in range(rows + 1):
        for c in range(cols + 1):
            tex[r * sq : (r + 1) * sq, c * sq : (c + 1) * sq] = 230.0 if (r + c) % 2 else 25.0
    tex = np.pad(tex, sq // 2, constant_values=230.0)  # a white margin around the squares

    # texture px (u, v) -> base frame. OpenCV puts pixel centres at integers: texel k
    # covers [k - 0.5, k + 0.5], so the first inner corner, 1.5 squares from the
    # texture's edge, is at 1.5 sq - 0.5 (without the half texel the board was drawn
    # 1 mm off, 0.4 px in the image, and every pose found from it was off too)
    def to_base(u, v):
        return BOARD.point_base((v + 0.5 - 1.5 * sq) / sq, (u + 0.5 - 1.5 * sq) / sq)

    th, tw = tex.shape
    src = np.float32([[-0.5, -0.5], [tw - 0.5, -0.5], [tw - 0.5, th - 0.5], [-0.5, th - 0.5]])
    dst = cam.project(np.array([to_base(*p) for p in src]) @ R.T + t).astype(np.float32)
    Hm = cv2.getPerspectiveTransform(src, dst)
    warped = cv2.warpPerspective(tex, Hm, (w, h), flags=cv2.INTER_LINEAR, borderValue=-1.0)
    mask = cv2.warpPerspective(np.ones_like(tex), Hm, (w, h), flags=cv2.INTER_NEAREST) > 0.5
    img[mask] = warped[mask]
    return img


def _pixel_centres_inside(px: np.ndarray) -> np.ndarray | None:
    """The convex polygon px (N, 2) moved in so that cv2.fillPoly, which fills every pixel
    whose centre lies within half a pixel of the polygon along the rows (and rounds its
    top and bottom), fills the pixels whose centres lie inside it: each edge moved in by
    0.5 max(|nx|, |ny|). Without this the arm is drawn half a pixel fatter on every side
    than its model, and every edge of it lies 0.5 px outside where the model puts it.
    None when nothing of it is left (a face seen edge-on)."""
    c = px.mean(axis=0)
    d = np.roll(px, -1, axis=0) - px
    n = np.column_stack([-d[:, 1], d[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    n *= np.where(((c - px) * n).sum(axis=1) < 0, -1.0, 1.0)[:, None]  # inward
    off = (n * px).sum(axis=1) + 0.5 * np.abs(n).max(axis=1)
    out = np.empty_like(px)
    for i in range(len(px)):  # vertex i: where the moved edges i - 1 and i meet
        A = np.array([n[i - 1], n[i]])
        if abs(np.linalg.det(A)) < 1e-9:
            out[i] = px[i] + 0.5 * n[i]
        else:
            out[i] = np.linalg.solve(A, [off[i - 1], off[i]])
    # turned inside out: the face was thinner than a pixel
    if ((out - c) @ n.T < (off - (n * c).sum(axis=1))[None, :] - 1e-6).any():
        return None
    return out


def render_arm(
    model: ArmModel, scene: ArmScene, joints_rad, rng: np.random.Generator
) -> np.ndarray:
    """The camera's grey image (H, W) uint8 of the arm at joints_rad."""
    cam = scene.camera
    if scene.background is None:
        scene.background = _background(scene)
    img = scene.background.copy()
    zbuf = np.full(img.shape, np.inf, np.float32)
    T = cam.T_cam_base @ link_transforms(model, joints_rad)
    light = scene.light / np.linalg.norm(scene.light)
    light_cam = cam.T_cam_base[:3, :3] @ light
    fx, fy, cx, cy = cam.K[0, 0], cam.K[1, 1], cam.K[0, 2], cam.K[1, 2]
    H, W = img.shape
    for k, solid in enumerate(model.solids):
        R, t = T[k][:3, :3], T[k][:3, 3]
        V = solid.vertices_m @ R.T + t
        albedo = scene.albedo[k % len(scene.albedo)] * 255
        for f, loop in enumerate(solid.faces):
            n = R @ solid.normals[f]
            P = V[list(loop)]
            if n @ P.mean(axis=0) >= 0 or np.any(P[:, 2] <= 0.01):
                continue  # facing away (or crossing the camera plane)
            px = _pixel_centres_inside(cam.project(P))
            if px is None:
                continue
            x0, y0 = np.floor(px.min(axis=0)).astype(int)
            x1, y1 = np.ceil(px.max(axis=0)).astype(int)
            x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, W - 1), min(y1, H - 1)
            if x1 < x0 or y1 < y0:
                continue
            mask = np.zeros((y1 - y0 + 1, x1 - x0 + 1), np.uint8)
            cv2.fillPoly(mask, [np.round((px - [x0, y0]) * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
            yy, xx = np.nonzero(mask)
            if len(yy) == 0:
                continue
            u, v = xx + x0, yy + y0
            ndotr = n[0] * (u - cx) / fx + n[1] * (v - cy) / fy + n[2]
            z = (n @ P[0]) / ndotr
            closer = z < zbuf[v, u]
            shade = albedo * (0.3 + 0.7 * max(0.0, float(n @ light_cam)))  # toward the light
            img[v[closer], u[closer]] = shade
            zbuf[v[closer], u[closer]] = z[closer]
    if scene.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), scene.blur_sigma_px)
    if scene.noise_std > 0:
        img = img + rng.normal(0, scene.noise_std, img.shape).astype(np.float32)
    return np.clip(img, 0, 255).astype(np.uint8)


@dataclass(eq=False)
class ArmRig:
    """A simulated installation: the scene, the arm on its plan, the random stream the
    camera's noise comes from, and the camera as calibrated on the table's chessboard."""

    scene: ArmScene
    arm: SimulatedArm
    rng: np.random.Generator
    camera: FixedCamera  # calibrated: what a tracker should use

    def frame(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(image, true joint angles) at t_s."""
        q = self.arm.joints_at(t_s)
        return render_arm(self.arm.model, self.scene, q, self.rng), q


def arm_rig(
    model: ArmModel, seed: int, duration_s: float, excursions: int = 0, inside=None
) -> ArmRig:
    """The arm on a random plan (see random_trajectory; `inside(q)` keeps the plan in
    the envelope), its scene, and the camera calibrated on a frame with the arm parked."""
    rng = np.random.default_rng(seed)
    scene = ArmScene(default_camera(), seed=seed)
    arm = SimulatedArm(model, random_trajectory(model, rng, duration_s, excursions, inside=inside))
    # calibrated once at installation, with the arm parked off the board
    first = render_arm(model, scene, model.park_rad, rng)
    camera = camera_from_chessboard(first, scene.camera.K, BOARD_INNER, board_points_base())
    return ArmRig(scene, arm, rng, camera)
