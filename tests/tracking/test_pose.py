"""POSIT, coplanar POSIT, refinement, the transform chain, and real photographs."""

import math
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from tracking.frames import rotation_from_rpy
from tracking.pose import (
    PoseError,
    homogeneous,
    posit,
    posit_coplanar,
    position_and_rpy,
    refine,
    reprojection_rms,
    solve_pose,
    vehicle_in_world,
)

CUBE = np.array(
    [
        (0, 0, 0),
        (10, 0, 0),
        (10, 10, 0),
        (0, 10, 0),
        (0, 0, 10),
        (10, 0, 10),
        (10, 10, 10),
        (0, 10, 10),
    ],
    float,
)
CUBE_IMG = np.array(
    [(0, 0), (80, -93), (245, -77), (185, 32), (32, 135), (99, 35), (247, 62), (195, 179)], float
)


def test_the_classic_cube():
    r = posit(CUBE, CUBE_IMG, 760.0)
    expected = np.array(
        [[0.4901, 0.8506, 0.1906], [-0.5695, 0.1467, 0.8088], [0.6600, -0.5049, 0.5563]]
    )
    assert np.max(np.abs(r.R - expected)) < 2e-3
    assert np.allclose(r.t, [0, 0, 40.04], atol=0.05)
    assert 3 <= r.iterations <= 10
    assert np.allclose(r.R @ r.R.T, np.eye(3), atol=1e-12) and np.linalg.det(r.R) > 0


def test_input_checks():
    with pytest.raises(PoseError, match="at least 4"):
        posit(CUBE[:3], CUBE_IMG[:3], 760)
    with pytest.raises(PoseError, match="coplanar"):
        posit(CUBE[:4], CUBE_IMG[:4], 760)
    with pytest.raises(PoseError, match="not coplanar"):
        posit_coplanar(CUBE, CUBE_IMG, 760)
    with pytest.raises(PoseError, match="shape"):
        posit(CUBE, CUBE_IMG[:5], 760)
    bad = CUBE_IMG.copy()
    bad[2, 0] = np.nan
    with pytest.raises(PoseError, match="finite"):
        posit(CUBE, bad, 760)
    with pytest.raises(PoseError, match="finite"):
        posit(CUBE, CUBE_IMG, -760)


def _view(R, t, P, f, rng=None, sigma=0.0):
    Xc = P @ R.T + t
    p = f * Xc[:, :2] / Xc[:, 2:3]
    return p if rng is None else p + rng.normal(0, sigma, p.shape)


def test_exact_recovery_and_refinement_on_random_poses():
    rng = np.random.default_rng(3)
    P = rng.uniform(-0.3, 0.3, (8, 3))
    for _ in range(50):
        R = rotation_from_rpy(*rng.uniform(-0.6, 0.6, 3))
        t = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(1.5, 4)])
        p = _view(R, t, P, 600.0)
        est = refine(posit(P, p, 600.0), P, p, 600.0)
        assert np.allclose(est.R, R, atol=1e-7) and np.allclose(est.t, t, atol=1e-7)
        # with noise, refinement never makes the reprojection worse
        pn = _view(R, t, P, 600.0, rng, 1.0)
        raw = posit(P, pn, 600.0)
        assert refine(raw, P, pn, 600.0).reprojection_rms_px <= raw.reprojection_rms_px + 1e-12


def test_coplanar_gives_both_poses_best_first():
    rng = np.random.default_rng(5)
    P = np.array([[0, 0, 0], [0.5, 0, 0], [0.5, 0.4, 0], [0, 0.4, 0], [0.2, 0.1, 0.0]])
    hits = 0
    for _ in range(30):
        R = rotation_from_rpy(*rng.uniform(-0.5, 0.5, 3))
        t = np.array([0.1, -0.1, rng.uniform(1.5, 3.0)])
        p = _view(R, t, P, 500.0)
        est = posit_coplanar(P, p, 500.0)
        assert (
            est.alternative is None
            or est.alternative.reprojection_rms_px >= est.reprojection_rms_px
        )
        best = solve_pose(P, p, 500.0)
        hits += np.allclose(best.R, R, atol=1e-6) and np.allclose(best.t, t, atol=1e-6)
    assert hits == 30


def test_transform_chain_round_trip():
    T_wb = homogeneous(rotation_from_rpy(0, 0, 0.3), np.array([4.0, 1.0, 0.5]))
    T_wv = homogeneous(rotation_from_rpy(0.05, -0.1, 0.2), np.array([1.0, 0.5, 1.2]))
    T_vc = homogeneous(np.array([[0.0, 0, 1], [-1, 0, 0], [0, -1, 0]]), np.array([0.1, 0, 0]))
    T_cb = np.linalg.inv(T_vc) @ np.linalg.inv(T_wv) @ T_wb
    T = vehicle_in_world(T_wb, T_cb, T_vc)
    assert np.allclose(T, T_wv)
    pos, (roll, pitch, yaw) = position_and_rpy(T)
    assert np.allclose(pos, [1.0, 0.5, 1.2]) and (roll, pitch, yaw) == pytest.approx(
        (0.05, -0.1, 0.2)
    )


