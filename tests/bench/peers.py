"""OpenCV's trackers on the equirectangular panorama: what a user would do without us.

Runs in the peer environment (.venv-peers: opencv-contrib-python-headless, which must
never sit beside opencv-python-headless in the app's venv). For each sequence it
unwraps every disc frame into a panorama, initialises each tracker on the designated
box carried into the panorama, and writes RESULTS.csv files in the shared format.

    .venv-peers/bin/python -m tests.bench.peers SEQ OUTDIR
"""

from __future__ import annotations

import csv
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from tracking.evaluation.sequence import RESULT_COLUMNS, load_sequence
from tracking.frames import ray_to_direction
from tracking.views import Panorama

PEERS = {"CSRT": "TrackerCSRT", "KCF": "TrackerKCF", "MIL": "TrackerMIL"}


def main(argv: list[str]) -> int:
    cv2.setNumThreads(1)  # one core, as ours is timed
    seq = load_sequence(argv[0])
    out = Path(argv[1])
    out.mkdir(parents=True, exist_ok=True)
    v = seq.init.view
    pano = Panorama(seq.camera, width=int(round(2 * np.pi * v.f)))  # the view's resolution
    x, y, w, h = seq.init.box
    corners = np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]])
    az, el = ray_to_direction(v.pixel_to_ray(corners))
    p = pano.direction_to_pixel(az, el)
    (px0, py0), (px1, py1) = p.min(axis=0), p.max(axis=0)
    box0 = (
        int(round(px0)),
        int(round(py0)),
        max(2, int(round(px1 - px0))),
        max(2, int(round(py1 - py0))),
    )
    frames = [
        cv2.cvtColor(pano.render(seq.image(i)), cv2.COLOR_GRAY2BGR)
        for i in range(seq.init.frame, len(seq.frame_paths))
    ]
    for name, cls in PEERS.items():
        tracker = getattr(cv2, cls).create()
        rows = []
        for k, img in enumerate(frames):
            t0 = time.perf_counter()
            if k == 0:
                tracker.init(img, box0)
                ok, box = True, box0
            else:
                ok, box = tracker.update(img)
            dt = (time.perf_counter() - t0) * 1000
            row = {
                "frame": seq.init.frame + k,
                "status": "tracking" if ok else "lost",
                "time_ms": f"{dt:.3f}",
            }
            if ok:
                bx, by, bw, bh = box
                pts = np.array(
                    [
                        [bx + bw / 2, by + bh / 2],
                        [bx, by],
                        [bx + bw, by],
                        [bx + bw, by + bh],
                        [bx, by + bh],
                    ],
                    dtype=np.float64,
                )
                a, e = pano.pixel_to_direction(pts)
                vals = np.degrees(np.stack([a, e], axis=-1)).reshape(-1)
                row.update(
                    {c: f"{val:.6f}" for c, val in zip(RESULT_COLUMNS[2:12], vals, strict=True)}
                )
            else:
                row.update({c: "" for c in RESULT_COLUMNS[2:12]})
            rows.append(row)
        with (out / f"{name}.csv").open("w", newline="") as f:
            wr = csv.DictWriter(f, fieldnames=RESULT_COLUMNS)
            wr.writeheader()
            wr.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
