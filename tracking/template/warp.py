"""The template tracker's small pieces of warp geometry and sampling: pure functions on
view pixels (pixel centres at integers), shared by the tracker, its drift correction
and its wide search."""

from __future__ import annotations

import math

import cv2
import numpy as np

from tracking.views import VirtualView


def affine_shape(A: np.ndarray) -> tuple[float, float, float, float]:
    """(rotation rad, x scale, y scale, skew) of A = R(rotation) [[sx, skew*sy], [0, sy]]."""
    a, b, c, d = float(A[0, 0]), float(A[0, 1]), float(A[1, 0]), float(A[1, 1])
    sx = math.hypot(a, c)
    rot = math.atan2(c, a)
    co, si = a / sx, c / sx
    k = co * b + si * d  # first row of R^T A's second column
    sy = -si * b + co * d
    return rot, sx, sy, k / sy


def compose_inverse(A: np.ndarray, b: np.ndarray, dp: np.ndarray):
    """W(A, b) o W(dp)^-1 in closed form, on floats (the per-iteration path)."""
    p0, p1, p2, p3, p4, p5 = dp.tolist()
    m00, m01, m10, m11 = 1.0 + p0, p2, p1, 1.0 + p3
    det = m00 * m11 - m01 * m10
    i00, i01, i10, i11 = m11 / det, -m01 / det, -m10 / det, m00 / det
    tx, ty = -(i00 * p4 + i01 * p5), -(i10 * p4 + i11 * p5)
    (a, c), (d, e) = A.tolist()
    bx, by = b.tolist()
    return (
        np.array([[a * i00 + c * i10, a * i01 + c * i11], [d * i00 + e * i10, d * i01 + e * i11]]),
        np.array([a * tx + c * ty + bx, d * tx + e * ty + by]),
    )


def shape_step(A_from: np.ndarray, A_to: np.ndarray) -> float:
    """|A_from^-1 A_to - I| (Frobenius): how far A_to reshapes A_from (2 x 2), in closed
    form on floats (the per-frame path)."""
    (a, b), (c, d) = A_from.tolist()
    (p, q), (r, s) = A_to.tolist()
    det = a * d - b * c
    m00, m01 = (d * p - b * r) / det - 1.0, (d * q - b * s) / det
    m10, m11 = (a * r - c * p) / det, (a * s - c * q) / det - 1.0
    return math.sqrt(m00 * m00 + m01 * m01 + m10 * m10 + m11 * m11)


def turned(A: np.ndarray, turn_rad: float) -> np.ndarray:
    """The 2 x 2 warp A turned by turn_rad in the view (counter-clockwise on screen axes)."""
    c, s = math.cos(turn_rad), math.sin(turn_rad)
    return np.array([[c, -s], [s, c]]) @ A


def mean_square(e: np.ndarray) -> float:
    """Mean of the squared values of an error image."""
    return cv2.norm(e, cv2.NORM_L2SQR) / e.size


def box_size(corners: np.ndarray) -> tuple[float, float]:
    """(width, height) of a box given by its corners TL, TR, BR, BL: its top and left
    sides' lengths."""
    (x0, y0), (x1, y1), _, (x3, y3) = corners.tolist()
    return math.hypot(x1 - x0, y1 - y0), math.hypot(x3 - x0, y3 - y0)


def cosine(a: list[float], b: list[float]) -> float:
    """Cosine of the angle between two 3-vectors."""
    dot = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    aa = a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
    bb = b[0] * b[0] + b[1] * b[1] + b[2] * b[2]
    return dot / math.sqrt(aa * bb)


def centred_corners(hx: float, hy: float) -> np.ndarray:
    """(4, 2) corners TL, TR, BR, BL of a rectangle of half sides hx, hy about 0."""
    return np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])


def lowpass(roi: np.ndarray, scale: float) -> np.ndarray:
    """Blur before sampling sparser than the view's pixels (scale: view px per sample).

    Template cuts and searches go through the same filter, so they always match."""
    if scale <= 1.5:
        return roi
    return cv2.GaussianBlur(roi, (0, 0), 0.5 * scale)


def clearance(box, view: VirtualView) -> float:
    """Smallest distance (px) from a box to the view's edges; negative when outside."""
    x0, y0, x1, y1 = box
    if not all(math.isfinite(v) for v in box):
        return -math.inf
    return min(x0, y0, view.width - 1 - x1, view.height - 1 - y1)


def peak(score: np.ndarray, loc: tuple[int, int], axis: int) -> float:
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


def sample_affine(roi: np.ndarray, origin, A: np.ndarray, b: np.ndarray, nx: int, ny: int):
    """roi sampled on an nx x ny grid of template coordinates centred on the warp
    W(x) = A x + b (view pixels; roi's top-left pixel is at `origin`)."""
    (a, b_), (c, d) = A.tolist()
    ox, oy = (nx - 1) / 2.0, (ny - 1) / 2.0
    bx, by = b.tolist()
    tx = bx - float(origin[0]) - a * ox - b_ * oy
    ty = by - float(origin[1]) - c * ox - d * oy
    M = np.array([[a, b_, tx], [c, d, ty]])
    return cv2.warpAffine(
        roi,
        M,
        (nx, ny),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )


def sample_homography(roi, origin, M, nx: int, ny: int) -> np.ndarray:
    """roi sampled on an nx x ny grid of centred template coordinates mapped to view
    pixels by the homography M."""
    to_roi = np.array([[1.0, 0.0, -origin[0]], [0.0, 1.0, -origin[1]], [0.0, 0.0, 1.0]])
    from_grid = np.array([[1.0, 0.0, -(nx - 1) / 2.0], [0.0, 1.0, -(ny - 1) / 2.0], [0, 0, 1.0]])
    return cv2.warpPerspective(
        roi,
        to_roi @ M @ from_grid,
        (nx, ny),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )


def normalised_error(warped: np.ndarray, T: np.ndarray) -> np.ndarray | None:
    """Variance-normalised warped image minus the (normalised) template T; None if the
    patch is flat."""
    mean, std = cv2.meanStdDev(warped)
    std = float(std[0, 0])
    if std < 1e-6:
        return None
    return (warped - np.float32(mean[0, 0])) * np.float32(1.0 / std) - T
