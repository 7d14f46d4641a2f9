"""Pose of a known object from one image: POSIT (DeMenthon & Davis), coplanar POSIT
(Oberkampf, DeMenthon & Davis), an optional reprojection refinement, and the seed's
chain of homogeneous transforms (box -> camera -> vehicle -> world).

Camera frame: x right, y down, z forward (the optical axis), as OpenCV. Image points
are pixels relative to the principal point (x right, y down); focal length in pixels.
A pose maps object points into the camera: X_cam = R X_obj + t.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tracking.frames import rpy_from_rotation


class PoseError(ValueError):
    """The points cannot give a pose (too few, degenerate, behind the camera...)."""


@dataclass(frozen=True, eq=False)
class PoseResult:
    """Object -> camera pose: X_cam = R @ X_obj + t."""

    R: np.ndarray = field(repr=False)
    t: np.ndarray
    iterations: int
    reprojection_rms_px: float
    method: str
    alternative: PoseResult | None = field(default=None, repr=False)  # coplanar: the other pose


def _inputs(object_points, image_points, focal_px) -> tuple[np.ndarray, np.ndarray, float]:
    M = np.asarray(object_points, dtype=np.float64)
    m = np.asarray(image_points, dtype=np.float64)
    if M.ndim != 2 or M.shape[1] != 3:
        raise PoseError(f"object_points must have shape (N, 3), got {M.shape}")
    if m.shape != (M.shape[0], 2):
        raise PoseError(f"image_points must have shape ({M.shape[0]}, 2), got {m.shape}")
    if M.shape[0] < 4:
        raise PoseError(f"need at least 4 points, got {M.shape[0]}")
    f = float(focal_px)
    if not (np.all(np.isfinite(M)) and np.all(np.isfinite(m)) and math.isfinite(f) and f > 0):
        raise PoseError("points and focal length must be finite (and the focal length > 0)")
    return M, m, f


def _object_matrix(M: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """(rank, pseudo-inverse B, thinnest direction) of the spread about the first point.

    One SVD serves both the coplanarity test and the object matrix."""
    A = M[1:] - M[0]
    U, s, vt = np.linalg.svd(A, full_matrices=False)
    if s[0] <= 0:
        return 0, np.zeros((3, len(A))), vt[-1]
    keep = s > 1e-6 * s[0]
    rank = int(keep.sum())
    B = (vt[keep].T / s[keep]) @ U[:, keep].T
    return rank, B, vt[-1]


def _plane_rank(M: np.ndarray) -> tuple[int, np.ndarray]:
    rank, _, u = _object_matrix(M)
    return rank, u


THIN = 0.02  # spread across / along below this: treat the object as planar


def _thinness(M: np.ndarray) -> float:
    s = np.linalg.svd(M[1:] - M[0], compute_uv=False)
    return float(s[2] / s[0]) if len(s) == 3 and s[0] > 0 else 0.0


def _planar_object_matrix(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rank-2 pseudo-inverse of the spread and the plane's normal: the coplanar solver
    needs I0, J0 in the plane, also when the points are only nearly coplanar."""
    A = M[1:] - M[0]
    U, s, vt = np.linalg.svd(A, full_matrices=False)
    B = (vt[:2].T / s[:2]) @ U[:, :2].T
    return B, vt[-1] if len(vt) == 3 else np.cross(vt[0], vt[1])


def reprojection_rms(R, t, object_points, image_points, focal_px) -> float:
    Xc = np.asarray(object_points, float) @ np.asarray(R).T + np.asarray(t)
    p = focal_px * Xc[:, :2] / Xc[:, 2:3]
    return float(np.sqrt(np.mean(np.sum((p - image_points) ** 2, axis=1))))


def nearest_rotation(R: np.ndarray) -> np.ndarray:
    """The proper rotation closest to R (Frobenius), by SVD."""
    U, _, Vt = np.linalg.svd(R)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """3-vector cross product (np.cross costs ~20x more on vectors this small)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _finish(I, J, s1, s2, m0, f, M0):
    """Rotation and translation from a POS step. POSIT's translation points at the
    reference point M0; the object frame's origin is at t = T_ref - R M0."""
    i, j = I / s1, J / s2
    k = _cross(i, j)
    k /= np.linalg.norm(k)
    R = nearest_rotation(np.stack([i, j, k]))
    Z0 = 2.0 * f / (s1 + s2)
    t_ref = np.array([m0[0] * Z0 / f, m0[1] * Z0 / f, Z0])
    return R, t_ref - R @ M0


def _check_in_front(R, t, M) -> None:
    z = M @ R[2] + t[2]
    if np.any(z <= 0):
        raise PoseError(
            "the solution puts object points behind the camera: check the "
            "correspondences and the sign of the image coordinates"
        )


