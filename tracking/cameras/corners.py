"""Checkerboard corners in a raw image, however strongly the lens or mirror bends the
board: no model is needed, and partial or reversed boards are found too.

1. Saddle points of the smoothed image (the Hessian's determinant is negative at an X
   junction), at a few scales, refined to sub-pixel (cv2.cornerSubPix).
2. The ring test: the intensity on small circles about a candidate changes sign four
   times (two dark, two bright sectors, opposite sectors alike); the crossings give the
   two board lines through the corner, and which sector is dark gives its polarity.
3. The grid: from a seed, neighbours are found along the board lines (the next corner
   lies along the line, has the opposite polarity and a line parallel to it), then the
   grid grows row by row and column by column, each next corner predicted from the last
   two (a bent board bends smoothly). The grid's integer coordinates are the board's up
   to an offset, a rotation and a reflection: a calibration's per-view pose absorbs the
   first two, and the reflection (a board seen through a mirror) is resolved there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

SIGMAS = (1.2, 2.0, 3.2)
RING_RADII = (3.0, 4.5, 6.5, 9.0)
RING_SAMPLES = 64
LINE_TOLERANCE_RAD = math.radians(22.0)


@dataclass(frozen=True)
class Corners:
    """Corner candidates: pixels (N, 2), the two board-line angles (N, 2) rad in [0, pi),
    polarity (N,) +-1 (the sector from line 0 to line 1, counter-clockwise in the image,
    dark: -1), and the response (N,)."""

    uv: np.ndarray
    lines_rad: np.ndarray
    polarity: np.ndarray
    strength: np.ndarray
    sectors: np.ndarray  # (N, 4, 2): each sector's start angle (rad) and mean (+ bright)


@dataclass(frozen=True)
class BoardGrid:
    """One board's corners: pixels (N, 2) and integer grid coordinates (N, 2) (i, j)."""

    uv: np.ndarray
    ij: np.ndarray

    @property
    def size(self) -> tuple[int, int]:
        span = self.ij.max(axis=0) - self.ij.min(axis=0) + 1
        return int(span[0]), int(span[1])


