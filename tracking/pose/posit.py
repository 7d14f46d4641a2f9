"""Pose of a known object from one image: POSIT (DeMenthon & Davis), coplanar POSIT
(Oberkampf, DeMenthon & Davis), an optional reprojection refinement, and the seed's
chain of homogeneous transforms (box -> camera -> vehicle -> world).

Camera frame: x right, y down, z forward (the optical axis), as OpenCV. Image points
are pixels relative to the principal point (x right, y down); focal length in pixels.
A pose maps object points into the camera: X_cam = R X_obj + t.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from tracking.errors import PoseError
from tracking.frames import rpy_from_rotation


@dataclass(frozen=True, eq=False)
class PoseResult:
    """Object -> camera pose: X_cam = R @ X_obj + t."""

    R: np.ndarray = field(repr=False)
    t: np.ndarray
    iterations: int
    reprojection_rms_px: float
    method: str
    alternative: PoseResult | None = field(default=None, repr=False)  # coplanar: the other pose
    branch: str = ""  # coplanar: the start whose fixed point this is
    ambiguity: float = 0.0  # coplanar: this RMS / the alternative's (1: indistinguishable)

    @property
    def ambiguous(self) -> bool:
        """The other pose of a planar target fits nearly as well: do not trust the choice."""
        return self.ambiguity >= AMBIGUOUS_RATIO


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
    # one sum each: a NaN or an infinity (or values so large they overflow) shows in it
    if not (math.isfinite(float(M.sum()) + float(m.sum())) and math.isfinite(f) and f > 0):
        raise PoseError("points and focal length must be finite (and the focal length > 0)")
    return M, m, f


@dataclass(frozen=True, eq=False)
class _ObjectModel:
    """What POSIT needs of an object, computed once per object (one SVD of the spread
    about the first point): the object matrix is the same for every image."""

    A: np.ndarray  # (N-1, 3) spread about the reference point
    rank: int
    thinness: float  # smallest / largest singular value: 0 for a planar object
    B: np.ndarray  # (3, N-1) pseudo-inverse of A (full rank)
    normal: np.ndarray  # (3,) the thinnest direction: the plane's normal
    max_spread: float  # max |M_i - M_0|
    # the coplanar solver's reference is the centroid, a point of no image: its image is
    # solved for with the pose, so that no one noisy point is taken as exact
    centroid: np.ndarray  # (3,)
    A_centred: np.ndarray  # (N, 3) spread about the centroid
    B_centred: np.ndarray  # (3, N) rank-2 pseudo-inverse of A_centred
    in_plane: np.ndarray  # (2, 3) the plane's two axes (the largest spreads)


_MODELS: dict[bytes, _ObjectModel] = {}


def _object_model(M: np.ndarray) -> _ObjectModel:
    key = M.tobytes()
    model = _MODELS.get(key)
    if model is None:
        A = M[1:] - M[0]
        U, s, vt = np.linalg.svd(A, full_matrices=False)
        if s[0] <= 0:
            rank, thin = 0, 0.0
            B = np.zeros((3, len(A)))
        else:
            keep = s > 1e-6 * s[0]
            rank = int(keep.sum())
            thin = float(s[2] / s[0]) if len(s) == 3 else 0.0
            B = (vt[keep].T / s[keep]) @ U[:, keep].T
        normal = vt[-1] if len(vt) == 3 else np.cross(vt[0], vt[1])
        spread = float(np.sqrt((A * A).sum(axis=1)).max()) if len(A) else 0.0
        centroid = M.mean(axis=0)
        Ac = M - centroid
        Uc, sc, vc = np.linalg.svd(Ac, full_matrices=False)
        if rank >= 2:
            Bc = (vc[:2].T / sc[:2]) @ Uc[:, :2].T
        else:
            Bc = np.zeros((3, len(M)))
        in_plane = vc[:2]
        for a in (A, B, normal, centroid, Ac, Bc, in_plane):
            a.flags.writeable = False  # shared between calls
        model = _ObjectModel(A, rank, thin, B, normal, spread, centroid, Ac, Bc, in_plane)
        if len(_MODELS) > 64:  # a handful of targets in practice; never grow unbounded
            _MODELS.clear()
        _MODELS[key] = model
    return model


THIN = 0.02  # spread across / along below this: treat the object as planar


def _reprojection(R, t, M, m, f) -> tuple[np.ndarray, np.ndarray, float]:
    """Camera-frame points (N, 3), image residuals (N, 2) in px and their RMS; the RMS is
    infinite when a point is not in front of the camera."""
    Xc = np.dot(M, R.T)
    Xc += t
    z = Xc[:, 2:3]
    if z.min() <= 0:
        return Xc, Xc[:, :2], math.inf
    d = Xc[:, :2] / z
    d *= f
    d -= m
    return Xc, d, math.sqrt(np.vdot(d, d) / len(M))


def reprojection_rms(R, t, object_points, image_points, focal_px) -> float:
    """RMS reprojection error (px) of a pose; infinite when a point is not in front."""
    M = np.asarray(object_points, dtype=np.float64)
    m = np.asarray(image_points, dtype=np.float64)
    return _reprojection(np.asarray(R, float), np.asarray(t, float), M, m, float(focal_px))[2]


def _unit_cross(a: list[float], b: list[float]) -> list[float]:
    """Unit 3-vector a x b, on Python floats: numpy's per-call cost dominates at this size."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    k = [a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0]
    n = math.sqrt(k[0] * k[0] + k[1] * k[1] + k[2] * k[2])
    return [k[0] / n, k[1] / n, k[2] / n]


