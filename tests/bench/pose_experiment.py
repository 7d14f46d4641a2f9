# ruff: noqa: E501  (a report: its table rows are long on purpose)
"""The mini-UAV pose experiment (seed: POSIT from a known box) and its peers, one command:

    python -m tests.bench.pose_experiment [--trials 1000]

1. The seed's protocol in the simulator: a quadrotor with a forward pinhole camera at 17
   random places in front of a white box on a dark wall; the operator's clicks on the 5
   corners (bottom-front-left reference and the four top corners) are played by the true
   projections plus 1 px of click noise, refined to sub-pixel on the rendered image;
   POSIT, then the chain box -> camera -> vehicle -> world; errors per degree of freedom
   against the simulator's true pose (the motion-capture system's role): Table 1.
2. A noise sweep (sigma = 0.5, 1, 2 px; 1000 trials each) against cv2.solvePnP.
3. Time per solve for 5 and 50 points (POSIT) and 4 and 54 coplanar points (coplanar
   POSIT), as a ratio against SQPnP.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import time

import cv2
import numpy as np

from drivers.sim.render import ImagingEffects, RayCaster
from drivers.sim.world import load_world
from tracking.cameras import PinholeCamera
from tracking.errors import CornersNotFound, PoseError
from tracking.frames import Pose, rotation_from_rpy
from tracking.pose.box_corners import detect_corners
from tracking.pose.box_target import PINHOLE_FROM_CV, load_box_target, refine_clicks
from tracking.pose.posit import (
    homogeneous,
    posit,
    posit_coplanar,
    position_and_rpy,
    refine,
    vehicle_in_world,
)

# the box, its five clicked corners (the bottom-front-left reference and the four top
# ones) and where it stands: static/targets/posit_box.json
TARGET = load_box_target("posit_box")
CORNERS_5 = TARGET.clicked_points_m
F_PX, W, H = 500.0, 640, 480
SIGMAS_PX = (0.5, 1.0, 2.0)
C_PX = ((W - 1) / 2, (H - 1) / 2)
# OpenCV camera axes (x right, y down, z forward) in the pinhole's frame (x forward, y left)
R_PIN_CV = PINHOLE_FROM_CV


def rot_err_deg(Ra, Rb) -> float:
    c = (np.trace(Ra.T @ Rb) - 1) / 2
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def project(R, t, P):
    Xc = P @ R.T + t
    return F_PX * Xc[:, :2] / Xc[:, 2:3]


def random_view(rng):
    """A random camera pose looking at the box: (R, t) box -> camera (OpenCV axes)."""
    while True:
        dist = rng.uniform(1.2, 3.0)
        az = math.radians(rng.uniform(-35, 35))
        el = math.radians(rng.uniform(-10, 35))
        centre = np.array([0.25, 0.15, -0.2])
        cam = centre + dist * np.array(
            [math.sin(az) * math.cos(el), math.sin(el), math.cos(az) * math.cos(el)]
        )
        z = centre - cam
        z /= np.linalg.norm(z)
        x = np.cross([0, -1.0, 0], z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z]) @ rotation_from_rpy(*rng.normal(0, math.radians(3), 3))
        t = -R @ cam
        p = project(R, t, CORNERS_5)
        if np.all(np.abs(p) < [W / 2 - 10, H / 2 - 10]):
            return R, t


def solvers(planar: bool):
    K = np.array([[F_PX, 0, 0], [0, F_PX, 0], [0, 0, 1.0]])

    def cv(flag, lm=False):
        def run(P, p):
            ok, rv, tv = cv2.solvePnP(P, p, K, None, flags=flag)
            if not ok:
                raise PoseError("solvePnP failed")
            if lm:
                rv, tv = cv2.solvePnPRefineLM(P, p, K, None, rv, tv)
            return cv2.Rodrigues(rv)[0], tv.reshape(3)

        return run

    ours = posit_coplanar if planar else posit
    out = {
        "POSIT" if not planar else "coplanar POSIT": lambda P, p: _rt(ours(P, p, F_PX)),
        "POSIT + refine" if not planar else "coplanar POSIT + refine": lambda P, p: _rt(
            refine(ours(P, p, F_PX), P, p, F_PX)
        ),
        "SQPnP": cv(cv2.SOLVEPNP_SQPNP),
        "EPnP + LM": cv(cv2.SOLVEPNP_EPNP, lm=True),
    }
    if planar:
        out["IPPE"] = cv(cv2.SOLVEPNP_IPPE)
    else:
        out["ITERATIVE"] = cv(cv2.SOLVEPNP_ITERATIVE)
    return out


def _rt(pose):
    return pose.R, pose.t


def noise_sweep(trials: int, rng) -> list[str]:
    lines = [
        "| points | method | sigma (px) | mean rot err (deg) | mean pos err (cm) | median pos err (cm) | gross failures (> 10 deg or > 10 cm) | solve failed |",
        "|---|---|---|---|---|---|---|---|",
    ]
    # the top face in a plane frame: origin at the top-front-left corner, x along the front,
    # y back into the box, z up (right-handed): box point = (x, 0.3, -y)
    R_bp = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
    top = np.array([[0, 0, 0], [0.5, 0, 0], [0.5, 0.4, 0], [0, 0.4, 0.0]])
    for planar in (False, True):
        P = top if planar else CORNERS_5
        label = "4 top corners (planar)" if planar else "5 corners"
        views = [random_view(rng) for _ in range(trials)]
        Rt = [(R @ R_bp, R @ np.array([0, 0.3, 0]) + t) if planar else (R, t) for R, t in views]
        # every solver gets the same noisy points (drawn once per sigma and view): with
        # draws of its own, the solvers' means differed by Monte Carlo noise alone
        noisy = {
            sigma: [project(Rm, tm, P) + rng.normal(0, sigma, (len(P), 2)) for Rm, tm in Rt]
            for sigma in SIGMAS_PX
        }
        for sigma in SIGMAS_PX:
            rot, pos = cramer_rao(Rt, P, sigma)
            lines.append(
                f"| {label} | Cramér-Rao bound | {sigma} | {np.mean(rot):.3f} |"
                f" {np.mean(pos):.3g} | {np.median(pos):.2f} | – | – |"
            )
        for name, solve in solvers(planar).items():
            for sigma in SIGMAS_PX:
                rot, pos, gross, failed = [], [], 0, 0
                for (Rm, tm), p in zip(Rt, noisy[sigma], strict=True):
                    try:
                        Re, te = solve(P.astype(np.float64), p.astype(np.float64))
                    except (PoseError, cv2.error):
                        failed += 1
                        continue
                    er = rot_err_deg(Re, Rm)
                    ep = float(np.linalg.norm(-Re.T @ te + Rm.T @ tm)) * 100
                    rot.append(er)
                    pos.append(ep)
                    gross += er > 10 or ep > 10
                # a solver that failed on every view has no errors to average
                mean_rot = f"{np.mean(rot):.3f}" if rot else "–"
                mean_pos = f"{np.mean(pos):.3g}" if pos else "–"  # a wild solve shows
                median_pos = f"{np.median(pos):.2f}" if pos else "–"
                lines.append(
                    f"| {label} | {name} | {sigma} | {mean_rot} | {mean_pos} | {median_pos}"
                    f" | {gross / trials:.1%} | {failed / trials:.1%} |"
                )
    return lines


def pose_jacobian(R: np.ndarray, t: np.ndarray, P: np.ndarray) -> np.ndarray:
    """(2n, 6): how the n image points (px) move per radian of rotation (about the camera
    axes, applied after R) and per metre of the camera centre (object frame)."""
    c = -R.T @ t

    def pixels(x):
        Rx = cv2.Rodrigues(x[:3])[0] @ R
        return project(Rx, -Rx @ (c + x[3:]), P).ravel()

    h = 1e-6
    return np.stack([(pixels(e * h) - pixels(-e * h)) / (2 * h) for e in np.eye(6)], axis=1)


def cramer_rao(views, P: np.ndarray, sigma_px: float, draws: int = 200):
    """Per view, the errors (rotation deg, camera position cm) an unbiased solver at the
    Cramér-Rao bound would make under Gaussian pixel noise sigma_px: the floor the table's
    means are read against. Drawn from the bound's covariance with its own generator, so
    the solvers' rows see the same noise with or without this row."""
    g = np.random.default_rng(0)
    rot, pos = [], []
    for R, t in views:
        J = pose_jacobian(R, t, P)
        cov = sigma_px**2 * np.linalg.inv(J.T @ J)
        d = g.multivariate_normal(np.zeros(6), cov, draws)
        rot.extend(np.degrees(np.linalg.norm(d[:, :3], axis=1)))
        pos.extend(np.linalg.norm(d[:, 3:], axis=1) * 100)
    return np.array(rot), np.array(pos)


