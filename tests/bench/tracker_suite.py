"""The tracker evaluation over the scenario suite, with OpenCV's trackers side by side.

    python -m tests.bench.tracker_suite [--split tune|held_out|both] [--out out/suite]
                                        [--fresh] [--no-peers] [--scenarios NAME ...]

Records each scenario (once; --fresh to redo) into the shared sequence format, runs our
tracker with the app's defaults (and again without its drift correction), the same
pipeline with cv2.findTransformECC as the aligner, and (in .venv-peers, the contrib
build) CSRT, KCF and MIL on the panorama.
Prints Markdown tables, one set per split; scores as shared/specs/omni-sequence.md
defines them. TUNE is what the tracker was developed on; HELD_OUT
(static/scenarios/held_out) was never tuned on, and a gap between the two is a defect.
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
import subprocess
import sys
from pathlib import Path

from drivers.sim.record import record
from tracking.evaluate import run_tracker, score_rows
from tracking.evaluation.sequence import load_sequence
from tracking.template import TrackerParams

ROOT = Path(__file__).resolve().parents[2]
TUNE = [
    "smooth_approach",
    "long_approach",
    "rough_terrain",
    "point_turn",
    "occlusion",
    "blooming",
    "lighting",
    "curb_drop",
    "occlusion_approach",
    "twin_approach",
    "twin_long_occlusion",
    "occlusion_turn",
    "yaw_steps",
    "close_range",
    "quad_bank_yaw",
    "quad_weave_occluded",
    "pole_linger",
    "cart_weave_astronaut",
    "quad_van_coffee",
    "turn_blur_camera",
    "bloom_halo_chelsea",
    "text_noise_weave",
    "pole_weave_camera",
    "turn_approach_rocket",
    "pole_turn_coffee",
    "van_turn_astronaut",
    "pole_weave_rocket",
    "quad_pole_rocket",
    "s_curve_coffee",
    "s_curve_astronaut",
    "noise_gain_chelsea",
    "quad_head_on_chelsea",
    "quad_close_coffee",
    "blur_weave_rocket",
    "pole_turn_astronaut",
    "pole_turn_wide_astronaut",
    "turn_blur_coffee",
    "turn_blur_astronaut",
    "turn_blur_chelsea",
    "quad_hidden_coffee",
    "pole_turn_rocket",
    "blur_pole_weave_camera",
    "blur_van_turn_coffee",
]
HELD_OUT_DIR = ROOT / "static" / "scenarios" / "held_out"
HELD_OUT = sorted(p.stem for p in HELD_OUT_DIR.glob("*.json"))
PEERS = ["CSRT", "KCF", "MIL"]
NO_DRIFT = "ours, no drift correction"
PEER_PYTHON = ROOT / ".venv-peers" / "bin" / "python"


def f3(v) -> str:
    if v is None:
        return "n/a"
    return "nan" if isinstance(v, float) and math.isnan(v) else f"{v:.3f}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--split", choices=["tune", "held_out", "both"], default="both")
    ap.add_argument("--out", default=str(ROOT / "out" / "suite"))
    ap.add_argument("--fresh", action="store_true")
    ap.add_argument("--no-peers", action="store_true")
    ap.add_argument(
        "--reuse-peers",
        action="store_true",
        help="take the peers' tracks from an earlier run where they are newer than the "
        "sequence (their times are then that run's)",
    )
    ap.add_argument(
        "--scenarios", nargs="+", metavar="NAME", help="only these scenarios (of the split)"
    )
    a = ap.parse_args(argv)
    splits = {"tune": [("TUNE", TUNE, None)], "held_out": [("HELD_OUT", HELD_OUT, HELD_OUT_DIR)]}
    splits["both"] = splits["tune"] + splits["held_out"]
    if a.scenarios:
        unknown = sorted(set(a.scenarios) - {n for _, names, _ in splits[a.split] for n in names})
        if unknown:
            ap.error(f"not scenarios of the split {a.split}: {', '.join(unknown)}")
    for title, names, folder in splits[a.split]:
        if a.scenarios:
            names = [n for n in names if n in a.scenarios]
            if not names:
                continue
        results = evaluate_split(names, folder, Path(a.out), a.fresh, a.no_peers, a.reuse_peers)
        print(f"\n### {title}\n")
        report(results)
    return 0


def evaluate_split(
    names, folder, out: Path, fresh: bool, no_peers: bool, reuse_peers: bool = False
) -> dict:
    results = {}
    for name in names:
        seq_dir = out / name
        if fresh or not (seq_dir / "groundtruth.csv").exists():
            record(name if folder is None else folder / f"{name}.json", seq_dir, progress=False)
        seq = load_sequence(seq_dir)
        r = {
            "ours": score_rows(seq, run_tracker(seq)),
            "ECC": score_rows(seq, run_tracker(seq, TrackerParams(aligner="ecc"))),
            # what the drift correction of the designated box is worth (an ablation)
            NO_DRIFT: score_rows(seq, run_tracker(seq, TrackerParams(correct_drift=False))),
        }
        if not no_peers and PEER_PYTHON.exists():
            peer_out = out / "_peers" / name
            if not (reuse_peers and _peers_newer(peer_out, seq_dir)):
                subprocess.run(
                    [str(PEER_PYTHON), "-m", "tests.bench.peers", str(seq_dir), str(peer_out)],
                    check=True,
                    cwd=ROOT,
                    env={"PYTHONPATH": str(ROOT)},
                )
            for p in PEERS:
                with (peer_out / f"{p}.csv").open(newline="") as f:
                    r[p] = score_rows(seq, list(csv.DictReader(f)))
        results[name] = r
        print(f"evaluated {name}", file=sys.stderr)
    return results


def _peers_newer(peer_out: Path, seq_dir: Path) -> bool:
    """Whether every peer's track in peer_out was made after the sequence was recorded."""
    recorded = (seq_dir / "groundtruth.csv").stat().st_mtime
    tracks = [peer_out / f"{p}.csv" for p in PEERS]
    return all(t.exists() and t.stat().st_mtime > recorded for t in tracks)


