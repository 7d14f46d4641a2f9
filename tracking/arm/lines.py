"""Image line segments for model matching: OpenCV's LineSegmentDetector inside a region
of interest, the two opposite edges it returns for a thick line merged into one, each
segment described as the seed's (xm, ym, theta, l) with theta taken modulo pi.

Pixels: x right, y down, origin at the top-left pixel's centre; theta from +x toward +y.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np


@dataclass(frozen=True, eq=False)
class Segments:
    """N image segments: endpoints (N, 2, 2) px and the midpoint form (N, 4) =
    (xm, ym, theta in [0, pi), length) px, rad."""

    endpoints_px: np.ndarray = field(repr=False)
    midpoint_form: np.ndarray = field(repr=False)

    def __len__(self) -> int:
        return len(self.endpoints_px)

    def lines(self) -> np.ndarray:
        """(N, 3) infinite lines (a, b, c), a x + b y = c with (a, b) a unit normal."""
        return line_coefficients(self.endpoints_px)


def midpoint_form(endpoints_px: np.ndarray) -> np.ndarray:
    """(N, 4) (xm, ym, theta mod pi, length) of segments (N, 2, 2)."""
    e = np.asarray(endpoints_px, dtype=np.float64).reshape(-1, 2, 2)
    d = e[:, 1] - e[:, 0]
    mid = e.mean(axis=1)
    theta = np.mod(np.arctan2(d[:, 1], d[:, 0]), math.pi)
    return np.column_stack([mid, theta, np.hypot(d[:, 0], d[:, 1])])


def line_coefficients(endpoints_px: np.ndarray) -> np.ndarray:
    """(N, 3) (a, b, c) with a x + b y = c the line through each segment, |(a, b)| = 1."""
    e = np.asarray(endpoints_px, dtype=np.float64).reshape(-1, 2, 2)
    d = e[:, 1] - e[:, 0]
    n = np.column_stack([-d[:, 1], d[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return np.column_stack([n, (n * e[:, 0]).sum(axis=1)])


class LineExtractor:
    """LSD once built, run inside a region of interest; thick lines' double edges merged.

    min_length_px drops the short fragments noise makes; merge_gap_px is how far apart
    two parallel opposite edges may be and still be one line."""

    def __init__(
        self,
        min_length_px: float = 12.0,
        merge_angle_rad: float = math.radians(4),
        merge_gap_px: float = 4.0,
        scale: float = 0.8,
        sigma_scale: float = 0.6,
        quant: float = 2.0,
    ) -> None:
        # scale < 1 smooths and subsamples before the detection (LSD's own Gaussian);
        # quant bounds the gradient's quantisation error: lower finds fainter edges
        self._lsd = cv2.createLineSegmentDetector(cv2.LSD_REFINE_STD, scale, sigma_scale, quant)
        self.min_length_px = min_length_px
        self.merge_angle_rad = merge_angle_rad
        self.merge_gap_px = merge_gap_px

    def extract(self, image: np.ndarray, roi: tuple[int, int, int, int] | None = None) -> Segments:
        """Segments of a grey image (H, W) uint8, optionally inside roi = (x0, y0, x1, y1)."""
        if image.ndim != 2:
            raise ValueError(f"need a grey image (H, W), got shape {image.shape}")
        x0 = y0 = 0
        if roi is not None:
            h, w = image.shape
            x0, y0 = max(0, int(roi[0])), max(0, int(roi[1]))
            x1, y1 = min(w, int(roi[2])), min(h, int(roi[3]))
            if x1 - x0 < 8 or y1 - y0 < 8:
                return _segments(np.zeros((0, 2, 2)))
            image = image[y0:y1, x0:x1]
        found = self._lsd.detect(np.ascontiguousarray(image))[0]
        if found is None or len(found) == 0:
            return _segments(np.zeros((0, 2, 2)))
        e = found.reshape(-1, 2, 2).astype(np.float64) + [x0, y0]
        length = np.linalg.norm(e[:, 1] - e[:, 0], axis=1)
        e = e[length >= self.min_length_px]
        return _segments(merge_double_edges(e, self.merge_angle_rad, self.merge_gap_px))


def _segments(e: np.ndarray) -> Segments:
    return Segments(e, midpoint_form(e))


def merge_double_edges(
    endpoints_px: np.ndarray, max_angle_rad: float, max_gap_px: float
) -> np.ndarray:
    """Merge segments that are parallel (modulo pi), within max_gap_px of each other's
    line and overlapping along it: the two edges of a thick line become its centre line,
    spanning both."""
    e = np.asarray(endpoints_px, dtype=np.float64).reshape(-1, 2, 2)
    n = len(e)
    if n < 2:
        return e
    mf = midpoint_form(e)
    lines = line_coefficients(e)
    # all pairs at once: direction difference, distance of j's ends from i's line, and
    # overlap along i's line
    dth = np.abs(mf[:, None, 2] - mf[None, :, 2])
    dth = np.minimum(dth, math.pi - dth)
    ends = e.reshape(-1, 2)
    across = np.abs(lines[:, :2] @ ends.T - lines[:, 2:3]).reshape(n, n, 2).max(axis=2)
    direction = np.column_stack([lines[:, 1], -lines[:, 0]])
    proj = (direction @ ends.T).reshape(n, n, 2)  # [i, j, end]: j's ends along i
    lo, hi = proj.min(axis=2), proj.max(axis=2)
    own_lo, own_hi = np.diagonal(lo)[:, None], np.diagonal(hi)[:, None]
    overlap = np.minimum(hi, own_hi) - np.maximum(lo, own_lo)
    shorter = np.minimum(hi - lo, own_hi - own_lo)
    twin = (dth < max_angle_rad) & (across < max_gap_px) & (overlap > 0.5 * shorter)
    np.fill_diagonal(twin, False)
    if not twin.any():
        return e
    order = np.argsort(-mf[:, 3])  # longest first: it absorbs its shorter twins
    used = np.zeros(n, bool)
    out = []
    for i in order:
        if used[i]:
            continue
        used[i] = True
        idx = np.flatnonzero(twin[i] & ~used)
        if len(idx) == 0:
            out.append(e[i])
            continue
        used[idx] = True
        a, b, c = lines[i]
        group = np.concatenate([e[i], e[idx].reshape(-1, 2)])
        offset = float(np.mean(group @ [a, b] - c))  # the centre line between the edges
        t = group @ direction[i]
        base = np.array([a, b]) * (c + offset)
        out.append(np.stack([base + direction[i] * t.min(), base + direction[i] * t.max()]))
    return np.array(out).reshape(-1, 2, 2)