def speed(rng) -> list[str]:
    lines = [
        "| points | POSIT (µs) | POSIT + refine (µs) | SQPnP (µs) | POSIT / SQPnP | POSIT + refine / SQPnP |",
        "|---|---|---|---|---|---|",
    ]
    K = np.array([[F_PX, 0, 0], [0, F_PX, 0], [0, 0, 1.0]])
    top = np.array([[0, 0, 0], [0.5, 0, 0], [0.5, 0.4, 0], [0, 0.4, 0.0]])
    board = np.array([[x * 0.05, y * 0.05, 0.0] for y in range(6) for x in range(9)])
    cases = (
        ("5", CORNERS_5, posit),
        ("50", rng.uniform([-0.3, -0.3, -0.3], [0.3, 0.3, 0.3], (50, 3)), posit),
        ("4 planar (coplanar POSIT)", top, posit_coplanar),
        ("54 planar, a chessboard (coplanar POSIT)", board, posit_coplanar),
    )
    for n, P, solver in cases:
        R, t = random_view(rng)
        p = project(R, t, P) + rng.normal(0, 0.5, (len(P), 2))

        # the three solvers timed in turn, round after round, so that whatever else the
        # machine is doing falls on all of them alike and the ratios hold
        fns = (
            lambda P=P, p=p, solver=solver: solver(P, p, F_PX),
            lambda P=P, p=p, solver=solver: refine(solver(P, p, F_PX), P, p, F_PX),
            lambda P=P, p=p: cv2.solvePnP(P, p, K, None, flags=cv2.SOLVEPNP_SQPNP),
        )
        times: list[list[float]] = [[], [], []]
        for _ in range(1000):
            for fn, ts in zip(fns, times, strict=True):
                t0 = time.perf_counter()
                fn()
                ts.append(time.perf_counter() - t0)
        a, b, c = (statistics.median(ts) * 1e6 for ts in times)
        lines.append(f"| {n} | {a:.0f} | {b:.0f} | {c:.0f} | {a / c:.2f} | {b / c:.2f} |")
    return lines