def report(results: dict) -> None:
    cols = ["ours", NO_DRIFT, "ECC"] + [p for p in PEERS if p in next(iter(results.values()))]
    print("Success at 1.5 deg / AUC 0-5 deg (higher is better)\n")
    print("| scenario | " + " | ".join(cols) + " | AUC ours / best OpenCV peer |")
    print("|---" * (len(cols) + 2) + "|")
    sums = {c: 0.0 for c in cols}
    for name, r in results.items():
        peers = [r[p].success_auc for p in PEERS if p in r]
        ratio = r["ours"].success_auc / max(peers) if peers and max(peers) > 0 else math.nan
        cells = [f"{f3(r[c].success_at_1_5)} / {f3(r[c].success_auc)}" for c in cols]
        print(f"| {name} | " + " | ".join(cells) + f" | {f3(ratio)} |")
        for c in cols:
            sums[c] += r[c].success_auc
    n = len(results)
    peer_means = [sums[p] / n for p in PEERS if p in sums]
    best = max(peer_means) if peer_means else math.nan
    print(
        "| **suite mean AUC** | "
        + " | ".join(f3(sums[c] / n) for c in cols)
        + f" | **{f3(sums['ours'] / n / best) if peer_means else 'n/a'}** |"
    )
    print(
        "\nLoss handling and time (ours; time per frame for every tracker, ms median; ours'"
        " 95th percentile too)\n"
    )
    print(
        "| scenario | false lock | recovery (s) | ours ms | ours p95 ms | "
        + " | ".join(f"{c} ms" for c in cols[1:])
        + " |"
    )
    print("|---" * (len(cols) + 4) + "|")
    for name, r in results.items():
        o = r["ours"]
        rec = ", ".join("never" if x is None else f"{x:.2f}" for x in o.recovery_s) or "—"
        print(
            f"| {name} | {f3(o.false_lock)} | {rec} | {o.time_ms_median:.2f} | "
            f"{o.time_ms_p95:.2f} | "
            + " | ".join(f"{r[c].time_ms_median:.2f}" for c in cols[1:])
            + " |"
        )
    print("\n" + time_summary(results))


def time_summary(results: dict) -> str:
    """Ours against the time goals (median <= 1 ms, p95 <= 5 ms a frame, scenario by
    scenario) and against the peers timed on the same frames: the median over scenarios
    of ours' time over the peer's."""
    ours = [r["ours"] for r in results.values()]
    n = len(ours)
    line = (
        f"Time, ours: median <= 1 ms on {sum(o.time_ms_median <= 1.0 for o in ours)} of {n}"
        f" scenarios, p95 <= 5 ms on {sum(o.time_ms_p95 <= 5.0 for o in ours)} of {n}"
    )
    for p in ("CSRT", "KCF"):
        ratios = [
            r["ours"].time_ms_median / r[p].time_ms_median
            for r in results.values()
            if p in r and r[p].time_ms_median > 0
        ]
        if ratios:
            faster = sum(x < 1.0 for x in ratios)
            line += (
                f"; ours / {p} at the median scenario {statistics.median(ratios):.3f}"
                f" (faster on {faster} of {len(ratios)})"
            )
    return line


if __name__ == "__main__":
    sys.exit(main())