def _orthonormal_rows(i: list[float], j: list[float]) -> list[list[float]]:
    """The rotation (rows) whose first two rows are the orthonormal pair nearest to the
    unit vectors i, j: both turned apart, symmetrically, about their bisector."""
    c0, c1, c2 = i[0] + j[0], i[1] + j[1], i[2] + j[2]
    d0, d1, d2 = i[0] - j[0], i[1] - j[1], i[2] - j[2]
    nc = 1.0 / math.sqrt(2.0 * (c0 * c0 + c1 * c1 + c2 * c2))
    nd = 1.0 / math.sqrt(2.0 * (d0 * d0 + d1 * d1 + d2 * d2))
    r1 = [c0 * nc + d0 * nd, c1 * nc + d1 * nd, c2 * nc + d2 * nd]
    r2 = [c0 * nc - d0 * nd, c1 * nc - d1 * nd, c2 * nc - d2 * nd]
    return [r1, r2, _unit_cross(r1, r2)]


def _finish(I, J, s1, s2, m0, f, M0):
    """Rotation and translation from a POS step. POSIT's translation points at the
    reference point M0; the object frame's origin is at t = T_ref - R M0."""
    rows = _orthonormal_rows([I[0] / s1, I[1] / s1, I[2] / s1], [J[0] / s2, J[1] / s2, J[2] / s2])
    Z0 = 2.0 * f / (s1 + s2)
    x0, y0 = m0.tolist()
    p0, p1, p2 = M0.tolist()
    (a, b, c), (d, e, g), (h, i, k) = rows
    t = [
        x0 * Z0 / f - (a * p0 + b * p1 + c * p2),
        y0 * Z0 / f - (d * p0 + e * p1 + g * p2),
        Z0 - (h * p0 + i * p1 + k * p2),
    ]
    return np.array(rows), np.array(t)


