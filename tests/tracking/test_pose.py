"""POSIT, coplanar POSIT, refinement, the transform chain, and real photographs."""

import functools
import math
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from tracking.errors import PoseError
from tracking.frames import rotation_from_rpy
from tracking.pose.posit import (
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
BOARD = np.array([[x * 0.025, y * 0.025, 0.0] for y in range(6) for x in range(9)])
PAIRS = (1, 2, 3, 4, 5, 6, 7, 8, 9, 11, 12, 13, 14)  # opencv-doc has no left10 / right10


@functools.cache
def _photographs() -> dict[str, tuple[np.ndarray, float]]:
    """Debian's real chessboard photographs: image name -> (corners undistorted with
    left_intrinsics.yml, relative to the principal point (px), the focal length)."""
    if not (DATA / "left01.jpg").exists():
        # make test installs Debian's opencv-doc; in CI its absence is a failure, not a skip
        assert not os.environ.get("CI"), "opencv-doc is not installed: make test installs it"
        pytest.skip("Debian's opencv-doc is not installed")
    fs = cv2.FileStorage(str(DATA / "left_intrinsics.yml"), cv2.FILE_STORAGE_READ)
    K = fs.getNode("camera_matrix").mat()
    D = fs.getNode("distortion_coefficients").mat()
    fs.release()
    assert K is not None and abs(K[0, 0] - K[1, 1]) < 5
    f = (K[0, 0] + K[1, 1]) / 2
    out = {}
    for side in ("left", "right"):
        for i in PAIRS:
            path = DATA / f"{side}{i:02d}.jpg"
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
            P = np.array([[f, 0, 0], [0, f, 0], [0, 0, 1.0]])
            out[path.stem] = (cv2.undistortPoints(corners, K, D, P=P).reshape(-1, 2), f)
    return out


def _sqpnp(pts: np.ndarray, f: float) -> tuple[np.ndarray, np.ndarray]:
    K = np.array([[f, 0, 0], [0, f, 0], [0, 0, 1.0]])
    ok, rv, tv = cv2.solvePnP(BOARD, pts, K, None, flags=cv2.SOLVEPNP_SQPNP)
    assert ok
    return cv2.Rodrigues(rv)[0], tv.reshape(3)


def _angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(Ra.T @ Rb) - 1) / 2))))


def test_real_chessboard_photographs_against_solvepnp():
    photos = _photographs()
    assert sum(name.startswith("left") for name in photos) == 13
    for name, (pts, f) in photos.items():
        if not name.startswith("left"):
            continue
        ours = solve_pose(BOARD, pts, f)
        okp, rv, tv = cv2.solvePnP(BOARD, pts, np.array([[f, 0, 0], [0, f, 0], [0, 0, 1.0]]), None)
        Rcv = cv2.Rodrigues(rv)[0]
        theirs = reprojection_rms(Rcv, tv.reshape(3), BOARD, pts, f)
        ang = _angle_deg(ours.R, Rcv)
        assert ours.reprojection_rms_px <= theirs + 1e-3, (name, ours, theirs)
        assert ours.reprojection_rms_px < 1.5  # left02's calibration fits worst: ~1.3 px
        assert ang < 0.05 and np.linalg.norm(ours.t - tv.reshape(3)) < 1e-3, (name, ang)


def test_posit_coplanar_alone_on_the_real_photographs():
    """Coplanar POSIT by itself, unrefined, on every left photograph: the right branch of
    the planar ambiguity, within 0.5 deg of SQPnP, the choice clear, converged in a few
    iterations (the old iteration took left06's other branch, 19.5 deg off, and ran
    left04 to its 100-iteration cap)."""
    for name, (pts, f) in _photographs().items():
        if not name.startswith("left"):
            continue
        R_sq, t_sq = _sqpnp(pts, f)
        ours = posit_coplanar(BOARD, pts, f)
        assert _angle_deg(ours.R, R_sq) < 0.5, name
        assert np.linalg.norm(ours.t - t_sq) < 2e-3, name  # 2 mm at 0.3-0.6 m
        assert ours.iterations <= 10, (name, ours.iterations)
        assert ours.branch in ("sop+", "sop-", "homography")
        assert ours.alternative is not None and not ours.ambiguous, name
        assert ours.alternative.reprojection_rms_px > 5 * ours.reprojection_rms_px, name


