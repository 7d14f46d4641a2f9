"""Scores of a tracking run against ground truth, exactly as shared/specs/omni-sequence.md
defines them. Pure functions over arrays; angles in degrees as in the files."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tracking.frames import angle_between, direction_to_ray

AUC_THRESHOLDS_DEG = np.linspace(0.0, 5.0, 101)
SUCCESS_T_DEG = 1.5


@dataclass(frozen=True)
class Scores:
    frames: int
    visible_frames: int
    success_at_1_5: float
    success_auc: float
    centre_error_mean_deg: float
    centre_error_median_deg: float
    corner_error_mean_deg: float
    false_lock: float | None  # None: no frame was hidden
    recovery_s: tuple[float | None, ...]  # one per reappearance; None = never
    time_ms_median: float
    time_ms_p95: float


def _angle_deg(a_deg: np.ndarray, b_deg: np.ndarray) -> np.ndarray:
    ra = direction_to_ray(np.radians(a_deg[..., 0]), np.radians(a_deg[..., 1]))
    rb = direction_to_ray(np.radians(b_deg[..., 0]), np.radians(b_deg[..., 1]))
    return np.degrees(angle_between(ra, rb))


def score(
    tracking: np.ndarray,
    centre_deg: np.ndarray,
    corners_deg: np.ndarray,
    time_ms: np.ndarray,
    visible: np.ndarray,
    true_centre_deg: np.ndarray,
    true_corners_deg: np.ndarray,
    time_s: np.ndarray,
) -> Scores:
    """Scores over the scored frames (init frame first).

    tracking: (N,) bool, status == tracking; centre_deg (N, 2) and corners_deg (N, 4, 2)
    are the believed directions (NaN where none); visible (N,) bool after the image-bounds
    rule; time_ms (N,), the init frame's entry is left out of the statistics.
    """
    n = len(tracking)
    ok = tracking & np.all(np.isfinite(corners_deg.reshape(n, -1)), axis=1)
    safe_c = np.where(np.isfinite(centre_deg), centre_deg, 0.0)
    safe_k = np.where(np.isfinite(corners_deg), corners_deg, 0.0)
    centre_err = np.where(ok, _angle_deg(safe_c, true_centre_deg), np.inf)
    corner_err = np.where(ok, _angle_deg(safe_k, true_corners_deg).mean(axis=1), np.inf)
    vis = visible.astype(bool)
    nv = int(vis.sum())

    def success(t: float) -> float:
        return float(np.mean(corner_err[vis] <= t)) if nv else math.nan

    good = vis & ok
    hidden = ~vis
    false_lock = float(np.mean(tracking[hidden])) if hidden.any() else None
    recovery: list[float | None] = []
    for i in range(1, n):
        if vis[i] and not vis[i - 1]:
            hit = next(
                (j for j in range(i, n) if tracking[j] and corner_err[j] <= SUCCESS_T_DEG), None
            )
            recovery.append(None if hit is None else float(time_s[hit] - time_s[i]))
    tm = time_ms[1:]  # the init frame's time is left out
    tm = tm[np.isfinite(tm)]
    return Scores(
        frames=n,
        visible_frames=nv,
        success_at_1_5=success(SUCCESS_T_DEG),
        success_auc=float(np.mean([success(t) for t in AUC_THRESHOLDS_DEG])) if nv else math.nan,
        centre_error_mean_deg=float(np.mean(centre_err[good])) if good.any() else math.nan,
        centre_error_median_deg=float(np.median(centre_err[good])) if good.any() else math.nan,
        corner_error_mean_deg=float(np.mean(corner_err[good])) if good.any() else math.nan,
        false_lock=false_lock,
        recovery_s=tuple(recovery),
        time_ms_median=float(np.median(tm)) if len(tm) else math.nan,
        time_ms_p95=float(np.percentile(tm, 95)) if len(tm) else math.nan,
    )