def posit(
    object_points, image_points, focal_px, max_iterations: int = 100, tolerance_px: float = 0.1
) -> PoseResult:
    """POSIT for >= 4 non-coplanar points; the first point is the reference.

    Iterates the scaled-orthographic (POS) step, updating each point's epsilon, until the
    corrected image points move by less than tolerance_px.
    """
    M, m, f = _inputs(object_points, image_points, focal_px)
    rank, B, _ = _object_matrix(M)  # B: the object matrix, pseudo-inverse of A
    if rank < 3:
        raise PoseError("object points are coplanar (or collinear): use posit_coplanar")
    A = M[1:] - M[0]
    x, y = m[1:, 0], m[1:, 1]
    x0, y0 = m[0]
    eps = np.zeros(len(M) - 1)
    prev_x = prev_y = None
    it = 0
    # the loop does only what each iteration needs; orthonormalisation, the translation
    # and the error are made once at the end
    for it in range(1, max_iterations + 1):  # noqa: B007 - the count is returned
        xp = x * (1 + eps) - x0
        yp = y * (1 + eps) - y0
        I, J = B @ xp, B @ yp
        s1, s2 = math.sqrt(I @ I), math.sqrt(J @ J)
        if s1 < 1e-12 or s2 < 1e-12:
            raise PoseError("degenerate image: the points do not spread in the image")
        k = _cross(I, J)
        k *= 1.0 / math.sqrt(k @ k)
        eps = (A @ k) * ((s1 + s2) / (2.0 * f))  # (M_i - M_0) . k / Z0
        if (
            prev_x is not None
            and max(np.abs(xp - prev_x).max(), np.abs(yp - prev_y).max()) < tolerance_px
        ):
            break
        prev_x, prev_y = xp, yp
    R, t = _finish(I, J, s1, s2, m[0], f, M[0])
    _check_in_front(R, t, M)
    return PoseResult(R, t, it, reprojection_rms(R, t, M, m, f), "posit")


def posit_coplanar(
    object_points, image_points, focal_px, max_iterations: int = 100, tolerance_px: float = 0.1
) -> PoseResult:
    """Coplanar POSIT: both poses a planar target allows; the better one (reprojection
    error) first, the other as `alternative`."""
    M, m, f = _inputs(object_points, image_points, focal_px)
    rank, _ = _plane_rank(M)
    if rank < 2:
        raise PoseError("object points are collinear: no pose")
    if _thinness(M) >= 2.5 * THIN:
        raise PoseError("object points are not coplanar: use posit")
    A = M[1:] - M[0]
    B, u = _planar_object_matrix(M)
    results = []
    for branch in (1.0, -1.0):
        eps = np.zeros(len(M) - 1)
        prev = None
        best = None
        it = 0
        for it in range(1, max_iterations + 1):
            xp = m[1:, 0] * (1 + eps) - m[0, 0]
            yp = m[1:, 1] * (1 + eps) - m[0, 1]
            I0, J0 = B @ xp, B @ yp
            # I = I0 + lam u, J = J0 + mu u with |I| = |J| and I . J = 0:
            # (lam + i mu)^2 = |J0|^2 - |I0|^2 - 2 i I0 . J0
            c = complex(J0 @ J0 - I0 @ I0, -2.0 * (I0 @ J0))
            q = np.sqrt(c)
            candidates = []
            for sgn in (branch,) if it == 1 else (1.0, -1.0):
                lam, mu = sgn * q.real, sgn * q.imag
                I, J = I0 + lam * u, J0 + mu * u
                s1, s2 = np.linalg.norm(I), np.linalg.norm(J)
                if s1 < 1e-12 or s2 < 1e-12:
                    continue
                R, t = _finish(I, J, s1, s2, m[0], f, M[0])
                if not np.all(M @ R[2] + t[2] > 0):  # every point in front, not the origin
                    continue
                candidates.append((reprojection_rms(R, t, M, m, f), R, t))
            if not candidates:
                break
            err, R, t = min(candidates, key=lambda c: c[0])
            best = (err, R, t, it)
            eps = A @ R[2] / (R[2] @ M[0] + t[2])  # over the reference point's depth
            corrected = np.stack([xp, yp], axis=1)
            if prev is not None and np.max(np.abs(corrected - prev)) < tolerance_px:
                break
            prev = corrected
        if best is not None and np.all(M @ best[1][2] + best[2][2] > 0):
            results.append(best)
    if not results:
        raise PoseError("no pose puts the planar target in front of the camera")
    results.sort(key=lambda r: r[0])
    poses = [PoseResult(R, t, it, err, "posit_coplanar") for err, R, t, it in results]
    if len(poses) == 2 and np.linalg.norm(poses[0].R - poses[1].R) < 1e-6:
        poses = poses[:1]  # both branches found the same pose: no alternative
    if len(poses) == 2:
        return PoseResult(
            poses[0].R,
            poses[0].t,
            poses[0].iterations,
            poses[0].reprojection_rms_px,
            "posit_coplanar",
            poses[1],
        )
    return poses[0]


