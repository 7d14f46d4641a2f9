"""Foundation benchmarks (run on demand: make bench). Prints a Markdown table.

One core: OpenCV is pinned to one thread. Peers are measured in the same run:
- view generation: our lookup table vs projecting every pixel each frame (no table);
- tracking: our template tracker vs OpenCV's TrackerMIL (main build) on the same views.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

import cv2
import numpy as np

from app.modes.servo import ServoParams
from app.session.intents import Designate
from app.session.session import Session
from drivers import open_vehicle
from drivers.sim.render import ImagingEffects, RayCaster
from drivers.sim.world import load_world
from tests.sessions import poster_designation
from tracking.cameras import UnifiedCamera
from tracking.frames import Pose
from tracking.views import Panorama, ViewLUT, VirtualView


def timed(fn, n):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts) * 1000, float(np.percentile(ts, 95)) * 1000


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--quick",
        action="store_true",
        help="a few samples of each and 3 s of the approach (a smoke test)",
    )
    quick = ap.parse_args(argv).quick
    reps = 0.05 if quick else 1.0  # of each measurement's samples

    def n(k: int) -> int:
        return max(3, int(k * reps))

    cv2.setNumThreads(1)
    rows = []
    world = load_world("street.json")
    cam = UnifiedCamera()
    rc = RayCaster(world, cam)
    poses = [
        Pose(0.2 * i, 0.05 * i, 0.6, 0.01 * math.sin(i), 0.02 * math.cos(i), 0.03 * i)
        for i in range(60)
    ]
    k = iter(range(10**6))
    med, p95 = timed(lambda: rc.render(poses[next(k) % 60], 0.0, ImagingEffects()), n(60))
    rows.append(
        (
            "simulator render 640x640, 1 core (noise on)",
            f"{med:.1f} ms",
            f"{p95:.1f} ms",
            f"{1000 / med:.0f} frames/s",
            "bar: >= 30 frames/s",
        )
    )
    disc = rc.render(Pose(0, 0, 0.6))
    view = VirtualView(0.1, 0.05)
    lut = ViewLUT.build(cam, view)
    med_full, _ = timed(lambda: lut.render(disc), n(300))
    med_roi, _ = timed(lambda: lut.render_roi(disc, 100, 50, 100, 100), n(1000))

    def no_table():
        v, u = np.mgrid[0:200, 0:300].astype(np.float64)
        uv = cam.project(view.pixel_to_ray(np.stack([u, v], axis=-1))).astype(np.float32)
        cv2.remap(disc, uv[..., 0], uv[..., 1], cv2.INTER_LINEAR)

    med_naive, _ = timed(no_table, n(30))
    rows.append(
        (
            "virtual view 300x200 (lookup table)",
            f"{med_full * 1000:.0f} µs",
            "",
            f"{med_naive / med_full:.0f}x faster",
            f"peer: per-frame projection {med_naive:.2f} ms",
        )
    )
    rows.append(("virtual view ROI 100x100", f"{med_roi * 1000:.0f} µs", "", "", ""))
    t0 = time.perf_counter()
    pano = Panorama(cam, 1024)
    build = (time.perf_counter() - t0) * 1000
    med_p, _ = timed(lambda: pano.render(disc), n(200))
    rows.append(
        (
            "panorama 1024x256: build / per frame",
            f"{build:.0f} ms / {med_p * 1000:.0f} µs",
            "",
            "",
            "",
        )
    )

    # tracker vs MIL along a real approach
    with open_vehicle("sim://skid-steer") as v:
        session = Session(
            v,
            v.camera,
            speed_limit_m_s=0.6,
            servo=ServoParams(arrive_subtended_rad=2 * math.atan(1.2 / 2.7)),
        )
        snap = session.step()
        session.inbox.put(Designate(poster_designation(v.sim, "poster-astronaut")))
        snap = session.step()
        lut0 = ViewLUT.build(v.camera.model, snap.view)  # the view the track is in
        first = lut0.render(snap.frame.image)
        x, y = snap.track.corners_view_px.min(axis=0)
        x1, y1 = snap.track.corners_view_px.max(axis=0)
        mil = cv2.TrackerMIL.create()
        mil.init(
            cv2.cvtColor(first, cv2.COLOR_GRAY2BGR), (int(x), int(y), int(x1 - x), int(y1 - y))
        )
        ours, theirs = [], []
        t_start = v.sim.t_s
        while session.driving and v.sim.t_s - t_start < (3 if quick else 60):
            snap = session.step()
            ours.append(snap.track.time_s * 1000)
            if len(theirs) < 60:
                img = cv2.cvtColor(lut0.render(snap.frame.image), cv2.COLOR_GRAY2BGR)
                t0 = time.perf_counter()
                mil.update(img)
                theirs.append((time.perf_counter() - t0) * 1000)
        centre = v.sim.world.surface("poster-astronaut").corners().mean(axis=0)
        for _ in range(15):
            session.step()
        az, _, rng = v.sim.direction_of(centre)
        ours_med, theirs_med = statistics.median(ours), statistics.median(theirs)
        rows.append(
            (
                "template tracker per frame (40x40 max)",
                f"{ours_med:.2f} ms",
                f"{np.percentile(ours, 95):.2f} ms",
                f"{theirs_med / ours_med:.0f}x faster",
                f"peer: OpenCV TrackerMIL {theirs_med:.1f} ms",
            )
        )
        rows.append(
            (
                "loopback approach from 15 m",
                f"stopped at {rng:.2f} m",
                f"facing {abs(math.degrees(az)):.1f} deg off",
                session.mode_status,
                f"{v.sim.t_s - t_start:.1f} s simulated",
            )
        )
    print("| measurement | median | p95 / detail | figure | note |")
    print("|---|---|---|---|---|")
    for r in rows:
        print("| " + " | ".join(r) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
