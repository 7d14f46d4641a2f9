"""Calibration: boards rendered through each model give the model back; the real
photographs through a small catadioptric camera calibrate to half a pixel with every
view kept and straight lines; the command writes files the console reads."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.tracking.boards import poses_around, render_board
from tracking.cameras import load_camera
from tracking.cameras.calibrate import (
    BoardView,
    calibrate,
    straightness_px,
)
from tracking.cameras.corners import find_board
from tracking.cameras.files import write_kalibr, write_ocamcalib, write_opencv
from tracking.cameras.optical import (
    DoubleSphereCamera,
    EucmCamera,
    KannalaBrandtCamera,
    MeiCamera,
    OcamCamera,
)
from tracking.errors import CalibrationError

PHOTOS = Path(__file__).resolve().parents[3] / "shared" / "data" / "omnicam-photos"
photos = pytest.mark.skipif(not PHOTOS.is_dir(), reason="the shared photographs are not here")

TRUTHS = {
    "mei": MeiCamera(0.9, 300, 302, 322, 238, 640, 480, -0.2, 0.05, 0.001, -0.0005),
    "ds": DoubleSphereCamera(-0.15, 0.58, 160, 161, 322, 241, 640, 480),
    "eucm": EucmCamera(0.62, 1.1, 250, 251, 318, 242, 640, 480),
    "kb": KannalaBrandtCamera(190, 191, 321, 239, 640, 480, 0.02, -0.01, 0.003, -0.0005),
}


def _field_error_px(truth, fitted, views) -> np.ndarray:
    """How far the fitted model puts the truth's rays, over the ring the boards covered,
    after the best rotation between the two optical frames (a gauge the poses absorb)."""
    v, u = np.mgrid[0 : truth.height : 12, 0 : truth.width : 12]
    uv = np.stack([u.ravel(), v.ravel()], 1).astype(float)
    seen = np.concatenate([x.uv for x in views])
    rad = np.hypot(seen[:, 0] - truth.cx, seen[:, 1] - truth.cy)
    rr = np.hypot(uv[:, 0] - truth.cx, uv[:, 1] - truth.cy)
    uv = uv[(rr >= rad.min()) & (rr <= rad.max())]
    a, b = truth.pixel_to_ray(uv), fitted.pixel_to_ray(uv)
    ok = np.isfinite(a).all(1) & np.isfinite(b).all(1)
    U, _, Vt = np.linalg.svd(b[ok].T @ a[ok])
    Q = U @ np.diag([1, 1, np.linalg.det(U @ Vt)]) @ Vt
    return np.hypot(*(fitted.ray_to_pixel(a[ok] @ Q.T) - uv[ok]).T)


@pytest.mark.parametrize("name", sorted(TRUTHS))
def test_boards_rendered_through_a_model_give_it_back(name):
    truth = TRUTHS[name]
    views = []
    for k, (rv, t) in enumerate(poses_around(6, 0.45, seed=1, axis_spread_deg=55)):
        img = render_board(truth, rv, t, 9, 6, 0.035, seed=k, supersample=2)
        board = find_board(img)
        assert board is not None and len(board.uv) >= 40, k
        assert sorted(board.size) == [6, 9] or len(board.uv) < 54
        views.append(BoardView(f"v{k}", board.uv, board.ij))
    result = calibrate(views, name, (640, 480), 0.035, log=lambda *_: None)
    assert len(result.view_rms_px) == 6 and not result.dropped
    assert result.rms_px < 0.2, result.rms_px
    err = _field_error_px(truth, result.model, views)
    assert np.percentile(err, 95) < 0.5, np.percentile(err, 95)
    # the focal length near the axis (a double sphere's xi and alpha trade against f
    # where the boards were: the rays agree, the parameters need not)
    f_fit, f_true = (1 / m.nominal_pixel_angle_rad() for m in (result.model, truth))
    assert abs(f_fit - f_true) / f_true < 0.02, (f_fit, f_true)
    assert np.hypot(result.model.cx - truth.cx, result.model.cy - truth.cy) < 2.0
    assert all(straightness_px(result.model, v) < 0.2 for v in views)


def test_a_view_of_something_else_is_dropped_loudly():
    truth = TRUTHS["kb"]
    views = []
    for k, (rv, t) in enumerate(poses_around(6, 0.45, seed=2, axis_spread_deg=50)):
        img = render_board(truth, rv, t, 9, 6, 0.035, seed=k, supersample=2)
        b = find_board(img)
        views.append(BoardView(f"v{k}", b.uv, b.ij))
    # one view's corners shuffled along a row: a board that does not fit any pose
    bad = views[3]
    uv = bad.uv.copy()
    uv[:, 0] += 6.0 * np.sin(bad.ij[:, 1] * 1.7)
    views[3] = BoardView("v3", uv, bad.ij)
    said = []
    result = calibrate(views, "kb", (640, 480), 0.035, log=said.append)
    assert "v3" in result.dropped and any("v3 dropped" in s for s in said)
    assert result.rms_px < 0.2


def test_too_few_views_is_a_clear_error():
    with pytest.raises(CalibrationError, match="at least 3"):
        calibrate([], "mei", (640, 480), 0.03)
    with pytest.raises(CalibrationError, match="expected one of"):
        calibrate([], "fisheye624", (640, 480), 0.03)


def test_written_files_read_back(tmp_path):
    for name, model in TRUTHS.items():
        if name in ("mei", "kb"):
            write_opencv(tmp_path / f"{name}.yaml", model)
            back = load_camera(tmp_path / f"{name}.yaml")
            assert back.optical.to_dict() == model.to_dict(), name
        write_kalibr(tmp_path / f"{name}-camchain.yaml", model)
        back = load_camera(tmp_path / f"{name}-camchain.yaml")
        assert back.optical.to_dict() == model.to_dict(), name
    oc = load_camera(
        Path(__file__).parents[1] / "data" / "calibrations" / "calib_results_SYNTHETIC.txt"
    )
    write_ocamcalib(tmp_path / "calib_results.txt", oc.optical)
    again = load_camera(tmp_path / "calib_results.txt")
    assert isinstance(again.optical, OcamCamera)
    uv = np.array([[300.0, 200.0], [900.0, 700.0]])
    assert np.abs(again.lift(uv) - oc.lift(uv)).max() < 1e-6


@pytest.fixture(scope="module")
def real_views():
    views, images = [], {}
    for p in sorted(PHOTOS.glob("MiniOmni*.jpg")):
        g = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
        images[p.name] = g
        b = find_board(g)
        if b is not None:
            views.append(BoardView(p.name, b.uv, b.ij))
    return views, images


@photos
def test_every_real_photograph_gives_its_board(real_views):
    views, images = real_views
    assert len(images) == 15 and len(views) == 15
    for v in views:
        # 11 x 7 inner corners; a few at the mirror's edge may be too compressed to find
        assert sorted(np.ptp(v.ij, axis=0) + 1) == [7, 11] and len(v.uv) >= 70, v.name


@photos
def test_real_photographs_calibrate_to_half_a_pixel(real_views):
    views, _ = real_views
    result = calibrate(views, "mei", (752, 480), 0.03, log=lambda *_: None)
    print("real photographs:", result.rms_px, sorted(result.view_rms_px.values())[-3:])
    assert result.rms_px <= 0.5
    assert len(result.view_rms_px) >= 14  # >= 90 % of the 15 views kept
    assert max(result.view_rms_px.values()) < 0.75
    assert 1.0 < result.model.xi < 1.8  # a hyperbolic mirror's, not an absurd value
    assert abs(result.model.k1) < 1.0 and abs(result.model.p1) < 0.01
    assert all(straightness_px(result.model, v) <= 0.5 for v in views)


@photos
def test_the_calibrate_command(tmp_path):
    files = sorted(str(p) for p in PHOTOS.glob("MiniOmni*.jpg"))[:8]
    out = tmp_path / "omni.json"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "app",
            "calibrate",
            *files,
            "--model",
            "mei",
            "--board",
            "11x7",
            "--square",
            "0.03",
            "--out",
            str(out),
            "--refine",
            "0",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    cam = load_camera(out)
    assert (cam.width, cam.height) == (752, 480) and cam.frame == "mirror"
    assert load_camera(tmp_path / "omni-camchain.yaml").optical.to_dict() == cam.optical.to_dict()
    assert len(list((tmp_path / "omni-overlays").glob("*.png"))) == 8
    assert "| view | corners | RMS px" in done.stdout
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "app",
            "calibrate",
            files[0],
            "--model",
            "mei",
            "--board",
            "11by7",
            "--square",
            "0.03",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and "COLSxROWS" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1
