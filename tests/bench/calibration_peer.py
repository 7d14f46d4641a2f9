"""cv2.omnidir.calibrate, run in the peers' venv (opencv-contrib): the calibration a user
would otherwise pick. Reads views from an .npz, prints one JSON line.

    .venv-peers/bin/python -m tests.bench.calibration_peer VIEWS.npz
    .venv-peers/bin/python -m tests.bench.calibration_peer --opencv-corners COLS ROWS IMAGES...

The first form takes our corners (the comparison is of the optimisers); the second finds
the corners with OpenCV's own findChessboardCornersSB on the raw photographs.
"""

import json
import sys
import time

import cv2
import numpy as np


def omnidir(objs, imgs, size):
    flags = cv2.omnidir.CALIB_FIX_SKEW
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 300, 1e-10)
    t = time.perf_counter()
    rms, K, xi, D, rvecs, tvecs, idx = cv2.omnidir.calibrate(
        objs, imgs, size, None, None, None, flags, crit
    )
    dt = time.perf_counter() - t
    kept = [] if idx is None else [int(i) for i in np.asarray(idx).ravel()]
    # per-view RMS with omnidir's own projection
    per = {}
    for n, k in enumerate(kept):
        p, _ = cv2.omnidir.projectPoints(objs[k], rvecs[n], tvecs[n], K, float(xi[0, 0]), D)
        e = np.linalg.norm(p.reshape(-1, 2) - imgs[k].reshape(-1, 2), axis=1)
        per[k] = float(np.sqrt(np.mean(e**2)))
    return {
        "rms": float(rms),
        "K": K.tolist(),
        "xi": float(np.asarray(xi).ravel()[0]),
        "D": np.asarray(D).ravel().tolist(),
        "kept": kept,
        "view_rms": per,
        "time_s": dt,
    }


def main(argv):
    if argv[0] == "--opencv-corners":
        cols, rows = int(argv[1]), int(argv[2])
        objs, imgs, names, size = [], [], [], None
        for path in argv[3:]:
            g = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
            size = (g.shape[1], g.shape[0])
            ok, c = cv2.findChessboardCornersSB(g, (cols, rows), flags=cv2.CALIB_CB_EXHAUSTIVE)
            if not ok:
                ok, c = cv2.findChessboardCorners(g, (cols, rows))
                if ok:
                    c = cv2.cornerSubPix(g, c, (5, 5), (-1, -1), (3, 30, 0.01))
            if ok:
                grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2)
                objs.append(np.c_[grid, np.zeros(len(grid))].reshape(-1, 1, 3).astype(np.float64))
                imgs.append(c.reshape(-1, 1, 2).astype(np.float64))
                names.append(path.rsplit("/", 1)[-1])
        out = {"found": names}
        try:
            out.update(omnidir(objs, imgs, size))
        except cv2.error as exc:
            out["error"] = str(exc).strip().splitlines()[-1]
        print(json.dumps(out))
        return
    z = np.load(argv[0], allow_pickle=False)
    n = int(z["n"])
    objs = [z[f"obj{k}"].reshape(-1, 1, 3).astype(np.float64) for k in range(n)]
    imgs = [z[f"img{k}"].reshape(-1, 1, 2).astype(np.float64) for k in range(n)]
    size = tuple(int(v) for v in z["size"])
    try:
        print(json.dumps(omnidir(objs, imgs, size)))
    except cv2.error as exc:
        print(json.dumps({"error": str(exc).strip().splitlines()[-1]}))


if __name__ == "__main__":
    main(sys.argv[1:])