def _rodrigues(r: np.ndarray) -> np.ndarray:
    th = float(np.linalg.norm(r))
    if th < 1e-12:
        return np.eye(3)
    k = r / th
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * (K @ K)


def _log_rotation(R: np.ndarray) -> np.ndarray:
    c = max(-1.0, min(1.0, (np.trace(R) - 1) / 2))
    th = math.acos(c)
    if th < 1e-12:
        return np.zeros(3)
    if math.pi - th < 1e-6:  # near pi: from the symmetric part
        w, v = np.linalg.eigh((R + np.eye(3)) / 2)
        return v[:, -1] * th
    return (
        th
        / (2 * math.sin(th))
        * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    )


def refine(
    pose: PoseResult, object_points, image_points, focal_px, iterations: int = 20
) -> PoseResult:
    """Gauss-Newton (Levenberg-Marquardt damped) on the reprojection error from a pose."""
    M, m, f = _inputs(object_points, image_points, focal_px)
    R, t = pose.R.copy(), pose.t.copy()
    lam = 1e-3
    err = reprojection_rms(R, t, M, m, f)
    for _ in range(iterations):
        Xc = M @ R.T + t
        z = Xc[:, 2]
        r = (f * Xc[:, :2] / z[:, None] - m).reshape(-1)
        # Jacobian of the projection w.r.t. a small rotation w (R <- exp(w) R) and t
        Jp = np.zeros((len(M), 2, 3))
        Jp[:, 0, 0] = f / z
        Jp[:, 0, 2] = -f * Xc[:, 0] / z**2
        Jp[:, 1, 1] = f / z
        Jp[:, 1, 2] = -f * Xc[:, 1] / z**2
        Y = Xc - t  # R M: the rotated points, about the camera's origin
        skew = np.zeros((len(M), 3, 3))  # d(Xc)/dw = -[R M]x for R <- exp(w) R
        skew[:, 0, 1], skew[:, 0, 2] = Y[:, 2], -Y[:, 1]
        skew[:, 1, 0], skew[:, 1, 2] = -Y[:, 2], Y[:, 0]
        skew[:, 2, 0], skew[:, 2, 1] = Y[:, 1], -Y[:, 0]
        J = np.concatenate([Jp @ skew, Jp], axis=2).reshape(-1, 6)
        H = J.T @ J
        g = J.T @ r
        while True:
            step = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), g)
            R2 = _rodrigues(step[:3]) @ R
            t2 = t + step[3:]
            e2 = reprojection_rms(R2, t2, M, m, f) if np.all(M @ R2[2] + t2[2] > 0) else math.inf
            if e2 <= err:
                R, t, err, lam = R2, t2, e2, max(lam / 10, 1e-9)
                break
            lam *= 10
            if lam > 1e8:
                break
        if lam > 1e8 or np.linalg.norm(step) < 1e-12:
            break
    return PoseResult(R, t, pose.iterations, err, pose.method + "+refine", pose.alternative)


def solve_pose(object_points, image_points, focal_px, refine_pose: bool = True) -> PoseResult:
    """Automatic choice: coplanar POSIT for planar targets, POSIT otherwise; then refine."""
    M, m, f = _inputs(object_points, image_points, focal_px)
    rank, _ = _plane_rank(M)
    if rank < 2:
        raise PoseError("object points are collinear: no pose")
    pose = posit_coplanar(M, m, f) if _thinness(M) < THIN else posit(M, m, f)
    if not refine_pose:
        return pose
    best = refine(pose, M, m, f)
    if pose.alternative is not None:  # a planar target: refine both, keep the better
        other = refine(pose.alternative, M, m, f)
        if other.reprojection_rms_px < best.reprojection_rms_px:
            best = other
    return best


# ------------------------------------------------------------ the seed's transform chain
def homogeneous(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def vehicle_in_world(
    T_world_box: np.ndarray, T_cam_box: np.ndarray, T_vehicle_cam: np.ndarray
) -> np.ndarray:
    """T_world_vehicle from T_world_box = T_world_vehicle . T_vehicle_cam . T_cam_box."""
    return T_world_box @ np.linalg.inv(T_cam_box) @ np.linalg.inv(T_vehicle_cam)


def position_and_rpy(T: np.ndarray) -> tuple[np.ndarray, tuple[float, float, float]]:
    """Position (m) and (roll, pitch, yaw) in rad of a pose, R = Rz(yaw) Ry(pitch) Rx(roll)."""
    return T[:3, 3].copy(), rpy_from_rotation(T[:3, :3])
