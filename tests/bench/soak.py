"""python -m tests.bench.soak [--minutes 60] (make soak): the console on the simulator,
realtime, for a long time: the control loop with its page server up and a recorder on,
a target designated again and again, the E-stop pressed and released now and then.
Prints memory (RSS) and cycle statistics over time; exits 1 if memory grows, cycles are
missed, records are dropped or the UI errs (tests/app/test_soak.py runs it for two
minutes, its camera at 10 Hz). It also prints the CPU the console took and the CPU the
simulator took (a figure, no bar)."""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from app.console.page import OperatorUI
from app.recording.recorder import SessionRecorder
from app.session.control import ControlGate
from app.session.intents import Cancel, Designate, EStop, Heartbeat, Resume, TakeControl
from app.session.link import LocalLink
from app.session.session import Session
from drivers import open_vehicle

SOAK_OPERATOR = "soak"
MAX_GROWTH_MB = 30.0  # after the warm-up
MIN_CYCLE_SHARE = 0.95  # of the camera's frames


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def soak(
    seconds: float, warmup_s: float = 20.0, report=print, rate_hz: float | None = None
) -> dict:
    """Run the console for `seconds`, the camera at `rate_hz` (the scenario's, 15 Hz, by
    default); returns the figures (and prints a line a minute). The simulator renders on
    the loop's thread, so its CPU time (camera_cpu) is counted apart from the console's:
    on a slow host its render alone took 22-68 % of a core at 15 Hz."""
    option = "" if rate_hz is None else f"&rate_hz={rate_hz:g}"
    vehicle = open_vehicle(f"sim://skid-steer?scenario=street&realtime=1{option}")
    # the soak itself is the operator in control (no page connects): it feeds the
    # deadman once a second, as a page's heartbeat would
    gate = ControlGate(deadman_s=2.0)
    session = Session(vehicle, vehicle.camera, speed_limit_m_s=0.4, control=gate)
    ui = OperatorUI(LocalLink(session), port=0)
    session.post(TakeControl(SOAK_OPERATOR))
    tmp = tempfile.TemporaryDirectory()
    session.recorder = SessionRecorder(Path(tmp.name) / "soak.mcap", ui.panorama, image_rate_hz=2.0)
    stop = threading.Event()
    loop = threading.Thread(target=session.run, args=(stop,), daemon=True)
    rate = vehicle.sim.scenario.rate_hz  # (rate_hz's, when given)
    corners = np.radians([[40, 8], [25, 8], [25, -4], [40, -4]])
    loop.start()
    ui.start()
    t0 = time.monotonic()
    base_mem = base_cycles = None
    base_t = t0
    samples = []
    n = 0
    try:
        while time.monotonic() - t0 < seconds:
            time.sleep(1.0)
            n += 1
            session.post(Heartbeat(SOAK_OPERATOR))
            if n % 10 == 0:  # designate again: a new tracker, a new template
                session.post(Cancel("soak", operator=SOAK_OPERATOR))
                session.post(Designate(corners, operator=SOAK_OPERATOR))
            if n % 37 == 0:
                session.post(EStop("soak", operator=SOAK_OPERATOR))
                time.sleep(0.2)
                session.post(Resume(operator=SOAK_OPERATOR))
            elapsed = time.monotonic() - t0
            if base_mem is None and elapsed >= warmup_s:
                base_mem, base_cycles, base_t = rss_mb(), session.cycles, time.monotonic()
                base_cpu, base_camera = time.process_time(), vehicle.camera.cpu_s
            snap = session.snapshot
            if snap is not None:
                samples.append(snap.glass_to_command_s)  # the cycle's work, not its wait
            if n % 60 == 0:
                report(f"{elapsed / 60:5.1f} min  rss {rss_mb():7.1f} MB  cycles {session.cycles}")
        if session.failure is not None:
            raise RuntimeError(f"the control loop failed: {session.failure!r}")
        end_mem, end_cycles, end_t = rss_mb(), session.cycles, time.monotonic()
        end_cpu, end_camera = time.process_time(), vehicle.camera.cpu_s
    finally:
        stop.set()
        loop.join(timeout=5)
        ui.stop()
        session.recorder.close()
        vehicle.close()
        tmp.cleanup()
    wall = end_t - base_t
    camera_cpu = end_camera - base_camera
    return {
        "rate_hz": rate,
        "growth_mb": end_mem - base_mem,
        "cycle_share": (end_cycles - base_cycles) / (wall * rate),
        "camera_cpu": camera_cpu / wall,
        "console_cpu": (end_cpu - base_cpu - camera_cpu) / wall,
        "work_p50_ms": statistics.median(samples) * 1e3,
        "work_max_ms": max(samples) * 1e3,
        "dropped_records": session.recorder.dropped,
        "ui_errors": ui.errors,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=60.0)
    ap.add_argument("--rate-hz", type=float, help="the camera's rate (the scenario's: 15 Hz)")
    ap.add_argument("--json", type=Path, help="also write the figures here (for the tests)")
    args = ap.parse_args(argv)
    r = soak(args.minutes * 60, rate_hz=args.rate_hz)
    if args.json is not None:
        args.json.write_text(json.dumps(r))
    print(
        "\n| run | memory growth after warm-up | cycles / camera frames |"
        " CPU: console, simulator (cores) |"
        " frame-to-command p50 | max (sampled once a second) | records dropped | UI errors |"
    )
    print("|---|---|---|---|---|---|---|---|")
    print(
        f"| {args.minutes:g} min, {r['rate_hz']:g} Hz | {r['growth_mb']:+.1f} MB |"
        f" {r['cycle_share']:.3f} | {r['console_cpu']:.2f}, {r['camera_cpu']:.2f} |"
        f" {r['work_p50_ms']:.1f} ms | {r['work_max_ms']:.1f} ms | {r['dropped_records']} |"
        f" {r['ui_errors']} |"
    )
    ok = (
        r["growth_mb"] < MAX_GROWTH_MB
        and r["cycle_share"] >= MIN_CYCLE_SHARE
        and r["dropped_records"] == 0
        and r["ui_errors"] == 0
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
