"""python -m tracking.arm_evaluate SEQ [SEQ ...] --out RESULTS.csv [--start-by-hand]

Runs the arm monitor's tracker, with its own defaults, on watched-arm sequences in the
shared format (shared/specs/arm-sequence.md): the arm and the installation from the
sequence, the camera's pose from the board in frame 0, then frame by frame (automatic
start, or init.json's angles with --start-by-hand). Writes RESULTS.csv and prints the
scores the format defines.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from pathlib import Path

import numpy as np

from tracking.arm.install import Undistorter, calibrate
from tracking.arm.sequence import ArmSequence, load_arm_sequence
from tracking.arm.tracker import ArmTracker
from tracking.errors import CalibrationError, SequenceError
from tracking.evaluation.arm_scores import LOST, TRACKING, UNTRUSTED, ArmScores, score_arm
from tracking.evaluation.runner import evaluate_all


def run_arm_tracker(seq: ArmSequence, start_by_hand: bool = False) -> list[dict]:
    """RESULTS.csv rows (dicts), one per tracked frame."""
    if start_by_hand and seq.init_deg is None:
        raise SequenceError(f"{seq.path}: --start-by-hand needs init.json")
    undistort = Undistorter(seq.install)
    try:
        camera = calibrate(seq.install, undistort, undistort(seq.image(0)))
    except CalibrationError as exc:
        b = seq.install.board
        raise SequenceError(
            f"{seq.frame_paths[0]}: no {b.inner[0]}x{b.inner[1]} board (install.json's,"
            f" inner corners, {b.square_m * 1000:.0f} mm squares) found: {exc}"
        ) from exc
    tracker = ArmTracker(seq.arm, camera)
    first = seq.init_frame if start_by_hand else 0
    rows = []
    names = [f"joint{k}_deg" for k in range(seq.arm.dof)]
    for i in range(first, len(seq.frame_paths)):
        img = undistort(seq.image(i))
        start = np.radians(seq.init_deg) if start_by_hand and i == first else None
        t0 = time.perf_counter()
        est = tracker.step(img, float(seq.time_s[i]), initial_rad=start)
        dt = (time.perf_counter() - t0) * 1e3
        if est.consistent:
            status = TRACKING
        elif tracker.filter is not None:
            status = UNTRUSTED  # the filter's prediction, not vouched for
        else:
            status = LOST  # searching: the held angles are not an estimate of now
        row = {"frame": i, "status": status}
        for k, n in enumerate(names):
            row[n] = "" if status == LOST else f"{math.degrees(est.joints_rad[k]):.6f}"
        row["time_ms"] = f"{dt:.3f}"
        rows.append(row)
    return rows


def score_rows(seq: ArmSequence, rows: list[dict]) -> ArmScores:
    n, dof = len(seq.frame_paths), seq.arm.dof
    status = [LOST] * n
    est = np.full((n, dof), np.nan)
    times = np.full(n, np.nan)
    for r in rows:
        i = int(r["frame"])
        if not 0 <= i < n:
            continue
        status[i] = r["status"]
        if r["status"] != LOST:
            est[i] = [float(r[f"joint{k}_deg"]) for k in range(dof)]
        times[i] = float(r["time_ms"]) if r.get("time_ms") not in (None, "") else np.nan
    return score_arm(status, est, seq.truth_deg, times)


def write_rows(path: Path, rows: list[dict], dof: int) -> None:
    cols = ["frame", "status", *[f"joint{k}_deg" for k in range(dof)], "time_ms"]
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)


def summary_table(results: list[tuple[str, ArmScores]]) -> str:
    lines = [
        "| sequence | frames | RMS tracking (°, per joint) | RMS tracking + untrusted"
        " | coverage | success@1° | AUC 0-5 | false trust | drift first / last 10 % (°)"
        " | ms median / p95 |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, s in results:
        rms = " / ".join(f"{v:.3f}" for v in s.rms_tracking_deg)
        rms2 = " / ".join(f"{v:.3f}" for v in s.rms_estimated_deg)
        lines.append(
            f"| {name} | {s.frames} | {rms} | {rms2} | {s.coverage:.3f} |"
            f" {s.success_at[1.0]:.3f} | {s.auc:.3f} | {s.false_trust:.3f} |"
            f" {s.drift_first_deg:.3f} / {s.drift_last_deg:.3f} |"
            f" {s.time_ms_median:.1f} / {s.time_ms_p95:.1f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tracking.arm_evaluate", description=__doc__)
    ap.add_argument("sequences", nargs="+", help="arm sequence folders")
    ap.add_argument("--out", help="RESULTS.csv (with several sequences: a folder)")
    ap.add_argument("--start-by-hand", action="store_true", help="start from init.json")
    a = ap.parse_args(argv)

    def evaluate(path: str):
        seq = load_arm_sequence(path)
        rows = run_arm_tracker(seq, a.start_by_hand)
        scores = score_rows(seq, rows)
        return seq.path.name, scores, lambda out: write_rows(out, rows, seq.arm.dof)

    return evaluate_all("arm_evaluate", a.sequences, a.out, evaluate, summary_table)


if __name__ == "__main__":
    sys.exit(main())
