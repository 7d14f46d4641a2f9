"""Tracker benchmarks (make bench): cycle time against template size split into view
generation, search and affine iterations (the paper's Figure 13, on this machine), tracks
per second with several templates, and the wide search's time per 20 deg sector.

OpenCV is pinned to one thread; frames come from a recorded approach.
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from drivers.sim.record import record
from tracking.evaluation.sequence import load_sequence
from tracking.template import WIDE_SEARCH, TemplateTracker, TrackerGroup, TrackerParams
from tracking.template.wide_search import SWEEP_FRAMES
from tracking.views import ViewBank, ViewLUT

REPEATS = 5
SIZES = (20, 40, 60, 80, 100)  # boxes, px (each at 40 x 40 samples and at its own size)
GROUPS = (1, 4, 8)  # templates on the same frames
ROOT = Path(__file__).resolve().parents[2]
PEER_PYTHON = ROOT / ".venv-peers" / "bin" / "python"


def frames(seq, n=90):
    return [(seq.image(i), float(seq.truth.time_s[i])) for i in range(min(n, len(seq.frame_paths)))]


def peer_line(seq_dir: Path, ours_ms: float) -> None:
    """OpenCV's trackers on the same frames, timed right after ours (in the peer venv, the
    contrib build): this VM's speed drifts by up to 2x, so the goal (0.5 ms, set when
    KCF took about 2 ms here) is read as a ratio measured in the same run."""
    if not PEER_PYTHON.exists():
        print("\n(no .venv-peers: `make eval` builds it; the peers' times are skipped)")
        return
    out = seq_dir.parent / "peers"
    subprocess.run(
        [str(PEER_PYTHON), "-m", "tests.bench.peers", str(seq_dir), str(out)],
        check=True,
        cwd=ROOT,
        env={"PYTHONPATH": str(ROOT)},
    )
    times = {}
    for name in ("KCF", "CSRT"):
        with (out / f"{name}.csv").open(newline="") as f:
            times[name] = statistics.median(
                float(r["time_ms"]) for r in list(csv.DictReader(f))[1:]
            )
    kcf, csrt = times["KCF"], times["CSRT"]
    print(
        f"\nSame frames, just after: KCF {kcf:.2f} ms, CSRT {csrt:.2f} ms per frame on the"
        f" panorama; the 40x40 cycle is {ours_ms / kcf:.3f} of KCF's (the goal, 0.5 ms when"
        f" KCF took about 2 ms: 0.25) and {ours_ms / csrt:.3f} of CSRT's (16 ms: 0.031)"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--quick", action="store_true", help="a few frames of each, no peers (a smoke test)"
    )
    quick = ap.parse_args(argv).quick
    repeats, sizes, groups = (1, (20, 40), (1, 4)) if quick else (REPEATS, SIZES, GROUPS)
    cv2.setNumThreads(1)
    tmp = Path(tempfile.mkdtemp())
    seq_dir = record(
        "smooth_approach", tmp / "sa", duration_s=2.0 if quick else 6.0, progress=False
    )
    seq = load_sequence(seq_dir)
    imgs = frames(seq, 20 if quick else 90)
    bank = ViewBank(seq.camera)
    lut = ViewLUT.build(seq.camera, seq.init.view)
    x, y, w, h = seq.init.box
    cx, cy = x + w / 2, y + h / 2
    print(
        f"Cycle time against template size (ms, median over {repeats} passes of"
        f" {len(imgs)} frames; one core)\n"
    )
    print("| box (px) | samples | view | search | affine | total |")
    print("|---|---|---|---|---|---|")
    for size in sizes:
        for cap in sorted({40, size}):
            if cap > size:
                continue
            ph, tot = [], []
            for _ in range(repeats):  # the same frames again: the VM's drift averages out
                t = TemplateTracker(seq.camera, TrackerParams(template_px=cap), bank)
                t.start(imgs[0][0], lut, (cx - size / 2, cy - size / 2, size, size), imgs[0][1])
                for img, ts in imgs[1:]:
                    st = t.update(img, ts)
                    ph.append(st.phase_s)
                    tot.append(st.time_s)
            m = np.median(np.array(ph), axis=0) * 1000
            if size == 40 and cap == 40:
                cycle_40 = statistics.median(tot) * 1000
            print(
                f"| {size} | {t.n[0]}x{t.n[1]} | {m[0]:.3f} | {m[1]:.3f} | {m[2]:.3f} |"
                f" {statistics.median(tot) * 1000:.3f} |"
            )
    if not quick:
        peer_line(seq_dir, cycle_40)
    print("\nSeveral templates on the same frames (TrackerGroup)\n")
    print("| templates | ms per frame (median) | tracks per second | share tracking |")
    print("|---|---|---|---|")
    # the poster and patches of the brick facade around it
    offsets = [(0, 0), (-45, 0), (45, 0), (-45, -25), (45, -25), (0, -30), (-90, -10), (90, -10)]
    for n in groups:
        trackers = []
        for dx, dy in offsets[:n]:
            t = TemplateTracker(seq.camera, TrackerParams(), bank)
            t.start(imgs[0][0], lut, (cx + dx - 20, cy + dy - 20, 40, 40), imgs[0][1])
            trackers.append(t)
        group = TrackerGroup(trackers)
        times, tracked = [], []
        for img, ts in imgs[1:]:
            t0 = time.perf_counter()
            states = group.update(img, ts)
            times.append(time.perf_counter() - t0)
            tracked.append(np.mean([s.tracking for s in states]))
        med = statistics.median(times)
        print(f"| {n} | {med * 1000:.2f} | {n / med:.0f} | {np.mean(tracked):.2f} |")
    # wide search: knock the track away and time the 360 deg sweep
    t = TemplateTracker(seq.camera, TrackerParams(), bank)
    t.start(imgs[0][0], lut, seq.init.box, imgs[0][1])
    # the first sweep builds each sector's tables the first time it searches it
    # (tracking/template/wide_search.py): its SWEEP_FRAMES frames, one table set
    tables = t._new_wide_search(imgs[1][1])
    first = []
    for img, ts in imgs[1 : 1 + SWEEP_FRAMES]:
        t.status, t._wide = WIDE_SEARCH, tables
        t0 = time.perf_counter()
        t._wide_search(img, ts, None, t0)
        first.append(time.perf_counter() - t0)
    # later sweeps, on the tables made: a sweep that finds the target drops them, so
    # they are put back each frame
    sweeps = []
    for img, ts in imgs[1 + SWEEP_FRAMES : (5 if quick else 11) + SWEEP_FRAMES]:
        t.status, t._wide = WIDE_SEARCH, tables
        t0 = time.perf_counter()
        t._wide_search(img, ts, None, t0)
        sweeps.append(time.perf_counter() - t0)
    k = int(round(360 / t.params.wide_sector_deg))
    per_frame = 1 + math.ceil((k - 1) / SWEEP_FRAMES)  # the start's sector and a third
    frame_ms = statistics.median(sweeps) * 1000
    built = ", ".join(f"{x * 1000:.1f}" for x in first)
    print(
        f"\nWide search: {k} sectors of {t.params.wide_sector_deg:.0f} deg; the first sweep's "
        f"frames (each building its sectors' tables) {built} ms; later frames {frame_ms:.1f} ms "
        f"({per_frame} sectors each; the whole sweep in {SWEEP_FRAMES} frames, "
        f"{SWEEP_FRAMES * frame_ms:.1f} ms) (the paper: ~100 ms per 20 deg; goal <= 30 ms)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