def posit(
    object_points, image_points, focal_px, max_iterations: int = 100, tolerance_px: float = 0.1
) -> PoseResult:
    """POSIT for >= 4 non-coplanar points; the first point is the reference.

    Iterates the scaled-orthographic (POS) step, updating each point's epsilon, until the
    corrected image points move by less than tolerance_px.
    """
    M, m, f = _inputs(object_points, image_points, focal_px)
    model = _object_model(M)
    if model.rank < 3:
        raise PoseError("object points are coplanar (or collinear): use posit_coplanar")
    B, m0 = model.B, m[0]
    # I = B (x (1 + eps) - x0) with eps = A k / Z0 is I0 + Gx (k / Z0): I0, J0 and the
    # 3x3 Gx, Gy are made once per image, in one product, so that an iteration is a
    # few scalar operations (numpy's per-call cost would dominate at this size)
    n1 = len(M) - 1
    C = np.empty((n1, 8))
    np.multiply(model.A, m[1:, 0:1], out=C[:, 0:3])
    np.multiply(model.A, m[1:, 1:2], out=C[:, 3:6])
    np.subtract(m[1:], m0, out=C[:, 6:8])
    (
        (gx00, gx01, gx02, gy00, gy01, gy02, i0, j0),
        (gx10, gx11, gx12, gy10, gy11, gy12, i1, j1),
        (gx20, gx21, gx22, gy20, gy21, gy22, i2, j2),
    ) = (B @ C).tolist()
    # a corrected point moves by x_i A_i . d(k / Z0): at most reach * |d(k / Z0)|, with
    # reach bounded by the largest image coordinate times the largest spread
    lo, hi, _, _ = cv2.minMaxLoc(m)
    reach = max(hi, -lo) * model.max_spread
    half_over_f = 0.5 / f
    kx = ky = kz = 0.0  # k / Z0; zero: epsilon = 0, scaled orthography, at first
    it = 0
    for it in range(1, max_iterations + 1):  # noqa: B007 - the count is returned
        I = [
            i0 + gx00 * kx + gx01 * ky + gx02 * kz,
            i1 + gx10 * kx + gx11 * ky + gx12 * kz,
            i2 + gx20 * kx + gx21 * ky + gx22 * kz,
        ]
        J = [
            j0 + gy00 * kx + gy01 * ky + gy02 * kz,
            j1 + gy10 * kx + gy11 * ky + gy12 * kz,
            j2 + gy20 * kx + gy21 * ky + gy22 * kz,
        ]
        s1 = math.sqrt(I[0] * I[0] + I[1] * I[1] + I[2] * I[2])
        s2 = math.sqrt(J[0] * J[0] + J[1] * J[1] + J[2] * J[2])
        if s1 < 1e-12 or s2 < 1e-12:
            raise PoseError("degenerate image: the points do not spread in the image")
        k0, k1, k2 = _unit_cross(I, J)
        scale = (s1 + s2) * half_over_f  # 1 / Z0
        n0, n1_, n2 = k0 * scale, k1 * scale, k2 * scale
        d0, d1, d2 = n0 - kx, n1_ - ky, n2 - kz
        # stop when the next correction would move no image point by tolerance_px
        if math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) * reach < tolerance_px:
            break
        kx, ky, kz = n0, n1_, n2
    R, t = _finish(I, J, s1, s2, m0, f, M[0])
    return _checked_result(R, t, it, M, m, f, "posit")


def _checked_result(R, t, iterations, M, m, f, method) -> PoseResult:
    """The pose with its reprojection error, refused when it puts a point behind the camera."""
    err = _reprojection(R, t, M, m, f)[2]
    if err == math.inf:
        raise PoseError(
            "the solution puts object points behind the camera: check the "
            "correspondences and the sign of the image coordinates"
        )
    return PoseResult(R, t, iterations, err, method)


AMBIGUOUS_RATIO = 0.8  # best / other RMS above this: the planar ambiguity is not settled


