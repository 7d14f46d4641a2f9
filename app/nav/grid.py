"""The occupancy grid built from range scans, and the cost map the planners search.

Cells are (row, col) = (iy, ix) over the world's x, y (metres) from `origin_m`, with
`resolution_m` per cell; world frame z up (shared/specs/omni-sequence.md). Occupancy is
in log-odds; unknown cells are free to the planner (it must explore), blocked only
once seen occupied. The robot's footprint is inflated into the obstacles, and a soft
cost band beyond it keeps paths off the walls, which is the margin dead reckoning needs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

L_OCC = 0.85  # log-odds added to a cell a beam ends in
L_FREE = -0.4  # added to cells a beam passes through
L_MIN, L_MAX = -4.0, 4.0
OCCUPIED_LOGODDS = 0.5  # p > 0.62
BLOCKED = math.inf


OUTSIDE = 2**31  # a cell index this far off stands for any point beyond reach


def _index(v: float) -> int:
    """floor(v) as an int, clamped to +-OUTSIDE (NaN: -OUTSIDE)."""
    if not math.isfinite(v):
        return OUTSIDE if v > 0 else -OUTSIDE  # NaN compares false: -OUTSIDE
    return int(max(-OUTSIDE, min(OUTSIDE, math.floor(v))))


@dataclass(frozen=True)
class GridSpec:
    """Where a grid lies in the world: origin (m, the corner of cell (0, 0)), cell size
    (m) and shape (rows along y, cols along x)."""

    origin_m: tuple[float, float]
    resolution_m: float
    shape: tuple[int, int]

    @classmethod
    def around(cls, centre_m, size_m: float, resolution_m: float) -> GridSpec:
        n = int(round(size_m / resolution_m))
        return cls(
            (float(centre_m[0]) - n * resolution_m / 2, float(centre_m[1]) - n * resolution_m / 2),
            float(resolution_m),
            (n, n),
        )

    def cell_of(self, xy_m) -> tuple[int, int]:
        """(row, col) of a world point; may lie outside the grid (far outside for points
        at huge or non-finite coordinates, never an overflow)."""
        x, y = float(xy_m[0]), float(xy_m[1])
        return (
            _index((y - self.origin_m[1]) / self.resolution_m),
            _index((x - self.origin_m[0]) / self.resolution_m),
        )

    def cells_of(self, xy_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xy = np.asarray(xy_m, dtype=np.float64)
        with np.errstate(invalid="ignore", over="ignore"):
            r = np.floor((xy[..., 1] - self.origin_m[1]) / self.resolution_m)
            c = np.floor((xy[..., 0] - self.origin_m[0]) / self.resolution_m)
        return (
            np.clip(np.nan_to_num(r, nan=-OUTSIDE), -OUTSIDE, OUTSIDE).astype(np.int64),
            np.clip(np.nan_to_num(c, nan=-OUTSIDE), -OUTSIDE, OUTSIDE).astype(np.int64),
        )

    def centre_of(self, cell) -> np.ndarray:
        """World xy (m) of a cell's centre."""
        r, c = cell
        return np.array(
            [
                self.origin_m[0] + (c + 0.5) * self.resolution_m,
                self.origin_m[1] + (r + 0.5) * self.resolution_m,
            ]
        )

    def inside(self, cell) -> bool:
        return 0 <= cell[0] < self.shape[0] and 0 <= cell[1] < self.shape[1]


@dataclass(frozen=True)
class RangeScanInGrid:
    """A scan turned to world points: the sensor's origin and each beam's end (m)."""

    origin_m: np.ndarray  # (2,)
    ends_m: np.ndarray  # (N, 2)
    hit: np.ndarray  # (N,) bool: the beam ended on something (not at max range)


def scan_in_world(
    x_m: float, y_m: float, yaw_rad: float, angles_rad, ranges_m, max_range_m: float
) -> RangeScanInGrid:
    """Beams (angles in the vehicle frame, from +x toward +y) from a pose in the world."""
    a = np.asarray(angles_rad, dtype=np.float64) + yaw_rad
    r = np.asarray(ranges_m, dtype=np.float64)
    ok = np.isfinite(r) & (r > 0)
    hit = ok & (r < max_range_m)
    r = np.where(ok, np.minimum(r, max_range_m), max_range_m)
    ends = np.stack([x_m + r * np.cos(a), y_m + r * np.sin(a)], axis=-1)
    return RangeScanInGrid(np.array([x_m, y_m]), ends, hit)


