"""Scan-to-map matching: the dead-reckoned pose corrected against the map built so far.

A correlative search (Olson 2009, its brute-force form): every candidate pose within a
small window around the odometry's guess is scored by how close its scan's end points
fall to occupied cells (a likelihood field from the distance transform), the best is
refined by a finer search around it. Poses are planar (x_m, y_m, yaw_rad) in the map
frame (world axes, shared/specs/omni-sequence.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from app.nav.grid import GridSpec


@dataclass(frozen=True)
class MatchParams:
    window_m: float = 0.2
    window_rad: float = math.radians(3.0)
    step_m: float = 0.04
    step_rad: float = math.radians(0.5)
    sigma_m: float = 0.1  # the likelihood field's width
    min_points: int = 20
    min_gain: float = 0.02  # mean likelihood the best must gain over the guess to move it


def likelihood_field(occupied: np.ndarray, resolution_m: float, sigma_m: float) -> np.ndarray:
    """exp(-d^2 / 2 sigma^2), d the distance (m) of each cell to the nearest occupied one."""
    d = cv2.distanceTransform((~occupied).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    d = d * resolution_m
    return np.exp(-(d * d) / (2 * sigma_m * sigma_m)).astype(np.float32)


def compose(a: tuple[float, float, float], b: tuple[float, float, float]):
    """Planar pose a followed by b (b given in a's frame)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    yaw = a[2] + b[2]
    return (
        a[0] + c * b[0] - s * b[1],
        a[1] + s * b[0] + c * b[1],
        math.atan2(math.sin(yaw), math.cos(yaw)),
    )


def inverse(a: tuple[float, float, float]):
    c, s = math.cos(a[2]), math.sin(a[2])
    return (-c * a[0] - s * a[1], s * a[0] - c * a[1], -a[2])


def _score(
    field: np.ndarray, spec: GridSpec, pts_body: np.ndarray, poses: np.ndarray
) -> np.ndarray:
    """Mean likelihood of the body-frame points under each pose (K, 3)."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    x = poses[:, None, 0] + c[:, None] * pts_body[None, :, 0] - s[:, None] * pts_body[None, :, 1]
    y = poses[:, None, 1] + s[:, None] * pts_body[None, :, 0] + c[:, None] * pts_body[None, :, 1]
    col = np.floor((x - spec.origin_m[0]) / spec.resolution_m).astype(np.int64)
    row = np.floor((y - spec.origin_m[1]) / spec.resolution_m).astype(np.int64)
    h, w = field.shape
    ok = (row >= 0) & (row < h) & (col >= 0) & (col < w)
    vals = np.where(ok, field[np.clip(row, 0, h - 1), np.clip(col, 0, w - 1)], 0.0)
    return vals.mean(axis=1)


def match_scan(
    field: np.ndarray,
    spec: GridSpec,
    guess: tuple[float, float, float],
    pts_body: np.ndarray,
    p: MatchParams = MatchParams(),
) -> tuple[tuple[float, float, float], float, bool]:
    """(pose, its score, moved): the best pose near `guess` for the scan's end points
    (pts_body (N, 2), vehicle frame, m). Not moved when too few points or no real gain."""
    if len(pts_body) < p.min_points:
        return guess, 0.0, False
    g = np.array(guess, dtype=np.float64)
    base = float(_score(field, spec, pts_body, g[None])[0])
    best, best_score = g, base
    for win_m, win_rad, st_m, st_rad in (
        (p.window_m, p.window_rad, p.step_m, p.step_rad),
        (p.step_m, p.step_rad, p.step_m / 4, p.step_rad / 4),
    ):
        dx = np.arange(-win_m, win_m + 1e-9, st_m)
        da = np.arange(-win_rad, win_rad + 1e-12, st_rad)
        X, Y, A = np.meshgrid(dx, dx, da, indexing="ij")
        cand = best + np.stack([X.ravel(), Y.ravel(), A.ravel()], axis=-1)
        scores = _score(field, spec, pts_body, cand)
        k = int(np.argmax(scores))
        if scores[k] > best_score:
            best, best_score = cand[k], float(scores[k])
    if best_score - base < p.min_gain:
        return guess, base, False
    return (float(best[0]), float(best[1]), float(best[2])), best_score, True
