"""Automatic corners of a bright convex object (the POSIT experiment's white box) in a
grey image, with sub-pixel edges, and their labels (which model corner is which).

1. The object's silhouette: the largest compact bright blob (several thresholds tried,
   brightest first), its convex hull simplified to a polygon.
2. Each polygon edge re-measured on the image gradient, to sub-pixel, and fitted as a
   line; the corners are the intersections of neighbouring lines (no threshold bias).
3. Labels: a convex solid seen from anywhere shows one of a few silhouettes (its
   "aspects": cyclic sequences of model corners). Every aspect with as many corners as
   the polygon, at every cyclic shift, is solved by POSIT; a labelling is kept only if
   the pose it gives reproduces the same silhouette; the best few are refined, and the
   one with the smallest refined reprojection error wins.

Image pixels: x right, y down, origin at the top-left pixel's centre. Poses and the
focal length are as in tracking/pose.py (points relative to the principal point).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from itertools import combinations

import cv2
import numpy as np

from tracking.errors import CornersNotFound, PoseError
from tracking.pose.posit import PoseResult, refine, solve_pose


@dataclass(frozen=True, eq=False)
class CornerDetection:
    """Silhouette corners (image pixels, sub-pixel) and the model corner each one is."""

    corners_px: np.ndarray = field(repr=False)  # (K, 2)
    labels: np.ndarray  # (K,) indices into the model's corners
    pose: PoseResult  # object -> camera, from these corners


def box_corners(size_m: tuple[float, float, float]) -> np.ndarray:
    """The 8 corners (m) of a box with one corner at the origin and edges along +x, +y, +z."""
    sx, sy, sz = size_m
    return np.array(
        [[x, y, z] for x in (0.0, sx) for y in (0.0, sy) for z in (0.0, sz)], dtype=np.float64
    )


# ------------------------------------------------------------------------ silhouette
def silhouette_polygon(gray: np.ndarray, min_area_px: float = 150.0) -> np.ndarray:
    """Convex polygon (K, 2) around the largest compact bright blob, corners to sub-pixel.

    Raises CornersNotFound when no blob is large and convex enough."""
    if gray.ndim != 2:
        raise CornersNotFound(f"need a grey image, got shape {gray.shape}")
    g = gray.astype(np.float32)
    hull = _bright_blob_hull(gray, min_area_px)
    perimeter = cv2.arcLength(hull, True)
    best = None
    # fine first, so a corner seen nearly flat is kept; a spurious extra corner from pixel
    # noise is what the labelling tolerates, a missing real one is not
    for frac in (0.006, 0.01, 0.015, 0.02, 0.03):
        best = cv2.approxPolyDP(hull, frac * perimeter, True).reshape(-1, 2).astype(np.float64)
        if len(best) <= 7:
            break
    if best is None or len(best) < 4:
        raise CornersNotFound("the bright blob has no corners")
    return _refine_polygon(g, best)


def _bright_blob_hull(gray: np.ndarray, min_area_px: float) -> np.ndarray:
    top = float(np.percentile(gray, 99.9))
    bottom = float(np.median(gray))
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
    grow = np.ones((3, 3), np.uint8)
    for frac in (0.85, 0.75, 0.65):  # brightest first: textured ground joins in lower down
        level = bottom + frac * (top - bottom)
        raw = (gray > level).astype(np.uint8)
        # the opening finds the blob without specks; it also rounds off sharp corners and
        # thin faces seen edge-on, so the blob is then grown back inside the raw mask
        opened = cv2.morphologyEx(raw, cv2.MORPH_OPEN, kernel)
        contours, _ = cv2.findContours(opened, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        scored = []
        for c in contours:
            area = cv2.contourArea(c)
            if area < min_area_px:
                continue
            solidity = area / max(cv2.contourArea(cv2.convexHull(c)), 1e-9)
            if solidity > 0.9:
                scored.append((area, c))
        if not scored:
            continue
        blob = np.zeros_like(raw)
        cv2.drawContours(blob, [max(scored, key=lambda s: s[0])[1]], -1, 1, cv2.FILLED)
        for _ in range(12):
            blob = cv2.dilate(blob, grow) & raw
        pts = cv2.findNonZero(blob)
        return cv2.convexHull(pts)
    raise CornersNotFound("no large convex bright blob in the image")


def _refine_polygon(g: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Each edge fitted to the strongest gradient across it; corners where they meet."""
    n = len(poly)
    lines = [_edge_line(g, poly[i], poly[(i + 1) % n]) for i in range(n)]
    out = np.empty_like(poly)
    for i in range(n):
        p = _intersect(lines[i - 1], lines[i])
        # a near-parallel pair (a very flat corner) keeps the polygon's own vertex
        out[i] = p if p is not None and np.linalg.norm(p - poly[i]) < 3.0 else poly[i]
    return out


