"""An articulated arm as data (static/arms/NAME.json): convex polygonal links joined by
revolute joints, its forward kinematics, and its wireframe as a fixed camera sees it,
with hidden lines removed.

Frames: the base frame is the reference part's (z up); a link's solid is given in its own
frame; joint k turns its child link by theta_k about an axis through an origin, both in
the parent link's frame, so parent <- child = Trans(origin) Rot(axis, theta). The camera
frame is OpenCV's, as in tracking/pose.py: x right, y down, z along the optical axis;
X_cam = T_cam_base X_base. Angles in radians inside, degrees in the file.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from tracking.errors import ArmModelError, CalibrationError

ARM_DIR = Path(__file__).resolve().parents[2] / "static" / "arms"


@dataclass(frozen=True, eq=False)
class Solid:
    """A convex polyhedron in its link's frame: vertices (V, 3) m, faces as vertex index
    loops counter-clockwise seen from outside, edges (E, 2) and each edge's two faces."""

    vertices_m: np.ndarray = field(repr=False)
    faces: tuple[tuple[int, ...], ...] = field(repr=False)
    edges: np.ndarray = field(repr=False)  # (E, 2) vertex indices
    edge_faces: np.ndarray = field(repr=False)  # (E, 2) face indices
    normals: np.ndarray = field(repr=False)  # (F, 3) outward, link frame
    offsets_m: np.ndarray = field(repr=False)  # (F,) plane n . x = offset
    centroids_m: np.ndarray = field(repr=False)  # (F, 3) face centres


@dataclass(frozen=True)
class Joint:
    name: str
    parent: int  # link index (0: the base)
    child: int
    origin_m: tuple[float, float, float]
    axis: tuple[float, float, float]  # unit, in the parent's frame
    limits_rad: tuple[float, float]


@dataclass(frozen=True, eq=False)
class ArmModel:
    name: str
    link_names: tuple[str, ...]
    solids: tuple[Solid, ...]  # index 0: the base, the reference part
    joints: tuple[Joint, ...]  # in chain order: joint k moves link joints[k].child
    end_effector_link: int
    end_effector_m: np.ndarray = field(repr=False)  # (3,) in that link's frame
    envelope: dict = field(repr=False, default_factory=dict)  # as in the file
    park_rad: np.ndarray = field(repr=False, default=None)  # out of the way, for calibration
    moves: np.ndarray = field(repr=False, default=None)  # (J, L): joint j moves link l

    def __post_init__(self) -> None:
        moves = np.zeros((len(self.joints), len(self.solids)), bool)
        for k, j in enumerate(self.joints):
            moves[k, j.child] = True
            for later in self.joints[k + 1 :]:  # chain order: a parent comes first
                if moves[k, later.parent]:
                    moves[k, later.child] = True
        object.__setattr__(self, "moves", moves)

    @property
    def dof(self) -> int:
        return len(self.joints)


# ----------------------------------------------------------------------------- loading
def _box(lo, hi) -> tuple[np.ndarray, list[tuple[int, ...]]]:
    (x0, y0, z0), (x1, y1, z1) = lo, hi
    v = np.array(
        [[x, y, z] for z in (z0, z1) for y in (y0, y1) for x in (x0, x1)], dtype=np.float64
    )  # index = 4 z + 2 y + x
    faces = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    return v, faces