def simulated_flight(rng, refine_pose: bool, automatic: bool = False) -> list[str]:
    world = load_world("posit_lab.json")
    cam = PinholeCamera(F_PX, F_PX, (W - 1) / 2, (H - 1) / 2, W, H)
    rc = RayCaster(world, cam)
    T_wb = TARGET.world_from_box
    corners_w = (T_wb[:3, :3] @ CORNERS_5.T).T + T_wb[:3, 3]
    T_vc = homogeneous(R_PIN_CV, np.zeros(3))  # camera on the vehicle: forward, at its centre
    errs = []
    n = missed = 0
    while n < 17:
        pose = Pose(
            rng.uniform(1.0, 2.4),
            rng.uniform(-0.8, 0.8),
            rng.uniform(0.2, 1.2),
            math.radians(rng.uniform(-8, 8)),
            math.radians(rng.uniform(-5, 15)),
            0.0,
        )
        aim = math.atan2(-pose.y_m, 3.8 - pose.x_m)
        pose = Pose(
            pose.x_m,
            pose.y_m,
            pose.z_m,
            pose.roll_rad,
            pose.pitch_rad,
            aim + math.radians(rng.uniform(-6, 6)),
        )
        body = pose.to_body(corners_w)  # pinhole frame = vehicle frame
        cvp = body @ R_PIN_CV  # OpenCV camera coordinates
        if np.any(cvp[:, 2] <= 0.3):
            continue
        truth_px = F_PX * cvp[:, :2] / cvp[:, 2:3]
        if np.any(np.abs(truth_px) > [W / 2 - 12, H / 2 - 12]):
            continue
        img = rc.render(pose, 0.0, ImagingEffects(noise_std=2.0, blooming=False))
        if automatic:  # no clicks: the detector finds and labels the silhouette's corners
            rng.normal(0, 1.0, truth_px.shape)  # the hand's noise, drawn: the same 17 places
            try:
                est = detect_corners(img, TARGET.corners_m, F_PX, C_PX, TARGET.prior).pose
            except CornersNotFound:
                missed += 1
                continue
        else:
            est = clicked_pose(img, truth_px, rng, refine_pose)
            if est is None:
                continue
        T_wv = vehicle_in_world(T_wb, homogeneous(est.R, est.t), T_vc)
        p_est, rpy_est = position_and_rpy(T_wv)
        d = np.concatenate(
            [
                (p_est - pose.position_m) * 100,
                np.degrees(
                    [
                        a - b
                        for a, b in zip(
                            rpy_est, (pose.roll_rad, pose.pitch_rad, pose.yaw_rad), strict=True
                        )
                    ]
                ),
            ]
        )
        d[3:] = (d[3:] + 180) % 360 - 180
        errs.append(np.abs(d))
        n += 1
    e = np.array(errs)
    name = "POSIT + refine" if refine_pose else "POSIT (the seed)"
    if automatic:
        name = f"automatic corners ({missed} images without a detection)"
    rows = [
        f"| {name}: maximum | " + " | ".join(f"{v:.2f}" for v in e.max(axis=0)) + " |",
        f"| {name}: minimum | " + " | ".join(f"{v:.2f}" for v in e.min(axis=0)) + " |",
        f"| {name}: mean | " + " | ".join(f"{v:.2f}" for v in e.mean(axis=0)) + " |",
    ]
    return rows