def _edge_line(g: np.ndarray, a: np.ndarray, b: np.ndarray, reach_px: int = 3):
    """(point, unit direction) of the edge from a to b, measured on the image."""
    d = b - a
    length = float(np.hypot(*d))
    if length < 6:
        return a, d / max(length, 1e-9)
    u = d / length
    nrm = np.array([-u[1], u[0]])
    s = np.arange(0.15 * length, 0.85 * length, 1.0)
    offsets = np.arange(-reach_px, reach_px + 1, dtype=np.float64)
    pts = a + s[:, None] * u  # (S, 2)
    grid = pts[:, None, :] + offsets[None, :, None] * nrm  # (S, O, 2)
    prof = cv2.remap(
        g,
        grid[..., 0].astype(np.float32),
        grid[..., 1].astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    deriv = np.abs(np.diff(prof, axis=1))  # (S, O-1), between samples k and k+1
    k = np.argmax(deriv, axis=1)
    inner = (k > 0) & (k < deriv.shape[1] - 1)
    rows = np.arange(len(k))
    km = np.clip(k, 1, deriv.shape[1] - 2)
    l, c, r = deriv[rows, km - 1], deriv[rows, km], deriv[rows, km + 1]
    den = l - 2 * c + r
    sub = np.where(np.abs(den) > 1e-9, 0.5 * (l - r) / np.where(den == 0, 1, den), 0.0)
    off = offsets[0] + km + 0.5 + np.clip(sub, -0.5, 0.5)
    edge = pts + off[:, None] * nrm
    edge = edge[inner & (c > 0.25 * np.median(c))]
    if len(edge) < 3:
        return a, u
    for _ in range(2):  # total least squares, then once more without the far points
        centre = edge.mean(axis=0)
        _, _, vt = np.linalg.svd(edge - centre)
        direction, normal = vt[0], vt[1]
        dist = np.abs((edge - centre) @ normal)
        keep = dist < max(3 * np.median(dist), 0.3)
        if keep.all() or keep.sum() < 3:
            break
        edge = edge[keep]
    return centre, direction


def _intersect(l1, l2) -> np.ndarray | None:
    (p1, d1), (p2, d2) = l1, l2
    A = np.array([d1, -d2]).T
    if abs(np.linalg.det(A)) < 1e-3:
        return None
    s = np.linalg.solve(A, p2 - p1)
    return p1 + s[0] * d1


# ---------------------------------------------------------------------------- labels
@dataclass(frozen=True)
class ViewPrior:
    """Where the camera roughly is, in the object's frame: a symmetric solid (a box) looks
    the same from several sides, so the labels need to know which side is which.

    toward_camera: unit vector from the object to the camera, within cone_deg;
    up: the object's direction that appears up in the image, within tilt_deg."""

    toward_camera: tuple[float, float, float]
    up: tuple[float, float, float]
    cone_deg: float = 70.0
    tilt_deg: float = 45.0

    def admits(self, R: np.ndarray, t: np.ndarray, centre: np.ndarray) -> bool:
        """Whether an object -> camera pose (R, t) fits the prior."""
        cam_in_obj = -R.T @ t - centre
        toward = np.asarray(self.toward_camera, float)
        c = cam_in_obj @ toward / (np.linalg.norm(cam_in_obj) * np.linalg.norm(toward))
        image_up = R.T @ np.array([0.0, -1.0, 0.0])  # the camera's up, in the object frame
        up = np.asarray(self.up, float)
        u = image_up @ up / np.linalg.norm(up)
        return c >= math.cos(math.radians(self.cone_deg)) and u >= math.cos(
            math.radians(self.tilt_deg)
        )


def silhouette_aspects(
    object_points: np.ndarray, prior: ViewPrior | None = None
) -> tuple[tuple[int, ...], ...]:
    """Every silhouette (cyclic corner sequence, in image order) the solid can show from
    where the prior allows, found by looking at it from 2000 directions at two distances.
    Made once per model and prior."""
    P = np.ascontiguousarray(object_points, dtype=np.float64)
    return _aspects_cached(P.tobytes(), len(P), prior)


@lru_cache(maxsize=16)
def _aspects_cached(key: bytes, n: int, prior: ViewPrior | None) -> tuple[tuple[int, ...], ...]:
    P = np.frombuffer(key).reshape(n, 3)
    centre = P.mean(axis=0)
    size = float(np.ptp(P, axis=0).max())
    found: set[tuple[int, ...]] = set()
    k = np.arange(2000) + 0.5
    z = 1 - 2 * k / len(k)
    phi = math.pi * (1 + 5**0.5) * k
    dirs = np.stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z], 1)
    up = np.asarray(prior.up, float) if prior else None
    for dist in (2.5 * size, 20 * size):
        for d in dirs:
            R = _look_at(-d, up)  # the camera on +d, looking back at the centre
            t = np.array([0.0, 0.0, dist]) - R @ centre
            if prior is not None and not prior.admits(R, t, centre):
                continue
            Xc = P @ R.T + t
            seq = _hull_sequence(Xc[:, :2] / Xc[:, 2:3])
            if seq is not None:
                found.add(seq)
    return tuple(sorted(found))