class OccupancyGrid:
    """Log-odds occupancy from range scans; operator-painted risk and keep-out areas."""

    def __init__(self, spec: GridSpec) -> None:
        self.spec = spec
        self.logodds = np.zeros(spec.shape, np.float32)
        self.risk = np.zeros(spec.shape, np.float32)  # extra cost per metre (a cost, not a wall)
        self.keep_out = np.zeros(spec.shape, bool)  # walls the operator drew
        self.scans = 0
        self._mask = np.zeros(spec.shape[0] * spec.shape[1], bool)  # all False between scans

    def integrate(self, scan: RangeScanInGrid) -> None:
        """Add one scan: cells the beams cross become more free, cells they end in more
        occupied (occupied wins where both happen in one scan)."""
        spec = self.spec
        step = spec.resolution_m / 2
        d = scan.ends_m - scan.origin_m
        length = np.hypot(d[:, 0], d[:, 1])
        n = int(np.ceil(length.max() / step)) if len(length) else 0
        if n == 0:
            return
        s = np.arange(n) * step  # along every beam, up to its end
        frac = s[None, :] / np.maximum(length[:, None], 1e-9)
        before = frac < 1.0 - 1e-9
        pts = scan.origin_m + frac[..., None] * d[:, None, :]
        rows, cols = spec.cells_of(pts[before])
        free = self._cells(rows, cols)
        rows, cols = spec.cells_of(scan.ends_m[scan.hit])
        occ = self._cells(rows, cols)
        # cells as a mask, not np.unique: a scan crosses a cell many times, and sorting
        # them was most of the localiser's cost (7.6 of 12 ms a scan on a slow host)
        mask = self._mask
        mask[free] = True
        mask[occ] = False
        flat = self.logodds.reshape(-1)
        flat[mask] = np.maximum(flat[mask] + L_FREE, L_MIN)
        flat[occ] = np.minimum(flat[occ] + L_OCC, L_MAX)  # a repeated cell: the same value
        mask[free] = False
        self.scans += 1

    def _cells(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Flat indices of the cells (repeats kept) that lie on the grid."""
        h, w = self.spec.shape
        keep = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        return rows[keep] * w + cols[keep]

    @property
    def occupied(self) -> np.ndarray:
        return self.logodds > OCCUPIED_LOGODDS

    @property
    def known(self) -> np.ndarray:
        return np.abs(self.logodds) > 0.3

    def paint(self, kind: str, corner_a_m, corner_b_m, cost: float = 4.0) -> int:
        """Paint an axis-aligned world rectangle: "risk" (a cost per metre), "keep-out" (a
        wall) or "clear" (both removed). Returns the number of cells painted."""
        spec = self.spec
        (r0, c0), (r1, c1) = spec.cell_of(corner_a_m), spec.cell_of(corner_b_m)
        r0, r1 = sorted((r0, r1))
        c0, c1 = sorted((c0, c1))
        h, w = spec.shape
        r0, c0 = max(r0, 0), max(c0, 0)
        r1, c1 = min(r1, h - 1), min(c1, w - 1)
        if r0 > r1 or c0 > c1:
            return 0
        sl = (slice(r0, r1 + 1), slice(c0, c1 + 1))
        if kind == "risk":
            self.risk[sl] = float(cost)
        elif kind == "keep-out":
            self.keep_out[sl] = True
        elif kind == "clear":
            self.risk[sl] = 0.0
            self.keep_out[sl] = False
        else:
            raise ValueError(f"paint kind must be risk, keep-out or clear, got {kind!r}")
        return (r1 - r0 + 1) * (c1 - c0 + 1)


@dataclass(frozen=True)
class Inflation:
    """How the footprint goes into the map: cells within radius_m of an obstacle are
    blocked; a band margin_m beyond costs up to margin_cost extra per metre."""

    radius_m: float = 0.45  # the skid-steer's 0.35 m footprint and 0.1 m for the pose error
    margin_m: float = 0.5
    margin_cost: float = 3.0


def cost_map(
    occupied: np.ndarray,
    resolution_m: float,
    inflation: Inflation = Inflation(),
    risk: np.ndarray | None = None,
    keep_out: np.ndarray | None = None,
) -> np.ndarray:
    """Cost per metre of each cell (>= 1), BLOCKED (inf) where the robot may not be.

    The distance to the nearest obstacle comes from OpenCV's exact Euclidean distance
    transform, so the footprint inflates round, not square.
    """
    free = (~occupied).astype(np.uint8)
    dist_m = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * resolution_m
    cost = np.ones(occupied.shape, np.float64)
    if inflation.margin_m > 0:
        edge = inflation.radius_m + resolution_m / 2
        band = np.clip(1.0 - (dist_m - edge) / inflation.margin_m, 0.0, 1.0)
        cost += inflation.margin_cost * band
    if risk is not None:
        cost += risk
    # an obstacle cell's wall may lie anywhere in it: half a cell more keeps the footprint off
    cost[dist_m <= inflation.radius_m + resolution_m / 2] = BLOCKED
    if keep_out is not None:
        cost[keep_out] = BLOCKED
    return cost