def make_solid(vertices_m, faces) -> Solid:
    """A Solid from vertices and outward face loops; ArmModelError if not closed/convex."""
    V = np.asarray(vertices_m, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3 or len(V) < 4:
        raise ArmModelError(f"a solid needs (V >= 4, 3) vertices, got {V.shape}")
    centre = V.mean(axis=0)
    normals, offsets, owner = [], [], {}
    for fi, loop in enumerate(faces):
        if len(loop) < 3 or max(loop) >= len(V) or min(loop) < 0:
            raise ArmModelError(f"face {fi} {loop} does not index the vertices")
        P = V[list(loop)]
        n = np.cross(P[1] - P[0], P[2] - P[0])
        if np.linalg.norm(n) < 1e-12:
            raise ArmModelError(f"face {fi} is degenerate")
        n /= np.linalg.norm(n)
        if n @ (P[0] - centre) <= 0:
            raise ArmModelError(f"face {fi} is not counter-clockwise seen from outside")
        if np.any((V - P[0]) @ n > 1e-9):
            raise ArmModelError(f"the solid is not convex at face {fi}")
        normals.append(n)
        offsets.append(float(n @ P[0]))
        for a, b in zip(loop, loop[1:] + loop[:1], strict=True):
            owner.setdefault((min(a, b), max(a, b)), []).append(fi)
    if any(len(f) != 2 for f in owner.values()):
        raise ArmModelError("the solid is not closed: every edge must bound two faces")
    keys = sorted(owner)
    return Solid(
        V,
        tuple(tuple(f) for f in faces),
        np.array(keys, dtype=np.int64),
        np.array([owner[k] for k in keys], dtype=np.int64),
        np.array(normals),
        np.array(offsets),
        np.array([V[list(f)].mean(axis=0) for f in faces]),
    )


def load_arm_model(name_or_path: str | Path = "three_joint") -> ArmModel:
    """An arm by name (static/arms/NAME.json) or path; ArmModelError if it is not one."""
    p = Path(name_or_path)
    if not p.exists():
        p = ARM_DIR / f"{name_or_path}.json"
    try:
        doc = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ArmModelError(f"cannot read arm model {name_or_path}: {e}") from e
    try:
        names = [link["name"] for link in doc["links"]]
        solids = []
        for link in doc["links"]:
            if "box_m" in link:
                solids.append(make_solid(*_box(*link["box_m"])))
            else:
                solids.append(make_solid(link["vertices_m"], [tuple(f) for f in link["faces"]]))
        joints = []
        for j in doc["joints"]:
            axis = np.asarray(j["axis"], dtype=np.float64)
            if np.linalg.norm(axis) < 1e-9:
                raise ArmModelError(f"joint {j['name']}: zero axis")
            axis = axis / np.linalg.norm(axis)
            lo, hi = (math.radians(a) for a in j["limits_deg"])
            joints.append(
                Joint(
                    j["name"],
                    names.index(j["parent"]),
                    names.index(j["child"]),
                    tuple(float(v) for v in j["origin_m"]),
                    tuple(float(v) for v in axis),
                    (lo, hi),
                )
            )
        ee = doc["end_effector"]
        model = ArmModel(
            doc["name"],
            tuple(names),
            tuple(solids),
            tuple(joints),
            names.index(ee["link"]),
            np.asarray(ee["point_m"], dtype=np.float64),
            doc.get("envelope", {}),
            np.radians(np.asarray(doc.get("park_deg", [0.0] * len(doc["joints"])), float)),
        )
    except (KeyError, TypeError, ValueError) as e:
        if isinstance(e, ArmModelError):
            raise
        raise ArmModelError(f"arm model {p}: {e!r}") from e
    seen = {0}
    for j in model.joints:  # a chain from the base: every parent placed before its child
        if j.parent not in seen or j.child in seen:
            raise ArmModelError(f"joint {j.name}: its parent must come before its child")
        seen.add(j.child)
    if len(seen) != len(model.solids):
        raise ArmModelError("every link but the base needs exactly one joint")
    return model


HARD_MARGIN_RAD = math.radians(1.0)  # the tracker never reports a joint past its stops


def envelope_joint_limits(model: ArmModel) -> np.ndarray:
    """(J, 2) rad: the safe joint ranges the model file declares (envelope ->
    joint_limits_deg), else the joints' own limits 2° in."""
    env = model.envelope.get("joint_limits_deg")
    if env is None:
        hard = np.array([j.limits_rad for j in model.joints])
        return hard + [2 * HARD_MARGIN_RAD, -2 * HARD_MARGIN_RAD]
    return np.radians(np.asarray(env, dtype=np.float64))


# ------------------------------------------------------------------------ kinematics
def _axis_rotation(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    C = 1.0 - c
    return np.array(
        [
            [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
        ]
    )


def link_transforms(model: ArmModel, joints_rad) -> np.ndarray:
    """(L, 4, 4) base <- link for every link at the joint angles (rad)."""
    q = np.asarray(joints_rad, dtype=np.float64).reshape(-1)
    if len(q) != model.dof:
        raise ValueError(f"need {model.dof} joint angles, got {len(q)}")
    T = np.zeros((len(model.solids), 4, 4))
    T[0] = np.eye(4)
    for k, j in enumerate(model.joints):
        local = np.eye(4)
        local[:3, :3] = _axis_rotation(j.axis, q[k])
        local[:3, 3] = j.origin_m
        T[j.child] = T[j.parent] @ local
    return T


def end_effector_m(model: ArmModel, joints_rad) -> np.ndarray:
    """End-effector position (3,) in the base frame, metres."""
    T = link_transforms(model, joints_rad)[model.end_effector_link]
    return T[:3, :3] @ model.end_effector_m + T[:3, 3]


# ---------------------------------------------------------------------------- camera
@dataclass(frozen=True, eq=False)
class FixedCamera:
    """A stationary pinhole camera: intrinsics K (3x3, px), T_cam_base (4x4), image size."""

    K: np.ndarray
    T_cam_base: np.ndarray
    width: int
    height: int

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """Pixels (..., 2) of camera-frame points (..., 3) in front of the camera."""
        K = self.K
        z = points_cam[..., 2]
        u = K[0, 0] * points_cam[..., 0] / z + K[0, 2]
        v = K[1, 1] * points_cam[..., 1] / z + K[1, 2]
        return np.stack([u, v], axis=-1)


def look_at_camera(
    eye_m, target_m, focal_px: float, width: int = 640, height: int = 480
) -> FixedCamera:
    """A camera at eye_m (base frame) looking at target_m, image rows down the base z."""
    eye, target = np.asarray(eye_m, float), np.asarray(target_m, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("the camera cannot look straight up or down the base z axis")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])  # rows: camera axes in the base frame
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, -R @ eye
    K = np.array([[focal_px, 0, (width - 1) / 2], [0, focal_px, (height - 1) / 2], [0, 0, 1.0]])
    return FixedCamera(K, T, width, height)


# ------------------------------------------------------------------ the wireframe seen
@dataclass(frozen=True, eq=False)
class ModelLines:
    """The visible model edges at one joint state: link, edge index and the visible part
    of each edge as fractions (s0, s1) along it; the image endpoints (K, 2, 2) px."""

    link: np.ndarray  # (K,)
    edge: np.ndarray  # (K,) index into that link's solid.edges
    s: np.ndarray  # (K, 2) visible part, fractions from edge vertex 0 to 1
    endpoints_px: np.ndarray  # (K, 2, 2)

    def __len__(self) -> int:
        return len(self.link)


SAMPLES = np.linspace(0.02, 0.98, 9)  # where an edge is tested for occlusion
_BITS = 1 << np.arange(len(SAMPLES))


def _longest_runs(n: int) -> np.ndarray:
    """(2**n, 2): first and last index of the longest run of set bits, (-1, -1) if none."""
    out = np.full((1 << n, 2), -1, dtype=np.int64)
    for mask in range(1, 1 << n):
        best, start = (0, -1, -1), None
        for i in range(n + 1):
            on = i < n and bool(mask >> i & 1)
            if on and start is None:
                start = i
            if not on and start is not None:
                if i - start > best[0]:
                    best = (i - start, start, i - 1)
                start = None
        out[mask] = best[1:]
    return out


_LONGEST_RUN = _longest_runs(len(SAMPLES))


def _occluders(P: np.ndarray, n: np.ndarray, d: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """(M, S): which camera-frame points P (M, 3) lie behind each convex solid s, whose
    faces n x <= d are rows starts[s]: ... of (n, d): the ray from the camera centre to P
    enters the solid before reaching P."""
    a = P @ n.T  # (M, F): n . P; the ray is t P, inside where t a <= d
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = d[None, :] / a
    t_in = np.maximum.reduceat(np.where(a < 0, ratio, -np.inf), starts, axis=1)
    t_out = np.minimum.reduceat(np.where(a > 0, ratio, np.inf), starts, axis=1)
    parallel_out = np.maximum.reduceat(
        ((np.abs(a) < 1e-15) & (d[None, :] < 0)).astype(np.int8), starts, axis=1
    )
    t_in = np.maximum(t_in, 0.0)
    return (t_in < t_out - 1e-9) & (t_in < 1.0 - 2e-3) & (parallel_out == 0)


def visible_lines(
    model: ArmModel, camera: FixedCamera, joints_rad, links: tuple[int, ...] | None = None
) -> ModelLines:
    """The edges of the given links (default: all but the base) that the camera sees:
    edges of a front-facing face (back-face culling), trimmed to the stretch no other
    link hides (sampled at SAMPLES along the edge); edges less than 2 px long dropped."""
    T_cam = camera.T_cam_base @ link_transforms(model, joints_rad)
    links = tuple(range(1, len(model.solids))) if links is None else links
    Vs, ns, ds = [], [], []
    for k, solid in enumerate(model.solids):
        R, t = T_cam[k][:3, :3], T_cam[k][:3, 3]
        Vs.append(solid.vertices_m @ R.T + t)
        n = solid.normals @ R.T
        ns.append(n)
        ds.append(solid.offsets_m + n @ t)
    starts = np.cumsum([0] + [len(n) for n in ns[:-1]])
    N, D = np.concatenate(ns), np.concatenate(ds)
    own, cands, As, Bs = [], [], [], []
    for k in links:
        solid = model.solids[k]
        R, t = T_cam[k][:3, :3], T_cam[k][:3, 3]
        centres = solid.centroids_m @ R.T + t
        front = np.einsum("ij,ij->i", ns[k], centres) < 0  # the face looks toward the camera
        cand = np.flatnonzero(front[solid.edge_faces].any(axis=1))
        own.append(np.full(len(cand), k))
        cands.append(cand)
        As.append(Vs[k][solid.edges[cand, 0]])
        Bs.append(Vs[k][solid.edges[cand, 1]])
    own, cand = np.concatenate(own), np.concatenate(cands)
    A, B = np.concatenate(As), np.concatenate(Bs)
    P = A[:, None, :] + SAMPLES[None, :, None] * (B - A)[:, None, :]  # (C, S, 3)
    behind = _occluders(P.reshape(-1, 3), N, D, starts)  # (C * S, links)
    behind[np.arange(len(behind)), np.repeat(own, len(SAMPLES))] = False  # not by itself
    hidden = behind.any(axis=1) | (P.reshape(-1, 3)[:, 2] <= 1e-6)
    seen = ~hidden.reshape(P.shape[:2])
    # the longest visible run of samples (a table on the row's bit pattern), widened to
    # the edge's ends when the run reaches the first or last sample
    run = _LONGEST_RUN[seen.astype(np.int64) @ _BITS]
    s0 = np.where(run[:, 0] <= 0, 0.0, SAMPLES[np.maximum(run[:, 0], 0)])
    s1 = np.where(run[:, 1] == len(SAMPLES) - 1, 1.0, SAMPLES[np.maximum(run[:, 1], 0)])
    ends = camera.project(np.stack([A + s0[:, None] * (B - A), A + s1[:, None] * (B - A)], axis=1))
    keep = (run[:, 0] >= 0) & (np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1) >= 2.0)
    return ModelLines(
        own[keep].astype(np.int64),
        cand[keep].astype(np.int64),
        np.column_stack([s0, s1])[keep],
        ends[keep],
    )


def project_model_points(
    model: ArmModel, camera: FixedCamera, joints_rad, link: np.ndarray, points_m: np.ndarray
) -> np.ndarray:
    """Pixels (K, 2) of points (K, 3) given in the frames of links `link` (K,)."""
    T = camera.T_cam_base @ link_transforms(model, joints_rad)  # (L, 4, 4) cam <- link
    Tk = T[link]
    P = np.einsum("kij,kj->ki", Tk[:, :3, :3], points_m) + Tk[:, :3, 3]
    return camera.project(P)


def project_with_jacobian(
    model: ArmModel, camera: FixedCamera, joints_rad, link: np.ndarray, points_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (K, 2) of points (K, 3) in the frames of links `link` (K,), and their
    Jacobian (K, 2, J) px/rad: turning joint j moves a point P it carries by
    axis_j x (P - origin_j), all in the camera frame."""
    q = np.asarray(joints_rad, dtype=np.float64)
    T = camera.T_cam_base @ link_transforms(model, q)
    Tk = T[link]
    P = np.einsum("kij,kj->ki", Tk[:, :3, :3], points_m) + Tk[:, :3, 3]
    x, y, z = P[:, 0], P[:, 1], P[:, 2]
    fx, fy = camera.K[0, 0], camera.K[1, 1]
    px = np.column_stack([fx * x / z + camera.K[0, 2], fy * y / z + camera.K[1, 2]])
    J = np.zeros((len(link), 2, model.dof))
    for j, joint in enumerate(model.joints):
        Tp = T[joint.parent]
        axis = Tp[:3, :3] @ joint.axis
        origin = Tp[:3, :3] @ joint.origin_m + Tp[:3, 3]
        r = (P - origin) * model.moves[j, link][:, None]  # zero for points it does not carry
        a0, a1, a2 = axis
        dP = np.column_stack(
            [a1 * r[:, 2] - a2 * r[:, 1], a2 * r[:, 0] - a0 * r[:, 2], a0 * r[:, 1] - a1 * r[:, 0]]
        )
        J[:, 0, j] = fx * (dP[:, 0] / z - x * dP[:, 2] / (z * z))
        J[:, 1, j] = fy * (dP[:, 1] / z - y * dP[:, 2] / (z * z))
    return px, J


def points_on_edges(
    model: ArmModel, link: np.ndarray, edge: np.ndarray, s: np.ndarray
) -> np.ndarray:
    """(P, 3): the points at fractions s (P,) along edges `edge` (P,) of links `link`
    (P,), in each link's frame."""
    out = np.empty((len(link), 3))
    for k in np.unique(link):
        sel = link == k
        solid = model.solids[k]
        ends = solid.vertices_m[solid.edges[edge[sel]]]  # (n, 2, 3)
        out[sel] = ends[:, 0] + s[sel, None] * (ends[:, 1] - ends[:, 0])
    return out


def edge_points_m(model: ArmModel, lines: ModelLines) -> np.ndarray:
    """(K, 2, 3): the visible ends of each model line in its link's frame."""
    return np.stack(
        [points_on_edges(model, lines.link, lines.edge, lines.s[:, i]) for i in (0, 1)], axis=1
    )


def _dark_first(image: np.ndarray, grid: np.ndarray) -> bool:
    """Whether the square diagonally before grid[0, 0] is darker than the one beside it."""
    c0, step_col, step_row = grid[0, 0], grid[0, 1] - grid[0, 0], grid[1, 0] - grid[0, 0]

    def grey(p):
        x, y = int(round(p[0])), int(round(p[1]))
        return float(image[max(0, y - 1) : y + 2, max(0, x - 1) : x + 2].mean())

    return grey(c0 - 0.5 * step_col - 0.5 * step_row) < grey(c0 - 0.5 * step_col + 0.5 * step_row)


def _refined_corners(img: np.ndarray, corners: np.ndarray, pattern) -> np.ndarray:
    """Corners refined by cv2.cornerSubPix in a window a third of the board's squares
    (a fixed window is too small for large squares and reaches the next corner on small
    ones); a corner that moves a quarter of a square is left where it was."""
    cols, rows = pattern
    g = corners.reshape(rows, cols, 2).astype(np.float64)
    step = float(
        np.median(
            np.r_[
                np.linalg.norm(np.diff(g, axis=0), axis=2).ravel(),
                np.linalg.norm(np.diff(g, axis=1), axis=2).ravel(),
            ]
        )
    )
    win = int(np.clip(round(0.3 * step), 2, 8))
    ref = cv2.cornerSubPix(
        img,
        corners.reshape(-1, 1, 2).astype(np.float32).copy(),
        (win, win),
        (-1, -1),
        (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 0.001),
    ).reshape(-1, 2)
    moved = np.linalg.norm(ref - corners, axis=1) > 0.25 * step
    ref[moved] = corners[moved]
    return ref.astype(np.float64)


def find_chessboard(image: np.ndarray, pattern: tuple[int, int]) -> np.ndarray:
    """The board's inner corners (N, 2) px, in OpenCV's order (any of the four the
    detectors give). findChessboardCornersSB first (it finds small, soft boards and boards
    whose white margin is partly hidden), then findChessboardCorners with sub-pixel
    refinement, then both on the image doubled (squares of a few pixels)."""
    flags = cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
    for scale in (1, 2):
        img = (
            image
            if scale == 1
            else cv2.resize(image, None, fx=2, fy=2, interpolation=cv2.INTER_CUBIC)
        )
        found, corners = cv2.findChessboardCornersSB(img, pattern, flags=flags)
        if not found:
            found, corners = cv2.findChessboardCorners(img, pattern)
        if found:
            c = _refined_corners(img, corners.reshape(-1, 2), pattern)
            # pixel centres at integers: a doubled image's (2u + 0.5) is u's
            return (c + 0.5) / scale - 0.5
    raise CalibrationError(f"no {pattern[0]}x{pattern[1]} chessboard (inner corners) in the image")


def camera_from_chessboard(
    image: np.ndarray, K: np.ndarray, pattern: tuple[int, int], board_points_base: np.ndarray
) -> FixedCamera:
    """The fixed camera's pose from one image of a chessboard whose inner corners
    (OpenCV's order, pattern = (columns, rows)) lie at board_points_base (N, 3) in the
    arm's base frame, on its z = 0 plane: find_chessboard (both of OpenCV's detectors),
    IPPE inside RANSAC, then Levenberg-Marquardt on the corners that agree (at least
    80 %). The square diagonally before the first corner is the dark one. K: intrinsics
    (3x3, px), no distortion. In place of the seed's Tsai step."""
    corners = find_chessboard(image, pattern)
    obj = np.asarray(board_points_base, dtype=np.float64)
    if len(obj) != len(corners):
        raise CalibrationError(f"{len(corners)} corners found, {len(obj)} expected")
    # OpenCV may start from any corner of the board and run its rows either way. Of the
    # four orders of the grid, the mirrored two fit only a camera behind the board (under
    # the table: the board's face is base +z), and the half-turn puts a light square
    # where the dark one is
    cols, rows = pattern
    grid = corners.reshape(rows, cols, 2).astype(np.float64)
    best = None
    for order in (grid, grid[::-1], grid[:, ::-1], grid[::-1, ::-1]):
        pts = order.reshape(-1, 2)
        # a corner the detector put on the wrong crossing (noise) must not bend the pose
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            obj, pts, K, None, reprojectionError=2.0, flags=cv2.SOLVEPNP_IPPE
        )
        if not ok or inl is None or len(inl) < 0.8 * len(obj):
            continue
        inl = inl.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(obj[inl], pts[inl], K, None, rvec, tvec)
        proj = cv2.projectPoints(obj[inl], rvec, tvec, K, None)[0].reshape(-1, 2)
        rms = float(np.sqrt(((proj - pts[inl]) ** 2).sum(axis=1).mean()))
        R = cv2.Rodrigues(rvec)[0]
        above = float((-R.T @ tvec.ravel())[2]) > 0  # the camera on the board's face side
        key = (rms > 2.0 or not above, not _dark_first(image, order), rms)
        if best is None or key < best[0]:
            best = (key, rvec, tvec)
    if best is None or best[0][0]:
        raise CalibrationError("no rigid pose fits the chessboard's corners")
    _, rvec, tvec = best
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.ravel()
    h, w = image.shape[:2]
    return FixedCamera(np.asarray(K, dtype=np.float64), T, w, h)