def find_saddles(grey: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Candidate X junctions (N, 2) pixels, sub-pixel, one per junction."""
    f = grey.astype(np.float32) / 255.0
    pts, resp = [], []
    for s in SIGMAS:
        b = cv2.GaussianBlur(f, (0, 0), s)
        ixx = cv2.Sobel(b, cv2.CV_32F, 2, 0, ksize=3)
        iyy = cv2.Sobel(b, cv2.CV_32F, 0, 2, ksize=3)
        ixy = cv2.Sobel(b, cv2.CV_32F, 1, 1, ksize=3)
        r = -(ixx * iyy - ixy * ixy) * s**4  # scale-normalised; > 0 at a saddle
        if valid is not None:
            r[~valid] = 0
        peak = cv2.dilate(r, np.ones((5, 5), np.uint8))
        thr = max(1e-7, 0.03 * float(np.percentile(r, 99.95)))
        ys, xs = np.nonzero((r == peak) & (r > thr))
        pts.append(np.stack([xs, ys], 1).astype(np.float32))
        resp.append(r[ys, xs])
    p = np.concatenate(pts)
    w = np.concatenate(resp)
    if len(p) == 0:
        return p.reshape(0, 2)
    p = cv2.cornerSubPix(
        grey,
        p.reshape(-1, 1, 2).copy(),
        (4, 4),
        (-1, -1),
        (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 0.005),
    ).reshape(-1, 2)
    # one per junction: the strongest of those within 2 px
    order = np.argsort(-w)
    p, w = p[order], w[order]
    tree = cKDTree(p)
    keep = np.ones(len(p), bool)
    for k in range(len(p)):
        if keep[k]:
            for m in tree.query_ball_point(p[k], 2.0):
                if m > k:
                    keep[m] = False
    inside = (p[:, 0] >= 2) & (p[:, 1] >= 2)
    inside &= (p[:, 0] < grey.shape[1] - 3) & (p[:, 1] < grey.shape[0] - 3)
    return p[keep & inside]


def ring_test(grey: np.ndarray, uv: np.ndarray) -> Corners:
    """The candidates that are checkerboard corners, with their lines and polarity."""
    f = cv2.GaussianBlur(grey.astype(np.float32), (0, 0), 0.8)
    ang = np.arange(RING_SAMPLES) * (2 * math.pi / RING_SAMPLES)
    cos, sin = np.cos(ang), np.sin(ang)
    best_lines = np.full((len(uv), 2), np.nan)
    best_pol = np.zeros(len(uv))
    best_str = np.zeros(len(uv))
    best_sec = np.zeros((len(uv), 4, 2))
    for r in RING_RADII:
        mx = (uv[:, 0:1] + r * cos[None]).astype(np.float32)
        my = (uv[:, 1:2] + r * sin[None]).astype(np.float32)
        prof = cv2.remap(f, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        prof = prof - prof.mean(axis=1, keepdims=True)
        amp = np.abs(prof).mean(axis=1)
        sign = prof > 0
        changes = sign != np.roll(sign, -1, axis=1)
        n = changes.sum(axis=1)
        for k in np.nonzero((n == 4) & (amp > 8.0) & np.isnan(best_lines[:, 0]))[0]:
            idx = np.nonzero(changes[k])[0]
            # the crossing's angle, linearly interpolated between its two samples
            a0, a1 = prof[k, idx], prof[k, (idx + 1) % RING_SAMPLES]
            t = a0 / (a0 - a1)
            th = (idx + t) * (2 * math.pi / RING_SAMPLES)
            d02 = _wrap(th[2] - th[0] - math.pi)
            d13 = _wrap(th[3] - th[1] - math.pi)
            if abs(d02) > LINE_TOLERANCE_RAD or abs(d13) > LINE_TOLERANCE_RAD:
                continue
            l0 = (th[0] + d02 / 2) % math.pi
            l1 = (th[1] + d13 / 2) % math.pi
            sep = abs(_wrap(2 * (l1 - l0))) / 2
            if sep < math.radians(25):  # the two lines must cross, not nearly coincide
                continue
            # opposite sectors alike: mean of each of the four sectors
            sectors = [prof[k, _arc(th[i], th[(i + 1) % 4])].mean() for i in range(4)]
            if not (sectors[0] * sectors[2] > 0 and sectors[1] * sectors[3] > 0):
                continue
            if sectors[0] * sectors[1] >= 0:
                continue
            # polarity: the sector counter-clockwise from line 0 to line 1, by the ring
            mid = (l0 + _ccw(l0, l1) / 2) % (2 * math.pi)
            s = np.interp(mid, ang, prof[k], period=2 * math.pi)
            best_lines[k] = (l0, l1)
            best_pol[k] = 1.0 if s > 0 else -1.0
            best_str[k] = amp[k]
            best_sec[k, :, 0] = th
            best_sec[k, :, 1] = sectors
    ok = np.isfinite(best_lines[:, 0])
    return Corners(uv[ok], best_lines[ok], best_pol[ok], best_str[ok], best_sec[ok])


def _sector_after(c: Corners, k: int, theta: float) -> float:
    """The mean of corner k's sector that begins at the board line along theta (the
    sector counter-clockwise of it, as the ring runs)."""
    starts = c.sectors[k, :, 0]
    i = int(np.argmin(np.abs(_wrap(starts - theta))))
    return float(c.sectors[k, i, 1])


def _adjacent(c: Corners, a: int, b: int) -> bool:
    """Could b be a's neighbour along the board line between them? Between neighbours
    lie two squares of opposite colour: the sector after the line at a (toward b) and
    the one after it at b (toward a) are one of each."""
    d = c.uv[b] - c.uv[a]
    theta = math.atan2(d[1], d[0]) % (2 * math.pi)
    return _sector_after(c, a, theta) * _sector_after(c, b, (theta + math.pi) % (2 * math.pi)) < 0


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def _ccw(a: float, b: float) -> float:
    """Counter-clockwise (image) angle from line angle a to line angle b, in (0, pi)."""
    return (b - a) % math.pi


def _arc(a: float, b: float) -> np.ndarray:
    n = RING_SAMPLES
    i0 = int(math.ceil(a / (2 * math.pi) * n)) % n
    i1 = int(math.floor(b / (2 * math.pi) * n)) % n
    idx = np.arange(i0, i0 + ((i1 - i0) % n) + 1) % n
    return idx if len(idx) else np.array([i0])


def _line_gap(a, b):
    """Angle between two undirected lines (rad, in [0, pi/2])."""
    d = np.abs((np.asarray(a) - np.asarray(b)) % math.pi)
    return np.minimum(d, math.pi - d)


def grow_grids(c: Corners, min_corners: int = 12) -> list[BoardGrid]:
    """Board grids among the corners, largest first."""
    if len(c.uv) < min_corners:
        return []
    tree = cKDTree(c.uv)
    used = np.zeros(len(c.uv), bool)
    grids: list[BoardGrid] = []
    for seed in np.argsort(-c.strength):
        if used[seed]:
            continue
        g = _grow(c, tree, used, int(seed))
        if g is not None and len(g) >= min_corners:
            idx = np.array(list(g.values()))
            ij = np.array(list(g.keys()))
            span = ij.max(axis=0) - ij.min(axis=0)
            if span.min() >= 2:
                used[idx] = True
                grids.append(BoardGrid(c.uv[idx].copy(), ij - ij.min(axis=0)))
    grids.sort(key=lambda g: -len(g.uv))
    return grids


def _neighbour(
    c: Corners,
    tree,
    used,
    k: int,
    direction: np.ndarray,
    step: float | None,
    want_pol: float,
    taken: set,
) -> int | None:
    """The corner next to k along a direction (unit vector): near the line, of the other
    polarity, with a board line along the step."""
    p = c.uv[k]
    radius = 2.2 * step if step else 60.0
    best, best_cost = None, math.inf
    for m in tree.query_ball_point(p, radius):
        if m == k or m in taken or used[m]:
            continue
        d = c.uv[m] - p
        dist = float(np.hypot(*d))
        if dist < 2.5:
            continue
        off = math.acos(max(-1.0, min(1.0, float(d @ direction) / dist)))
        if off > LINE_TOLERANCE_RAD:
            continue
        line = math.atan2(d[1], d[0]) % math.pi
        if _line_gap(c.lines_rad[m], line).min() > LINE_TOLERANCE_RAD:
            continue
        ratio = dist / step if step else 1.0
        if step and not 0.55 < ratio < 1.8:
            continue
        cost = off + abs(math.log(ratio)) + (0.0 if step else dist / 100.0)
        if cost < best_cost and _adjacent(c, k, m):
            best, best_cost = m, cost
    return best


def _grow(c: Corners, tree, used, seed: int) -> dict[tuple[int, int], int] | None:
    grid: dict[tuple[int, int], int] = {(0, 0): seed}
    taken = {seed}
    pol = c.polarity
    # the seed's four neighbours along its two lines fix the grid's axes
    axes = []
    for line in c.lines_rad[seed]:
        d = np.array([math.cos(line), math.sin(line)])
        ends = []
        for sgn in (1.0, -1.0):
            m = _neighbour(c, tree, used, seed, sgn * d, None, -pol[seed], taken)
            ends.append(m)
        axes.append((d, ends))
    for a, (_, ends) in enumerate(axes):
        for sgn, m in zip((1, -1), ends, strict=True):
            if m is not None:
                key = (sgn, 0) if a == 0 else (0, sgn)
                grid[key] = m
                taken.add(m)
    if len(grid) < 4:
        return None
    changed = True
    while changed:
        changed = False
        for (i, j), k in list(grid.items()):
            for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
                key = (i + di, j + dj)
                if key in grid:
                    continue
                back = grid.get((i - di, j - dj))
                pred, step = _predict(c, grid, (i, j), (di, dj), back)
                if pred is None:
                    continue
                d = pred - c.uv[k]
                n = float(np.hypot(*d))
                if n < 1e-9:  # a prediction on the corner itself points nowhere
                    continue
                m = _neighbour(c, tree, used, k, d / n, n, -pol[k], taken)
                if m is None or np.hypot(*(c.uv[m] - pred)) > 0.35 * step:
                    continue
                if not _fits_neighbours(c, grid, key, m):
                    continue
                grid[key] = m
                taken.add(m)
                changed = True
    return grid


def _predict(c: Corners, grid, at, step_dir, back):
    """Where the next corner along a grid direction should be: from the last two (or
    three) corners on that row, else from a parallel row's step."""
    i, j = at
    di, dj = step_dir
    p = c.uv[grid[at]]
    if back is not None:
        q = c.uv[back]
        back2 = grid.get((i - 2 * di, j - 2 * dj))
        if back2 is not None:  # a second difference: the row bends smoothly
            r = c.uv[back2]
            pred = 3 * p - 3 * q + r
        else:
            pred = 2 * p - q
        return pred, float(np.hypot(*(p - q)))
    # no corner behind: borrow the step of a neighbouring row
    for oi, oj in ((dj, di), (-dj, -di)):
        a, b = grid.get((i + oi, j + oj)), grid.get((i + oi + di, j + oj + dj))
        if a is not None and b is not None:
            step = c.uv[b] - c.uv[a]
            return p + step, float(np.hypot(*step))
    return None, 0.0


def _fits_neighbours(c: Corners, grid, key, m) -> bool:
    """A new corner must sit where its placed neighbours on the other axis put it."""
    i, j = key
    for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
        a = grid.get((i + di, j + dj))
        b = grid.get((i + 2 * di, j + 2 * dj))
        if a is not None and b is not None:
            pred = 2 * c.uv[a] - c.uv[b]
            step = float(np.hypot(*(c.uv[a] - c.uv[b])))
            if np.hypot(*(c.uv[m] - pred)) > 0.4 * step:
                return False
    return True


def find_board(grey: np.ndarray, valid: np.ndarray | None = None) -> BoardGrid | None:
    """The largest checkerboard grid in a raw grey image (None if there is none)."""
    cands = find_saddles(grey, valid)
    if len(cands) == 0:
        return None
    grids = grow_grids(ring_test(grey, cands))
    return grids[0] if grids else None