class _CoplanarImage:
    """The per-image sums of coplanar POSIT with the centroid as reference, made once per
    image: with corrections eps = A w (w = k / Zc), I0 = B (x (1 + eps)) = i0 + Gx w,
    J0 = j0 + Gy w, and the centroid's image (x (1 + eps)).mean() = c0 + Gc w. A step is
    then a few dozen scalar operations, on Python floats (numpy's per-call cost would
    be most of it at this size)."""

    def __init__(self, model: _ObjectModel, m: np.ndarray, f: float) -> None:
        B, A = model.B_centred, model.A_centred
        x, y = m[:, 0], m[:, 1]
        xA, yA = x[:, None] * A, y[:, None] * A
        self.i0, self.j0 = (B @ x).tolist(), (B @ y).tolist()
        self.Gx, self.Gy = (B @ xA).tolist(), (B @ yA).tolist()
        self.c0 = m.mean(axis=0)
        self.Gc = np.stack([xA.mean(axis=0), yA.mean(axis=0)])
        self.u = model.normal.tolist()
        self.f = f

    def step(self, w, near):
        """One POS step at w (3 floats): (the next w, I, J, |I|, |J|) of the candidate
        nearest `near` (a unit direction of k, or for the first step a sign), or None.

        I = I0 + lam u, J = J0 + mu u with |I| = |J| and I . J = 0:
        (lam + i mu)^2 = |J0|^2 - |I0|^2 - 2 i I0 . J0, two signs: the planar ambiguity."""
        w0, w1, w2 = w
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = self.Gx
        (d0, d1, d2), (e0, e1, e2), (g0, g1, g2) = self.Gy
        i = (
            self.i0[0] + a0 * w0 + a1 * w1 + a2 * w2,
            self.i0[1] + b0 * w0 + b1 * w1 + b2 * w2,
            self.i0[2] + c0 * w0 + c1 * w1 + c2 * w2,
        )
        j = (
            self.j0[0] + d0 * w0 + d1 * w1 + d2 * w2,
            self.j0[1] + e0 * w0 + e1 * w1 + e2 * w2,
            self.j0[2] + g0 * w0 + g1 * w1 + g2 * w2,
        )
        ii = i[0] * i[0] + i[1] * i[1] + i[2] * i[2]
        jj = j[0] * j[0] + j[1] * j[1] + j[2] * j[2]
        ij = i[0] * j[0] + i[1] * j[1] + i[2] * j[2]
        q = cmath.sqrt(complex(jj - ii, -2.0 * ij))
        u0, u1, u2 = self.u
        best = None
        for sign in (1.0, -1.0):
            lam, mu = sign * q.real, sign * q.imag
            I = (i[0] + lam * u0, i[1] + lam * u1, i[2] + lam * u2)
            J = (j[0] + mu * u0, j[1] + mu * u1, j[2] + mu * u2)
            s1 = math.sqrt(I[0] * I[0] + I[1] * I[1] + I[2] * I[2])
            s2 = math.sqrt(J[0] * J[0] + J[1] * J[1] + J[2] * J[2])
            k0 = I[1] * J[2] - I[2] * J[1]
            k1 = I[2] * J[0] - I[0] * J[2]
            k2 = I[0] * J[1] - I[1] * J[0]
            nk = math.sqrt(k0 * k0 + k1 * k1 + k2 * k2)
            if s1 < 1e-12 or s2 < 1e-12 or nk < 1e-12:
                continue
            if isinstance(near, float):
                score = sign * near
            else:
                score = (k0 * near[0] + k1 * near[1] + k2 * near[2]) / nk
            if best is None or score > best[0]:
                z = (s1 + s2) / (2.0 * self.f) / nk  # w = k / Zc with k unit, 1/Zc = |I| / f
                best = (score, (k0 * z, k1 * z, k2 * z), I, J, s1, s2)
        return None if best is None else best[1:]


def _homography_seed(M: np.ndarray, m: np.ndarray, f: float, model: _ObjectModel):
    """w = k / Zc of the pose that the plane's homography (DLT) gives, or None: a
    perspective start beside the scaled-orthographic ones."""
    e1, e2 = model.in_plane
    ab = model.A_centred @ model.in_plane.T  # plane coordinates about the centroid
    H, _ = cv2.findHomography(ab, m / f, 0)  # least squares over all points, normalised
    if H is None:
        return None
    h1, h2, h3 = H[:, 0], H[:, 1], H[:, 2]
    n1, n2 = math.sqrt(h1 @ h1), math.sqrt(h2 @ h2)
    Zc = 2.0 * h3[2] / (n1 + n2)  # the centroid's depth, up to the sign of H
    if not (math.isfinite(Zc) and n1 > 0 and n2 > 0 and Zc != 0):
        return None
    if Zc < 0:
        h1, h2, Zc = -h1, -h2, -Zc
    rows = _orthonormal_rows((h1 / n1).tolist(), (h2 / n2).tolist())
    R = np.array(rows).T @ np.stack([e1, e2, np.cross(e1, e2)])  # object -> camera
    return tuple((R[2] / Zc).tolist())


def _solve3(cols, b) -> list[float] | None:
    """x with [cols] x = b (a 3 x 3 system given by its columns), by Cramer's rule on
    floats; None when singular."""
    (a, d, g), (b1, e, h), (c, f, i) = cols
    det = a * (e * i - f * h) - b1 * (d * i - f * g) + c * (d * h - e * g)
    if abs(det) < 1e-300 or not math.isfinite(det):
        return None
    x, y, z = b
    return [
        (x * (e * i - f * h) - b1 * (y * i - f * z) + c * (y * h - e * z)) / det,
        (a * (y * i - f * z) - x * (d * i - f * g) + c * (d * z - y * g)) / det,
        (a * (e * z - y * h) - b1 * (d * z - y * g) + x * (d * h - e * g)) / det,
    ]


