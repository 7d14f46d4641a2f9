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
    window_m: float = 0.15
    window_rad: float = math.radians(2.0)
    step_m: float = 0.05
    step_rad: float = math.radians(1.0)
    sigma_m: float = 0.1  # the likelihood field's width
    min_points: int = 20
    min_score: float = 0.4  # the best pose's mean likelihood: below it, the scan is not
    # explained by the map (new ground, moving things) and the guess is kept
    min_gain: float = 0.005  # what the best must gain over the guess to move it
    prior_weight: float = 0.05  # the pull toward the guess, at the window's edge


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
    """Mean likelihood of the body-frame points under each pose (K, 3), the field
    interpolated bilinearly between cell centres (a cell is 0.1 m; corrections are finer)."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    x = poses[:, None, 0] + c[:, None] * pts_body[None, :, 0] - s[:, None] * pts_body[None, :, 1]
    y = poses[:, None, 1] + s[:, None] * pts_body[None, :, 0] + c[:, None] * pts_body[None, :, 1]
    fx = (x - spec.origin_m[0]) / spec.resolution_m - 0.5
    fy = (y - spec.origin_m[1]) / spec.resolution_m - 0.5
    h, w = field.shape
    x0 = np.clip(np.floor(fx).astype(np.int64), 0, w - 2)
    y0 = np.clip(np.floor(fy).astype(np.int64), 0, h - 2)
    ax = np.clip(fx - x0, 0.0, 1.0)
    ay = np.clip(fy - y0, 0.0, 1.0)
    bx, by = 1 - ax, 1 - ay
    # gathers from the flat field at one index: the same values, the score 8 % sooner
    flat = field.reshape(-1)
    i = y0 * w + x0
    v = (
        flat.take(i) * bx * by
        + flat.take(i + 1) * ax * by
        + flat.take(i + w) * bx * ay
        + flat.take(i + w + 1) * ax * ay
    )
    outside = (fx < 0) | (fx > w - 1) | (fy < 0) | (fy > h - 1)
    return np.where(outside, 0.0, v).mean(axis=1)


def match_scan(
    field: np.ndarray,
    spec: GridSpec,
    guess: tuple[float, float, float],
    pts_body: np.ndarray,
    p: MatchParams = MatchParams(),
) -> tuple[tuple[float, float, float], float, bool]:
    """(pose, its score, moved): the best pose near `guess` for the scan's end points
    (pts_body (N, 2), vehicle frame, m). Not moved when too few points or no real gain.

    The score is the mean likelihood less a prior pulling toward the guess: along a
    long wall the likelihood is flat, and without the prior the pose would wander along
    it on the noise of every scan."""
    if len(pts_body) < p.min_points:
        return guess, 0.0, False
    g = np.array(guess, dtype=np.float64)

    def objective(cand: np.ndarray) -> np.ndarray:
        d = cand - g
        prior = (d[:, 0] ** 2 + d[:, 1] ** 2) / p.window_m**2 + (d[:, 2] / p.window_rad) ** 2
        return _score(field, spec, pts_body, cand) - p.prior_weight * prior

    base = float(objective(g[None])[0])
    best, best_score = g, base
    for win_m, win_rad, st_m, st_rad in (
        (p.window_m, p.window_rad, p.step_m, p.step_rad),
        (p.step_m, p.step_rad, p.step_m / 4, p.step_rad / 4),
    ):
        dx = np.arange(-win_m, win_m + 1e-9, st_m)
        da = np.arange(-win_rad, win_rad + 1e-12, st_rad)
        X, Y, A = np.meshgrid(dx, dx, da, indexing="ij")
        cand = best + np.stack([X.ravel(), Y.ravel(), A.ravel()], axis=-1)
        scores = objective(cand)
        k = int(np.argmax(scores))
        if scores[k] > best_score:
            best, best_score = cand[k], float(scores[k])
    if best_score < p.min_score or best_score < base + p.min_gain:
        return guess, base, False
    return (float(best[0]), float(best[1]), float(best[2])), best_score, True
