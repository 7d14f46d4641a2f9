"""Camera figures (run on demand: make bench-cameras). Prints Markdown tables.

1. Calibration on the real photographs (shared/data/omnicam-photos, 15 views through a
   small catadioptric camera): each model's reprojection RMS, views kept, worst view,
   rectified lines' straightness (in-sample, and held out: each view under a model
   calibrated without it), time; against cv2.omnidir.calibrate (the peer a user would
   pick, in .venv-peers) fed with our corners (the optimisers compared) and with the
   corners OpenCV's own detector finds.
2. The live pipeline's cost per frame, one core: JPEG decode, grey, panorama, view, for a
   1024 x 1024 mirror camera (Mei with distortion) and a 1920 x 960 equirectangular one,
   and the start-up (lookup tables built once).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from tests.tracking.boards import SPEC_MEI
from tracking.cameras import camera_from_dict
from tracking.cameras.calibrate import (
    BoardView,
    _board_points,
    calibrate,
    held_out_straightness_px,
    refine_in_view,
    straightness_px,
)
from tracking.cameras.corners import find_board
from tracking.views import Panorama, ViewLUT, VirtualView

ROOT = Path(__file__).resolve().parents[2]
PHOTOS = ROOT.parent / "shared" / "data" / "omnicam-photos"
PEER = ROOT / ".venv-peers" / "bin" / "python"
SQUARE_M = 0.03
SIZE = (752, 480)


def real_views():
    views, images = [], {}
    for p in sorted(PHOTOS.glob("MiniOmni*.jpg"), key=lambda p: int(p.stem[8:])):
        g = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        images[p.name] = g
        t = time.perf_counter()
        b = find_board(g)
        detect_s = time.perf_counter() - t
        if b is not None:
            views.append(BoardView(p.name, b.uv, b.ij))
    return views, images, detect_s


def calibration_table() -> None:
    views, images, detect_s = real_views()
    n = sum(len(v.uv) for v in views)
    print(
        f"boards found in {len(views)} of {len(images)} photographs"
        f" ({n} corners; {detect_s * 1000:.0f} ms per photograph)"
    )
    print()
    print(
        "| calibration | views kept | RMS px | worst view px | views <= 0.5 px"
        " | lines straight px (max, in-sample / held out) | time s |"
    )
    print("|---|---|---|---|---|---|---|")
    mei_result = None
    for model in ("mei", "ds", "eucm", "kb", "ocam"):
        t = time.perf_counter()
        r = calibrate(views, model, SIZE, SQUARE_M, log=lambda *_: None, images=images)
        dt = time.perf_counter() - t
        if model == "mei":
            mei_result = r
        straight = max(straightness_px(r.model, v) for v in views if v.name in r.view_rms_px)
        held = ""
        if model in ("mei", "kb"):
            h = held_out_straightness_px(views, r, SQUARE_M)
            held = f" / {max(h.values()):.3f}"
        vr = list(r.view_rms_px.values())
        print(
            f"| ours, {model} | {len(vr)}/{len(images)} | {r.rms_px:.3f} | {max(vr):.3f} |"
            f" {sum(v <= 0.5 for v in vr)} | {straight:.3f}{held} | {dt:.1f} |"
        )
    if not PEER.exists():
        print("\n(cv2.omnidir: no .venv-peers; `make .venv-peers/.installed`)")
        return
    # the peer on our corners: those the Mei calibration refined, every view
    refined = [refine_in_view(images[v.name], v, mei_result.model) for v in views]
    with tempfile.TemporaryDirectory() as tmp:
        z = {"n": len(refined), "size": np.array(SIZE)}
        for k, v in enumerate(refined):
            z[f"obj{k}"] = _board_points(v.ij, SQUARE_M, False)
            z[f"img{k}"] = v.uv
        np.savez(Path(tmp) / "views.npz", **z)
        ours = _peer([str(Path(tmp) / "views.npz")])
    theirs = _peer(["--opencv-corners", "11", "7", *[str(PHOTOS / n) for n in images]])
    for label, res in (
        ("cv2.omnidir on our corners", ours),
        (f"cv2.omnidir on OpenCV's corners (found in {len(theirs.get('found', []))})", theirs),
    ):
        if "error" in res:
            print(f"| {label} | failed: {res['error']} | | | | | |")
            continue
        vr = list(res["view_rms"].values())
        model = _mei_from(res)
        these = refined if res is ours else None
        straight = f"{max(straightness_px(model, v) for v in these):.3f}" if these else "n/a"
        print(
            f"| {label} | {len(res['kept'])}/{len(images)} | {res['rms']:.3f} |"
            f" {max(vr):.3f} | {sum(v <= 0.5 for v in vr)} | {straight} |"
            f" {res['time_s']:.2f} |"
        )
        d = np.round(res["D"], 4).tolist()
        print(f"|   (xi {res['xi']:.3f}, f {res['K'][0][0]:.1f}, D {d}) | | | | | | |")
    m = mei_result.model
    print(
        f"\nours, mei: xi {m.xi:.3f}, f {m.fx:.1f} {m.fy:.1f}, centre {m.cx:.1f} {m.cy:.1f},"
        f" D {[round(v, 4) for v in (m.k1, m.k2, m.p1, m.p2)]}"
    )


def _peer(args: list[str]) -> dict:
    done = subprocess.run(
        [str(PEER), "-m", "tests.bench.calibration_peer", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
    )
    if done.returncode != 0:
        return {"error": done.stderr.strip().splitlines()[-1]}
    return json.loads(done.stdout.strip().splitlines()[-1])


def _mei_from(res):
    from tracking.cameras.optical import MeiCamera

    K, D = res["K"], res["D"]
    return MeiCamera(res["xi"], K[0][0], K[1][1], K[0][2], K[1][2], *SIZE, *D, skew=K[0][1])


def pipeline_table() -> None:
    cams = {
        "1024² mirror (Mei + distortion)": camera_from_dict(SPEC_MEI),
        "1920×960 equirectangular": camera_from_dict(
            {"model": "equirectangular", "width": 1920, "height": 960}
        ),
    }
    print(
        "| camera | start-up s (panorama + view tables) | decode ms | grey ms"
        " | panorama ms | view ms | total ms | frames/s |"
    )
    print("|---|---|---|---|---|---|---|---|")
    rng = np.random.default_rng(0)
    for label, cam in cams.items():
        t = time.perf_counter()
        pano = Panorama(cam, width=1024)
        lut = ViewLUT.build(cam, VirtualView(0.3, -0.1, 300, 200, 175.0))
        start_s = time.perf_counter() - t
        # a real-looking colour frame: smooth texture and noise (JPEG sizes like a camera's)
        base = cv2.resize(
            rng.integers(0, 255, (cam.height // 16, cam.width // 16, 3), dtype=np.uint8),
            (cam.width, cam.height),
        )
        frame = np.clip(base + rng.normal(0, 6, base.shape), 0, 255).astype(np.uint8)
        jpg = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 85])[1]
        n = 60
        times = np.zeros((n, 4))
        pbuf = None
        for k in range(n):
            t0 = time.perf_counter()
            img = cv2.imdecode(jpg, cv2.IMREAD_COLOR)
            t1 = time.perf_counter()
            grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            t2 = time.perf_counter()
            pbuf = pano.render(img, pbuf)
            t3 = time.perf_counter()
            lut.render(grey)
            t4 = time.perf_counter()
            times[k] = (t1 - t0, t2 - t1, t3 - t2, t4 - t3)
        med = np.median(times, axis=0) * 1000
        total = med.sum()
        print(
            f"| {label} | {start_s:.2f} | {med[0]:.1f} | {med[1]:.1f} | {med[2]:.1f} |"
            f" {med[3]:.2f} | {total:.1f} | {1000 / total:.0f} |"
        )


def main() -> int:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    cv2.setNumThreads(1)  # one core
    print("## Calibration on the real photographs\n")
    calibration_table()
    print("\n## The live pipeline, per frame, one core\n")
    pipeline_table()
    return 0


if __name__ == "__main__":
    sys.exit(main())