def clicked_pose(img, truth_px, rng, refine_pose: bool):
    """The operator's clicks on the 5 corners (the truth plus 1 px of hand), refined to
    sub-pixel on the image, then POSIT; None when the points give no pose."""
    clicks = truth_px + rng.normal(0, 1.0, truth_px.shape)
    meas = refine_clicks(img, clicks + C_PX) - C_PX
    try:
        est = posit(CORNERS_5, meas, F_PX)
        return refine(est, CORNERS_5, meas, F_PX) if refine_pose else est
    except PoseError:
        return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=1000)
    ap.add_argument("--seed", type=int, default=7)
    a = ap.parse_args(argv)
    cv2.setNumThreads(1)
    rng = np.random.default_rng(a.seed)
    print(
        "Table 1, simulated: errors of the quadrotor's pose, 17 random places, 5 clicked corners\n"
    )
    print("| | x (cm) | y (cm) | z (cm) | roll (deg) | pitch (deg) | yaw (deg) |")
    print("|---|---|---|---|---|---|---|")
    for line in (
        simulated_flight(np.random.default_rng(a.seed), False)
        + simulated_flight(np.random.default_rng(a.seed), True)
        + simulated_flight(np.random.default_rng(a.seed), True, automatic=True)
    ):
        print(line)
    print(
        f"\nNoise sweep, {a.trials} random views per sigma (ITERATIVE needs >= 6 non-coplanar"
        " points: with 5 it fails or falls into wrong minima, shown as it is)\n"
    )
    for line in noise_sweep(a.trials, rng):
        print(line)
    print("\nTime per solve (one core)\n")
    for line in speed(rng):
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
