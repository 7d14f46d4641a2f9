"""python -m tracking.evaluate SEQ [SEQ ...] [--out RESULTS.csv]

Runs the tracker, with the app's own defaults, on sequences in the shared format and
prints the scores shared/specs/omni-sequence.md defines. Any camera.json and init.json
view a sequence brings is honoured.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

from tracking.evaluation.runner import evaluate_all
from tracking.evaluation.scores import Scores, score
from tracking.evaluation.sequence import RESULT_COLUMNS, Sequence, load_sequence
from tracking.frames import direction_to_ray
from tracking.template import LOST, TRACKING, TemplateTracker, TrackerParams
from tracking.views import ViewBank, ViewLUT


def run_tracker(seq: Sequence, params: TrackerParams | None = None, progress: bool = False):
    """Rows of RESULTS.csv (dicts), one per frame from the init frame on."""
    bank = ViewBank(
        seq.camera, width=seq.init.view.width, height=seq.init.view.height, f=seq.init.view.f
    )
    tracker = TemplateTracker(seq.camera, params or TrackerParams(), bank)
    rows = []
    n = len(seq.frame_paths)
    times = seq.truth.time_s
    for i in range(seq.init.frame, n):
        img = seq.image(i)
        t = float(times[i]) if i < len(times) else float(i)
        if i == seq.init.frame:
            st = tracker.start(img, ViewLUT.build(seq.camera, seq.init.view), seq.init.box, t)
        else:
            st = tracker.update(img, t)
        # the format knows tracking, recovering and lost; a wide search is recovering
        status = st.status if st.status in (TRACKING, LOST) else "recovering"
        row = {"frame": i, "status": status, "time_ms": f"{st.time_s * 1000:.3f}"}
        keys = RESULT_COLUMNS[2:12]
        if status == TRACKING:
            vals = [
                math.degrees(st.azimuth_rad),
                math.degrees(st.elevation_rad),
                *np.degrees(st.corners_rad).reshape(-1),
            ]
            row.update({k: f"{v:.6f}" for k, v in zip(keys, vals, strict=True)})
        else:
            row.update({k: "" for k in keys})
        rows.append(row)
        if progress:
            done = i - seq.init.frame + 1
            total = n - seq.init.frame
            bar = "#" * (30 * done // total)
            print(f"\r{seq.path.name}: [{bar:<30}] {done}/{total}", end="", file=sys.stderr)
    if progress:
        print(file=sys.stderr)
    return rows


def score_rows(seq: Sequence, rows: list[dict]) -> Scores:
    gt = seq.truth
    first = seq.init.frame
    frames = np.arange(first, len(gt.frame))
    by_frame = {int(r["frame"]): r for r in rows}
    n = len(frames)
    tracking = np.zeros(n, bool)
    centre = np.full((n, 2), np.nan)
    corners = np.full((n, 4, 2), np.nan)
    tms = np.full(n, np.nan)  # a missing row has no time
    for k, f in enumerate(frames):
        r = by_frame.get(int(f))
        if r is None:
            continue  # a missing row counts as not tracking
        tms[k] = float(r.get("time_ms") or 0.0)
        if r["status"] == TRACKING and r["azimuth_deg"] != "":
            tracking[k] = True
            centre[k] = [float(r["azimuth_deg"]), float(r["elevation_deg"])]
            corners[k] = np.array([float(r[c]) for c in RESULT_COLUMNS[4:12]]).reshape(4, 2)
    true_c = gt.centre_deg[frames]
    rays = direction_to_ray(np.radians(true_c[:, 0]), np.radians(true_c[:, 1]))
    visible = gt.visible[frames] & np.asarray(seq.camera.imaged(rays))
    return score(
        tracking, centre, corners, tms, visible, true_c, gt.corners_deg[frames], gt.time_s[frames]
    )


def write_rows(path: Path, rows: list[dict]) -> None:
    with Path(path).open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=RESULT_COLUMNS)
        w.writeheader()
        w.writerows(rows)


def _fmt(v) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else f"{v:.3f}"
    return str(v)


def summary_table(results: list[tuple[str, Scores]]) -> str:
    head = [
        "sequence",
        "frames",
        "visible",
        "success@1.5",
        "AUC 0-5",
        "centre err (deg)",
        "corner err (deg)",
        "false lock",
        "recovery (s)",
        "ms median",
        "ms p95",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, s in results:
        rec = ", ".join("never" if r is None else f"{r:.2f}" for r in s.recovery_s) or "—"
        cells = [
            name,
            s.frames,
            s.visible_frames,
            s.success_at_1_5,
            s.success_auc,
            s.centre_error_mean_deg,
            s.corner_error_mean_deg,
            s.false_lock,
            rec,
            s.time_ms_median,
            s.time_ms_p95,
        ]
        lines.append("| " + " | ".join(_fmt(c) for c in cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tracking.evaluate", description=__doc__)
    ap.add_argument("sequences", nargs="+", help="sequence folders")
    ap.add_argument("--out", help="RESULTS.csv (with several sequences: a folder)")
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    a = ap.parse_args(argv)

    def evaluate(path: str):
        seq = load_sequence(path)
        rows = run_tracker(seq, progress=not a.quiet)
        return seq.path.name, score_rows(seq, rows), lambda out: write_rows(out, rows)

    return evaluate_all("evaluate", a.sequences, a.out, evaluate, summary_table)


if __name__ == "__main__":
    sys.exit(main())