def _unit(w) -> tuple[float, float, float]:
    n = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
    return (w[0] / n, w[1] / n, w[2] / n)


def _fixed_point(img: _CoplanarImage, A, reach, w, near, max_iterations, tolerance_px):
    """Coplanar POSIT from one start to its fixed point w = h(w), by Newton's method on
    h(w) - w with the candidate kept by continuity (the plain iteration w <- h(w) can
    circle a fixed point for a hundred steps, or leave one that repels it). Stops when
    the last step moves the corrected image points by under tolerance_px. Returns
    (w, I, J, |I|, |J|, iterations) or None."""
    first = img.step(w, near)
    if first is None:
        return None
    w = first[0]
    here = None  # h(w) with the candidate nearest w's direction, when already known
    it = 1
    for it in range(2, max_iterations + 1):  # noqa: B007 - the count is returned
        k = _unit(w)
        if here is None:
            here = img.step(w, k)
            if here is None:
                return None
        hw = here[0]
        G = (hw[0] - w[0], hw[1] - w[1], hw[2] - w[2])
        # the Jacobian of h(w) - w by differences
        h = 1e-7 * math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        cols = []
        for c in range(3):
            wc = list(w)
            wc[c] += h
            probe = img.step(wc, k)
            if probe is None:
                return None
            cols.append([(probe[0][r] - hw[r]) / h - (r == c) for r in range(3)])
        delta = _solve3(cols, G) or [-g for g in G]
        g0 = G[0] * G[0] + G[1] * G[1] + G[2] * G[2]
        new, here = hw, None  # the plain step, when no Newton step lowers the residual
        lam = 1.0
        while lam > 1e-3:
            trial = (w[0] - lam * delta[0], w[1] - lam * delta[1], w[2] - lam * delta[2])
            probe = img.step(trial, k)
            if probe is not None:
                r = [probe[0][c] - trial[c] for c in range(3)]
                if r[0] * r[0] + r[1] * r[1] + r[2] * r[2] < g0:
                    new, here = trial, probe
                    break
            lam *= 0.5
        # a corrected image point x_i (1 + eps_i) moves by |x_i| |A_i . dw|
        dw = np.array([new[0] - w[0], new[1] - w[1], new[2] - w[2]])
        moved = float(np.max(reach * np.abs(A @ dw)))
        w = new
        if moved < tolerance_px:
            break
    final = img.step(w, _unit(w))
    return None if final is None else (*final, it)


def posit_coplanar(
    object_points, image_points, focal_px, max_iterations: int = 100, tolerance_px: float = 0.1
) -> PoseResult:
    """Coplanar POSIT (Oberkampf, DeMenthon & Davis): both poses a planar target allows.

    The reference is the points' centroid, whose image is solved for with the pose.
    Both branches of the first scaled-orthographic step, and a start from the plane's
    homography, are followed to their fixed points; the poses are then ranked by their
    reprojection error after convergence: the better one is returned, the other as
    `alternative`. `branch` names the start that reached it ("sop+", "sop-" or
    "homography"); `ambiguity` is its RMS over the other's (near 1: the planar
    ambiguity is not settled, and `ambiguous` says so).
    """
    M, m, f = _inputs(object_points, image_points, focal_px)
    model = _object_model(M)
    if model.rank < 2:
        raise PoseError("object points are collinear: no pose")
    if model.thinness >= 2.5 * THIN:
        raise PoseError("object points are not coplanar: use posit")
    img = _CoplanarImage(model, m, f)
    reach = np.abs(m).max(axis=1)
    starts = [("sop+", (0.0, 0.0, 0.0), 1.0), ("sop-", (0.0, 0.0, 0.0), -1.0)]
    seed = _homography_seed(M, m, f, model)
    if seed is not None:
        starts.append(("homography", seed, _unit(seed)))
    found: list[tuple[float, np.ndarray, np.ndarray, int, str, np.ndarray]] = []
    for name, w0, near in starts:
        out = _fixed_point(img, model.A_centred, reach, w0, near, max_iterations, tolerance_px)
        if out is None:
            continue
        w, I, J, s1, s2, it = out
        centre = img.c0 + img.Gc @ np.array(w)
        R, t = _finish(I, J, s1, s2, centre, f, model.centroid)
        Xc, d, err = _reprojection(R, t, M, m, f)
        if err == math.inf:
            continue
        # the same fixed point from another start: its image within the tolerance
        if not any(np.abs(d - p[5]).max() < tolerance_px for p in found):
            found.append((err, R, t, it, name, d))
    if not found:
        raise PoseError("no pose puts the planar target in front of the camera")
    found.sort(key=lambda p: p[0])
    err, R, t, it, name, _ = found[0]
    if len(found) == 1:
        return PoseResult(R, t, it, err, "posit_coplanar", branch=name)
    e2, R2, t2, it2, name2, _ = found[1]
    other = PoseResult(R2, t2, it2, e2, "posit_coplanar", branch=name2)
    return PoseResult(
        R, t, it, err, "posit_coplanar", other, branch=name, ambiguity=err / max(e2, 1e-300)
    )