DATA = Path("/usr/share/doc/opencv-doc/examples/data")


def test_real_chessboard_photographs_against_solvepnp():
    if not (DATA / "left01.jpg").exists():
        # make test installs Debian's opencv-doc; in CI its absence is a failure, not a skip
        assert not os.environ.get("CI"), "opencv-doc is not installed: make test installs it"
        pytest.skip("Debian's opencv-doc is not installed")
    fs = cv2.FileStorage(str(DATA / "left_intrinsics.yml"), cv2.FILE_STORAGE_READ)
    K = fs.getNode("camera_matrix").mat()
    D = fs.getNode("distortion_coefficients").mat()
    fs.release()
    assert K is not None and abs(K[0, 0] - K[1, 1]) < 5
    board = np.array([[x * 0.025, y * 0.025, 0.0] for y in range(6) for x in range(9)])
    images = sorted(DATA.glob("left[0-9][0-9].jpg"))
    assert len(images) == 13
    f = (K[0, 0] + K[1, 1]) / 2
    for path in images:
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        ok, corners = cv2.findChessboardCorners(img, (9, 6))
        assert ok, path.name
        corners = cv2.cornerSubPix(
            img,
            corners.reshape(-1, 1, 2),
            (11, 11),
            (-1, -1),
            (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01),
        )
        und = cv2.undistortPoints(corners, K, D, P=np.array([[f, 0, 0], [0, f, 0], [0, 0, 1.0]]))
        pts = und.reshape(-1, 2)
        ours = solve_pose(board, pts, f)
        okp, rv, tv = cv2.solvePnP(board, pts, np.array([[f, 0, 0], [0, f, 0], [0, 0, 1.0]]), None)
        Rcv = cv2.Rodrigues(rv)[0]
        theirs = reprojection_rms(Rcv, tv.reshape(3), board, pts, f)
        ang = math.degrees(math.acos(min(1.0, (np.trace(ours.R.T @ Rcv) - 1) / 2)))
        assert ours.reprojection_rms_px <= theirs + 1e-3, (path.name, ours, theirs)
        assert ours.reprojection_rms_px < 1.5  # left02's calibration fits worst: ~1.3 px
        assert ang < 0.05 and np.linalg.norm(ours.t - tv.reshape(3)) < 1e-3, (path.name, ang)


def test_nearly_planar_targets_still_solve():
    rng = np.random.default_rng(11)
    base = np.array([[0, 0, 0], [0.5, 0, 0], [0.5, 0.4, 0], [0, 0.4, 0], [0.25, 0.1, 0.0]])
    for wobble in (0.0, 1e-7, 1e-5, 1e-3):
        P = base + np.column_stack([np.zeros((5, 2)), rng.normal(0, wobble, 5)])
        fails = 0
        for _ in range(20):
            R = rotation_from_rpy(*rng.uniform(-0.6, 0.6, 3))
            t = np.array([0.05, -0.05, rng.uniform(1.5, 3.0)])
            p = _view(R, t, P, 500.0, rng, 0.3)
            est = solve_pose(P, p, 500.0)
            ang = math.degrees(math.acos(min(1.0, (np.trace(est.R.T @ R) - 1) / 2)))
            fails += ang > 5
        assert fails <= 2, (wobble, fails)


def test_refined_posit_reaches_the_cramer_rao_bound_of_the_box_experiment():
    """The bound the pose table is read against: POSIT + refinement's scatter over many
    noisy draws of one view matches the bound's covariance (an efficient solver), and a
    solver that ignored part of the information (POSIT alone) sits above it."""
    from tests.bench.pose_experiment import CORNERS_5, F_PX, pose_jacobian, project, random_view

    rng = np.random.default_rng(3)
    R, t = random_view(rng)
    sigma = 0.5
    J = pose_jacobian(R, t, CORNERS_5)
    cov = sigma**2 * np.linalg.inv(J.T @ J)
    bound_rms_cm = math.sqrt(np.trace(cov[3:, 3:])) * 100
    c = -R.T @ t
    refined, plain = [], []
    for _ in range(400):
        p = project(R, t, CORNERS_5) + rng.normal(0, sigma, (5, 2))
        a = posit(CORNERS_5, p, F_PX)
        b = refine(a, CORNERS_5, p, F_PX)
        plain.append(np.sum((-a.R.T @ a.t - c) ** 2))
        refined.append(np.sum((-b.R.T @ b.t - c) ** 2))
    refined_rms_cm = math.sqrt(np.mean(refined)) * 100
    plain_rms_cm = math.sqrt(np.mean(plain)) * 100
    assert 0.85 < refined_rms_cm / bound_rms_cm < 1.15, (refined_rms_cm, bound_rms_cm)
    assert plain_rms_cm > refined_rms_cm