def _rig_spread(poses: list[tuple[np.ndarray, np.ndarray]]) -> tuple[float, float]:
    """(median rotation deviation from the mean rotation, deg; standard deviation of the
    translation, m) of the left -> right transforms of the stereo pairs."""
    rigs = []
    for (Rl, tl), (Rr, tr) in poses:
        R = Rr @ Rl.T
        rigs.append((R, tr - R @ tl))
    U, _, Vt = np.linalg.svd(sum(R for R, _ in rigs))
    mean = U @ Vt
    rot = float(np.median([_angle_deg(R, mean) for R, _ in rigs]))
    return rot, float(np.linalg.norm(np.std([t for _, t in rigs], axis=0)))


def test_stereo_rig_from_coplanar_posit_is_consistent():
    """The 13 left/right pairs are one rigid stereo rig: the left -> right transform
    found from each pair's two poses must hardly change. Against SQPnP on the same
    corners. POSIT, not a least-squares estimator, scatters more (measured 1.33x in
    rotation, 1.23x in translation: over the 1.2x goal, docs/pose.md); refined, as SQPnP."""
    photos = _photographs()
    solvers = {
        "sqpnp": _sqpnp,
        "posit": lambda p, f: (lambda r: (r.R, r.t))(posit_coplanar(BOARD, p, f)),
        "refined": lambda p, f: (lambda r: (r.R, r.t))(solve_pose(BOARD, p, f)),
    }
    spread = {
        name: _rig_spread(
            [(solve(*photos[f"left{i:02d}"]), solve(*photos[f"right{i:02d}"])) for i in PAIRS]
        )
        for name, solve in solvers.items()
    }
    rot_sq, t_sq = spread["sqpnp"]
    assert rot_sq < 0.4 and t_sq < 3e-3  # the rig is rigid: the data hold together
    assert spread["posit"][0] <= 1.4 * rot_sq and spread["posit"][1] <= 1.3 * t_sq, spread
    assert spread["refined"][0] <= 1.2 * rot_sq and spread["refined"][1] <= 1.2 * t_sq, spread


def test_a_close_tilted_board_converges_to_its_pose():
    """Exact points of left06's pose: with the first corner as reference the old
    iteration found a fixed point 19 deg off (7.5 px) from both branches; the pose
    itself is the one returned now, exactly."""
    pts, f = _photographs()["left06"]
    R, t = _sqpnp(pts, f)
    Xc = BOARD @ R.T + t
    exact = f * Xc[:, :2] / Xc[:, 2:3]
    ours = posit_coplanar(BOARD, exact, f)
    assert _angle_deg(ours.R, R) < 1e-4 and np.allclose(ours.t, t, atol=1e-8)
    assert ours.reprojection_rms_px < 1e-6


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


def test_coplanar_posit_flags_a_choice_the_image_does_not_settle():
    """A small square far away, seen nearly head-on, with 0.5 px noise: the two poses
    of the planar ambiguity fit about as well, and the result says so; a close, tilted
    one is never flagged."""
    square = np.array([[0, 0, 0], [0.2, 0, 0], [0.2, 0.2, 0], [0, 0.2, 0]], float)
    rng = np.random.default_rng(0)
    flagged = {}
    for tilt, dist in ((0.15, 4.0), (0.6, 1.0)):
        n = 0
        for _ in range(50):
            R = rotation_from_rpy(tilt, 0.0, rng.uniform(-3, 3))
            t = np.array([0, 0, dist]) - R @ square.mean(axis=0)
            est = posit_coplanar(square, _view(R, t, square, 500.0, rng, 0.5), 500.0)
            assert est.ambiguous == (est.ambiguity >= 0.8)
            if est.alternative is not None:
                ratio = est.reprojection_rms_px / est.alternative.reprojection_rms_px
                assert est.ambiguity == pytest.approx(ratio)
            n += est.ambiguous
        flagged[tilt] = n
    assert flagged[0.6] == 0 and flagged[0.15] >= 5, flagged