def refine(
    pose: PoseResult, object_points, image_points, focal_px, iterations: int = 20
) -> PoseResult:
    """Levenberg-Marquardt on the reprojection error (px) from a pose, over a rotation
    increment (R <- exp(w) R) and the translation; stops when the error stops falling."""
    M, m, f = _inputs(object_points, image_points, focal_px)
    R, t = pose.R, pose.t
    Xc, d, err = _reprojection(R, t, M, m, f)
    lam = 1e-3
    for _ in range(iterations):
        # d(u, v)/d(Xc): rows a_u = (p, 0, qx), a_v = (0, p, qy) with p = f/z, q = -f x/z^2;
        # a point moves by dXc = w x Y (Y = R M), so d(u)/dw = Y x a_u, written out
        # (np.cross costs more than all the rest at this size)
        x, y, z = Xc.T
        Y0, Y1, Y2 = (Xc - t).T
        p = f / z
        qx, qy = -p * x / z, -p * y / z
        J = np.zeros((len(M), 2, 6))
        J[:, 0, 0], J[:, 0, 1], J[:, 0, 2] = Y1 * qx, Y2 * p - Y0 * qx, -Y1 * p
        J[:, 1, 0], J[:, 1, 1], J[:, 1, 2] = Y1 * qy - Y2 * p, -Y0 * qy, Y0 * p
        J[:, 0, 3] = J[:, 1, 4] = p
        J[:, 0, 5], J[:, 1, 5] = qx, qy
        J = J.reshape(-1, 6)
        H = J.T @ J
        g = J.T @ d.reshape(-1)
        improved = False
        while lam <= 1e8:
            # the damped normal equations are symmetric positive definite: Cholesky, in
            # OpenCV (np.linalg.solve's per-call overhead is ten times the solve here)
            damped = H.copy()
            damped.flat[::7] *= 1.0 + lam  # Marquardt: lam scales the diagonal
            damped.flat[::7] += 1e-12
            ok, step = cv2.solve(damped, -g[:, None], flags=cv2.DECOMP_CHOLESKY)
            if not ok:  # not positive definite at this damping: damp more
                lam *= 10
                continue
            step = step.ravel()
            R2 = cv2.Rodrigues(step[:3])[0] @ R
            t2 = t + step[3:]
            Xc2, d2, e2 = _reprojection(R2, t2, M, m, f)
            if e2 <= err:
                improved = err - e2 > 1e-9 * err  # a real gain: worth another iteration
                R, t, Xc, d, err, lam = R2, t2, Xc2, d2, e2, max(lam / 10, 1e-9)
                break
            lam *= 10
        if not improved:
            break
    return PoseResult(
        R,
        t,
        pose.iterations,
        err,
        pose.method + "+refine",
        pose.alternative,
        pose.branch,
        pose.ambiguity,
    )


def solve_pose(object_points, image_points, focal_px, refine_pose: bool = True) -> PoseResult:
    """Automatic choice: coplanar POSIT for planar targets, POSIT otherwise; then refine."""
    M, m, f = _inputs(object_points, image_points, focal_px)
    model = _object_model(M)
    if model.rank < 2:
        raise PoseError("object points are collinear: no pose")
    pose = posit_coplanar(M, m, f) if model.thinness < THIN else posit(M, m, f)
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
