"""Level ground resampled from the camera image onto a grid laid on the ground (cells in
metres, not pixels): the same ground looks the same from any distance and heading, so a
clicked patch can be found again as the vehicle closes in. The reference is always the
click's own image, so nothing accumulates (a template tracker re-cut on the way slid
0.2-0.5 m along the range on gravel and carried the slide into the waypoint).

Frames of shared/specs/omni-sequence.md: world z up; the grid lies on z = ground_z_m.
Grid rows run along `along` (the range direction at the click), columns across it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from tracking.cameras import Camera
from tracking.frames import Pose
from tracking.ground.point import along_range_m_per_rad


@dataclass(frozen=True, eq=False)
class GroundGrid:
    """(2 half_cells + 1)^2 ground points about centre_xy_m (world, m), cell_m apart."""

    centre_xy_m: np.ndarray = field(repr=False)
    along: np.ndarray = field(repr=False)  # unit (2,), world
    half_cells: int
    cell_m: float

    @property
    def across(self) -> np.ndarray:
        """Unit (2,) world: the columns' direction, `along` turned +90 degrees."""
        return np.array([-self.along[1], self.along[0]])

    def moved(self, centre_xy_m: np.ndarray, half_cells: int) -> GroundGrid:
        return GroundGrid(np.asarray(centre_xy_m, float), self.along, half_cells, self.cell_m)

    def points_xy_m(self) -> np.ndarray:
        """(n, n, 2) world xy of the grid's points; row r, column c."""
        k = (np.arange(2 * self.half_cells + 1) - self.half_cells) * self.cell_m
        return (
            self.centre_xy_m
            + k[:, None, None] * self.along[None, None, :]
            + k[None, :, None] * self.across[None, None, :]
        )

    def to_world(self, offset_cells: np.ndarray) -> np.ndarray:
        """World xy (m) of a (row, column) offset from the centre, in cells."""
        return self.centre_xy_m + self.cell_m * (
            offset_cells[0] * self.along + offset_cells[1] * self.across
        )


def sample_ground(
    image: np.ndarray, camera: Camera, pose: Pose, ground_z_m: float, grid: GroundGrid
) -> np.ndarray | None:
    """The image (float32) at the grid's ground points seen from `pose` (the vehicle frame
    in the world when the image was taken), bilinear; None unless every point is imaged."""
    xy = grid.points_xy_m()
    n = xy.shape[0]
    pts = np.concatenate([xy.reshape(-1, 2), np.full((n * n, 1), ground_z_m)], axis=1)
    body = pose.to_body(pts)
    if not np.all(camera.imaged(body)):
        return None
    uv = camera.project(body).astype(np.float32).reshape(n, n, 2)
    out = cv2.remap(image, uv[..., 0], uv[..., 1], cv2.INTER_LINEAR)
    return out.astype(np.float32)


def footprint_along_m(pose: Pose, xy_m: np.ndarray, ground_z_m: float, pixel_rad: float) -> float:
    """Length (m) of ground one pixel of angle pixel_rad covers along the range at xy_m."""
    height = pose.z_m - ground_z_m
    rng = float(np.hypot(*(np.asarray(xy_m) - pose.position_m[:2])))
    return along_range_m_per_rad(height, math.atan2(height, max(rng, 1e-6))) * pixel_rad


def blur_along(patch: np.ndarray, sigma_cells: float) -> np.ndarray:
    """Gaussian blur down the rows (the range direction) only."""
    if sigma_cells < 0.3:
        return patch
    k = 2 * math.ceil(3 * sigma_cells) + 1
    return cv2.GaussianBlur(patch, (1, k), sigmaX=0, sigmaY=sigma_cells)


def find_patch(template: np.ndarray, search: np.ndarray) -> tuple[np.ndarray, float]:
    """Where the template's centre lies in the search patch, relative to the search's
    centre: ((row, column) in cells, sub-cell by a parabola through the peak) and the
    normalised correlation there. Both patches are odd-sized squares."""
    r = cv2.matchTemplate(search, template, cv2.TM_CCOEFF_NORMED)
    _, score, _, (c, rw) = cv2.minMaxLoc(r)
    sub = [0.0, 0.0]
    for axis, (i, n) in enumerate(((rw, r.shape[0]), (c, r.shape[1]))):
        if 0 < i < n - 1:
            a, b, d = (r[i - 1, c], r[i, c], r[i + 1, c]) if axis == 0 else r[rw, c - 1 : c + 2]
            den = a - 2 * b + d
            sub[axis] = 0.5 * (a - d) / den if den < 0 else 0.0
    offset = (r.shape[0] - 1) / 2
    return np.array([rw + sub[0] - offset, c + sub[1] - offset]), float(score)
