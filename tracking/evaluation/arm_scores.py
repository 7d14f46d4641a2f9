"""Scores of an arm-tracking run against ground truth, exactly as
shared/specs/arm-sequence.md defines them. Pure functions over arrays, degrees."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

AUC_THRESHOLDS_DEG = np.round(np.arange(0.0, 5.0 + 1e-9, 0.05), 10)
FALSE_TRUST_DEG = 5.0
TRACKING, UNTRUSTED, LOST = "tracking", "untrusted", "lost"


@dataclass(frozen=True)
class ArmScores:
    frames: int
    rms_tracking_deg: tuple[float, ...]  # per joint, over `tracking` frames
    rms_estimated_deg: tuple[float, ...]  # per joint, over `tracking` + `untrusted`
    coverage: float  # the share of frames `tracking`
    success_at: dict[float, float]  # T (deg) -> share tracking with max error <= T
    auc: float
    false_trust: float  # of `tracking` frames, the share with max error > 5 deg
    drift_first_deg: float  # RMS of the max joint error, first 10 % of the frames
    drift_last_deg: float  # ... and the last 10 %
    time_ms_median: float
    time_ms_p95: float


def joint_errors_deg(est_deg: np.ndarray, truth_deg: np.ndarray) -> np.ndarray:
    """|estimate - truth| per joint, wrapped to [0, 180] (NaN where no estimate)."""
    d = np.abs((est_deg - truth_deg + 180.0) % 360.0 - 180.0)
    return d


def score_arm(
    status: list[str], est_deg: np.ndarray, truth_deg: np.ndarray, time_ms: np.ndarray
) -> ArmScores:
    """Scores over every frame (status and estimates (N, J), NaN rows for lost frames)."""
    n = len(status)
    st = np.array(status)
    err = joint_errors_deg(est_deg, truth_deg)
    worst = np.max(err, axis=1)  # NaN for a lost frame
    trk = st == TRACKING
    est = (st == TRACKING) | (st == UNTRUSTED)

    def rms(sel) -> tuple[float, ...]:
        if not sel.any():
            return tuple(math.nan for _ in range(err.shape[1]))
        return tuple(float(v) for v in np.sqrt(np.mean(err[sel] ** 2, axis=0)))

    success = {
        float(T): float(np.mean(trk & (np.nan_to_num(worst, nan=np.inf) <= T + 1e-12)))
        for T in AUC_THRESHOLDS_DEG
    }
    k = max(1, int(round(0.1 * n)))

    def drift(sel_worst) -> float:
        v = sel_worst[np.isfinite(sel_worst)]
        return float(np.sqrt(np.mean(v**2))) if len(v) else math.nan

    t = time_ms[np.isfinite(time_ms)]
    return ArmScores(
        frames=n,
        rms_tracking_deg=rms(trk),
        rms_estimated_deg=rms(est),
        coverage=float(trk.mean()) if n else math.nan,
        success_at=success,
        auc=float(np.mean(list(success.values()))),
        false_trust=float(np.mean(worst[trk] > FALSE_TRUST_DEG)) if trk.any() else 0.0,
        drift_first_deg=drift(worst[:k]),
        drift_last_deg=drift(worst[-k:]),
        time_ms_median=float(np.median(t)) if len(t) else math.nan,
        time_ms_p95=float(np.percentile(t, 95)) if len(t) else math.nan,
    )
