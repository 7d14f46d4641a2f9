"""python -m tests.bench.arm_eval (make arm): the arm monitor's figures.

The simulated three-joint arm seen by the fixed camera (drivers/sim/arm.py) through
random smooth trajectories; the true joint angles are the ground truth. Prints:
- accuracy on the seed's 20-frame case (initial estimate given, as in the seed, and
  found by the automatic initialisation) and on a 1000-frame run (drift: first against
  last 100 frames), per joint RMS / mean / max error, end-effector error, lines matched;
- time per frame split into rendering, line extraction, matching, LM and the filter;
- envelope monitoring: trajectories that leave the envelope (is every exit detected,
  and how many frames late) and trajectories that stay inside (false alarms);
- both scenario splits (drivers/sim/arm_record.py: TUNE, and HELD_OUT which the tracker
  was never tuned on) recorded in the shared format and scored by the evaluator
  (python -m tracking.arm_evaluate), exactly as an outside sequence would be.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from app.monitor.envelope import Envelope, EnvelopeMonitor
from drivers.sim.arm import arm_rig
from tracking.arm.model import end_effector_m, load_arm_model
from tracking.arm.tracker import ArmTracker

FPS = 30.0


def run(
    model, seed: int, frames: int, hand_start: bool, excursions: int = 0, machine: bool = False
):
    """Track one trajectory; per-frame records (truth, estimate, timings, fault)."""
    env = Envelope.from_model(model)
    # the plan keeps 3 degrees and 3 cm inside the envelope; only excursions leave it;
    # the tracker sees through the camera calibrated on the table's chessboard
    rig = arm_rig(
        model,
        seed,
        frames / FPS,
        excursions,
        inside=lambda q: env.contains(model, q, math.radians(3), 0.03),
    )
    arm, camera = rig.arm, rig.camera
    tracker = ArmTracker(model, camera)
    monitor = EnvelopeMonitor(model, machine=arm if machine else None)
    out = []
    for i in range(frames):
        t = i / FPS
        t0 = time.perf_counter()
        img, q = rig.frame(t)
        render_ms = (time.perf_counter() - t0) * 1e3
        start = None
        if i == 0 and hand_start:  # the seed's initial estimate, given by hand: a few degrees off
            start = q + np.radians(rig.rng.uniform(-3, 3, model.dof))
        t1 = time.perf_counter()
        est = tracker.step(img, t, initial_rad=start)
        track_ms = (time.perf_counter() - t1) * 1e3
        event = monitor.observe(t, est)
        if event is not None and machine:
            tracker.machine_stopped()
        out.append(
            dict(
                q=q,
                est=est,
                render_ms=render_ms,
                track_ms=track_ms,
                fault=event,
                # the trajectory's own state: after a stop the arm is held, not the plan
                outside=bool(monitor.envelope.violations(model, arm.trajectory.at(t))),
            )
        )
    return out, tracker


def accuracy_rows(model, label: str, recs) -> list[str]:
    """Errors over every frame (an untrusted frame reports the filter's prediction) and
    over the frames the tracker trusted (the ones the monitor acts on)."""
    err = np.degrees(np.array([r["est"].joints_rad - r["q"] for r in recs]))
    trusted = np.array([r["est"].consistent for r in recs])
    ee = 100 * np.array(
        [
            np.linalg.norm(
                end_effector_m(model, r["est"].joints_rad) - end_effector_m(model, r["q"])
            )
            for r in recs
        ]
    )

    def rms(x):
        return math.sqrt((x**2).mean()) if len(x) else float("nan")

    rows = []
    for k, j in enumerate(model.joints):
        e = err[:, k]
        rows.append(
            f"| {label} | {j.name} (°) | {rms(e):.3f} | {rms(e[trusted]):.3f} |"
            f" {np.abs(e).mean():.3f} | {np.abs(e).max():.2f} |"
        )
    rows.append(
        f"| {label} | end effector (cm) | {rms(ee):.2f} | {rms(ee[trusted]):.2f} |"
        f" {ee.mean():.2f} | {ee.max():.2f} |"
    )
    matched = np.mean([r["est"].matched for r in recs])
    um = np.mean([r["est"].unmatched_model for r in recs])
    ud = np.mean([r["est"].unmatched_data for r in recs])
    rows.append(
        f"| {label} | trusted frames {trusted.mean():.1%}; lines matched {matched:.1f},"
        f" unmatched model {um:.1f}, unmatched data {ud:.1f} | | | | |"
    )
    return rows


TIMED = ("extraction", "matching", "lm", "edges", "verification", "filter")


def timing_rows(label: str, recs) -> list[str]:
    med = {k: statistics.median(r["est"].timings_ms.get(k, 0.0) for r in recs[1:]) for k in TIMED}
    total = statistics.median(r["track_ms"] for r in recs[1:])
    p95 = float(np.percentile([r["track_ms"] for r in recs[1:]], 95))
    render = statistics.median(r["render_ms"] for r in recs)
    parts = " | ".join(f"{med[k]:.1f}" for k in TIMED)
    return [f"| {label} | {render:.1f} | {parts} | {total:.1f} / {p95:.1f} | {1000 / total:.0f} |"]


def splits_rows(frames: int, seed: int) -> list[str]:
    """Each scenario of both splits, recorded and run through the evaluator."""
    import tempfile

    from drivers.sim.arm_record import HELD_OUT, TUNE, record_arm
    from tracking.arm.sequence import load_arm_sequence
    from tracking.arm_evaluate import run_arm_tracker, score_rows, summary_table

    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for split, names in (("tune", TUNE), ("held out", HELD_OUT)):
            results = []
            for name in names:
                seq = load_arm_sequence(
                    record_arm(f"{tmp}/{name}", frames=frames, seed=seed, scenario=name)
                )
                results.append((f"{split}: {name}", score_rows(seq, run_arm_tracker(seq))))
            out.append(summary_table(results))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--long", type=int, default=1000, help="frames of the drift run")
    ap.add_argument("--runs", type=int, default=10, help="trajectories per envelope case")
    ap.add_argument("--split-frames", type=int, default=300, help="frames per scenario")
    args = ap.parse_args(argv)
    model = load_arm_model()

    print("Both scenario splits through the evaluator (300 frames each, automatic start)\n")
    for table in splits_rows(args.split_frames, seed=3):
        print(table)
        print()

    print("Accuracy (degrees; end effector in cm; the true angles are the simulator's)\n")
    print("| case | joint | RMS, all frames | RMS, trusted frames | mean abs | max abs |")
    print("|---|---|---|---|---|---|")
    timing = []
    for label, seed, n, hand in (
        ("20 frames, start by hand", 11, 20, True),
        ("20 frames, automatic start", 11, 20, False),
        (f"{args.long} frames, automatic start", 12, args.long, False),
    ):
        recs, tracker = run(model, seed, n, hand)
        for row in accuracy_rows(model, label, recs):
            print(row)
        if n >= 100:
            err = np.degrees(np.array([r["est"].joints_rad - r["q"] for r in recs]))
            first = math.sqrt((err[:100] ** 2).mean())
            last = math.sqrt((err[-100:] ** 2).mean())
            print(
                f"| {label} | drift: RMS of the first / last 100 frames (°) | {first:.3f} |"
                f" {last:.3f} | re-acquisitions: {tracker.reacquisitions} | |"
            )
        timing += timing_rows(label, recs)
    print("\nTime per frame (ms, median; one core, 640x480)\n")
    print(
        "| case | rendering | line extraction | matching | LM | edge refinement |"
        " verification | filter | tracking p50 / p95 | Hz (p50) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for row in timing:
        print(row)

    print("\nEnvelope monitoring (30 frames/s; the machine stops on a fault)\n")
    print(
        "| case | runs | exits | caught within a frame | caught later | missed |"
        " frames from the exit: min / mean / max | false alarms | stops for a lost view |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    late, exits, prompt, later, missed, false_alarms, blind = [], 0, 0, 0, 0, 0, 0
    for r in range(args.runs):
        recs, _ = run(model, 100 + r, 240, False, excursions=1, machine=True)
        first_out = next((i for i, x in enumerate(recs) if x["outside"]), None)
        events = [(i, x["fault"].kind) for i, x in enumerate(recs) if x["fault"] is not None]
        blind += sum(1 for _, kind in events if kind == "blind")
        envelope = [i for i, kind in events if kind == "envelope"]
        if first_out is None:
            false_alarms += len(envelope)
            continue
        exits += 1
        early = [i for i in envelope if i < first_out - 1]  # raised while well inside
        false_alarms += len(early)
        caught = [i for i in envelope if i >= first_out - 1]
        if not caught:
            missed += 1
            continue
        late.append(caught[0] - first_out)
        prompt += late[-1] <= 1
        later += late[-1] > 1
    spread = f"{min(late)} / {np.mean(late):.2f} / {max(late)}" if late else "n/a"
    print(
        f"| leaving the envelope | {args.runs} | {exits} | {prompt} | {later} | {missed} |"
        f" {spread} | {false_alarms} | {blind} |"
    )
    fa = blind = frames = 0
    for r in range(args.runs):
        recs, _ = run(model, 200 + r, 240, False, excursions=0, machine=True)
        frames += len(recs)
        fa += sum(1 for x in recs if x["fault"] is not None and x["fault"].kind == "envelope")
        blind += sum(1 for x in recs if x["fault"] is not None and x["fault"].kind == "blind")
    print(
        f"| staying inside | {args.runs} | 0 | - | - | - | - | {fa} in {frames} frames | {blind} |"
    )
    env = Envelope.from_model(model)
    print(
        "\nEnvelope: joints "
        + ", ".join(
            f"{j.name} [{math.degrees(a):.0f}°, {math.degrees(b):.0f}°]"
            for j, (a, b) in zip(model.joints, env.joint_limits_rad, strict=True)
        )
        + f"; end effector inside {env.keep_in_lo_m.tolist()} .. {env.keep_in_hi_m.tolist()} m"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