def _look_at(direction: np.ndarray, up: np.ndarray | None) -> np.ndarray:
    """Rotation (object -> camera) of a camera looking along `direction`, image up near
    `up` when given."""
    zc = direction / np.linalg.norm(direction)
    helper = up if up is not None else np.array([0.0, 0.0, 1.0])
    if abs(helper @ zc) > 0.95 * np.linalg.norm(helper):
        helper = np.array([1.0, 0.0, 0.0]) if abs(zc[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    xc = np.cross(zc, helper)  # image right: the camera's y (down) is then against up
    xc /= np.linalg.norm(xc)
    return np.stack([xc, np.cross(zc, xc), zc])


def _hull_sequence(p: np.ndarray, flat: float = 0.02) -> tuple[int, ...] | None:
    """Indices of the convex hull's vertices in one fixed turning sense, starting at the
    smallest index; None when a hull vertex is ambiguous (flatter than `flat`)."""
    hull = cv2.convexHull(p.astype(np.float32), clockwise=True, returnPoints=False).ravel()
    if len(hull) < 3:
        return None
    q = p[hull]
    prev, nxt = np.roll(q, 1, axis=0), np.roll(q, -1, axis=0)
    a, b = q - prev, nxt - q
    cross = np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    scale = np.linalg.norm(q - prev, axis=1) * np.linalg.norm(nxt - q, axis=1)
    if np.any(cross < flat * scale):
        return None
    seq = [int(i) for i in hull]
    s = seq.index(min(seq))
    return tuple(seq[s:] + seq[:s])


def _in_cyclic_order(labels: np.ndarray, seq: tuple[int, ...]) -> bool:
    """Whether labels appear in seq, in seq's cyclic order (seq may have more)."""
    pos = [seq.index(int(label)) if int(label) in seq else -1 for label in labels]
    if min(pos) < 0:
        return False
    s = pos.index(min(pos))
    pos = pos[s:] + pos[:s]
    return all(a < b for a, b in zip(pos, pos[1:], strict=False))


def _hypotheses(aspect: tuple[int, ...], k: int):
    """(labels for k detected corners in order, which detected corners) from one aspect:
    every cyclic shift; a detected polygon may miss up to two flat corners of the aspect
    or carry one spurious corner."""
    n = len(aspect)
    if k == n:
        for s in range(n):
            yield np.array(aspect[s:] + aspect[:s]), slice(None)
    elif n - 2 <= k < n:
        for drop in combinations(range(n), n - k):
            kept = tuple(a for i, a in enumerate(aspect) if i not in drop)
            for s in range(k):
                yield np.array(kept[s:] + kept[:s]), slice(None)
    elif k == n + 1:
        for skip in range(k):
            idx = np.array([i for i in range(k) if i != skip])
            for s in range(n):
                yield np.array(aspect[s:] + aspect[:s]), idx


REFINED_CANDIDATES = 8  # labellings refined before one is chosen (the best unrefined fits)


def _explains(pose, P, labels, focal_px, prior, centre) -> bool:
    """Whether a pose puts the whole solid in front, fits the prior, and shows the
    labelled corners on its silhouette in the detected order."""
    Xc = P @ pose.R.T + pose.t
    if np.any(Xc[:, 2] <= 0):
        return False
    if prior is not None and not prior.admits(pose.R, pose.t, centre):
        return False
    seq = _hull_sequence(focal_px * Xc[:, :2] / Xc[:, 2:3], flat=0.0)
    return seq is not None and _in_cyclic_order(labels, seq)


def label_corners(
    corners_px: np.ndarray,
    object_points: np.ndarray,
    focal_px: float,
    principal_px,
    prior: ViewPrior | None = None,
    max_rms_px: float = 1.5,
) -> CornerDetection:
    """Which model corner each silhouette corner is, and the pose that says so; raises
    CornersNotFound rather than return a pose the corners disagree on (max_rms_px).

    corners_px: (K, 2) image pixels of a convex silhouette (any order); object_points:
    the solid's corners (N, 3), m; principal_px: (cx, cy) pixels. Without a prior, a
    symmetric solid's labels are only known up to its symmetries."""
    P = np.asarray(object_points, dtype=np.float64)
    centre = P.mean(axis=0)
    c = np.asarray(corners_px, dtype=np.float64)
    rel = c - np.asarray(principal_px, dtype=np.float64)
    order = cv2.convexHull(rel.astype(np.float32), clockwise=True, returnPoints=False).ravel()
    if len(order) != len(c):
        raise CornersNotFound("the corners do not form a convex polygon")
    rel, c = rel[order], c[order]
    candidates = []
    for aspect in silhouette_aspects(P, prior):
        for labels, used in _hypotheses(aspect, len(rel)):
            try:
                pose = solve_pose(P[labels], rel[used], focal_px, refine_pose=False)
            except PoseError:
                continue
            if _explains(pose, P, labels, focal_px, prior, centre):
                candidates.append((pose.reprojection_rms_px, pose, labels, used))
    # the labels are judged by the refined fit: unrefined, a face seen head-on (coplanar
    # POSIT, slow to converge there) was seen to fit worse than a wrong labelling of
    # the same four corners by non-coplanar POSIT, and lose to it
    candidates.sort(key=lambda cand: cand[0])
    best = None
    for _, pose, labels, used in candidates[:REFINED_CANDIDATES]:
        pose = refine(pose, P[labels], rel[used], focal_px)
        if (best is None or pose.reprojection_rms_px < best[0].reprojection_rms_px) and _explains(
            pose, P, labels, focal_px, prior, centre
        ):
            best = (pose, labels, used)
    if best is None:
        raise CornersNotFound(f"no view of the model shows these {len(c)} corners")
    pose, labels, used = best
    c, rel = c[used], rel[used]
    # a corner the silhouette got wrong (a face seen edge-on, ground texture at the base)
    # spoils the others' fit: while five or more remain, leave out the one whose absence
    # fits the rest far better
    while len(labels) > 5 and pose.reprojection_rms_px > 0.8:
        trials = []
        for k in range(len(labels)):
            keep = np.arange(len(labels)) != k
            trials.append((refine(pose, P[labels[keep]], rel[keep], focal_px), keep))
        without, keep = min(trials, key=lambda tr: tr[0].reprojection_rms_px)
        if without.reprojection_rms_px > 0.5 * pose.reprojection_rms_px:
            break
        pose, c, rel, labels = without, c[keep], rel[keep], labels[keep]
    if pose.reprojection_rms_px > max_rms_px:
        raise CornersNotFound(
            f"the corners disagree ({pose.reprojection_rms_px:.1f} px rms): no reliable pose"
        )
    return CornerDetection(c, labels, pose)


def detect_corners(
    gray: np.ndarray,
    object_points: np.ndarray,
    focal_px: float,
    principal_px,
    prior: ViewPrior | None = None,
) -> CornerDetection:
    """Silhouette corners of the bright solid in a grey image, labelled, with its pose."""
    return label_corners(silhouette_polygon(gray), object_points, focal_px, principal_px, prior)
