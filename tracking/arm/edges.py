"""Beyond the seed: a last refinement of the joint angles on the image gradient itself.

Line segments from a detector are only the strong, straight parts of an edge; on a
poorly contrasted link they come in fragments or not at all, and the line fit is only as
good as what was found. Here every visible model line is sampled; at each sample the
strongest gradient across the line is searched within a few pixels (a 1-D search, the
"moving edges" idea), located to sub-pixel, and the joint angles are fitted to those
points (robust loss, a prior from the line fit). Samples without a clear edge drop out.

Pixels as tracking/line_segments.py; frames as tracking/arm_model.py.
"""

from __future__ import annotations

import cv2
import numpy as np

from tracking.arm.fit import fit_joints
from tracking.arm.model import ArmModel, FixedCamera, ModelLines, points_on_edges

STEP_PX = 4.0  # between samples along a model line
SEARCH_PX = 4.0  # how far across the line an edge is looked for
MIN_GRADIENT = 4.0  # grey levels / px: weaker is not an edge
OUTLIER_PX = 2.0  # an edge point this far from the fitted model line is another edge
MIN_WINDOW_PX = 1.5  # a sample whose neighbouring model line is closer than twice this drops


class Gradient:
    """A frame's image gradient (Sobel of a lightly smoothed image), float32."""

    def __init__(self, image: np.ndarray, roi: tuple[int, int, int, int] | None = None) -> None:
        x0, y0, x1, y1 = roi or (0, 0, image.shape[1], image.shape[0])
        self.offset = (x0, y0)  # only this region is kept: zero gradient outside
        g = cv2.GaussianBlur(image[y0:y1, x0:x1], (0, 0), 1.0).astype(np.float32)
        self.gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3) / 8.0
        self.gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3) / 8.0

    def at(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(gx, gy) grey levels / px at points pts (..., 2), bilinear; zero outside."""
        x = np.ascontiguousarray(pts[..., 0] - self.offset[0], dtype=np.float32)
        y = np.ascontiguousarray(pts[..., 1] - self.offset[1], dtype=np.float32)
        if x.ndim == 1:  # remap wants 2-D maps
            x, y = x[None], y[None]
            gx = cv2.remap(self.gx, x, y, cv2.INTER_LINEAR, borderValue=0.0)[0]
            gy = cv2.remap(self.gy, x, y, cv2.INTER_LINEAR, borderValue=0.0)[0]
            return gx, gy
        gx = cv2.remap(self.gx, x, y, cv2.INTER_LINEAR, borderValue=0.0)
        gy = cv2.remap(self.gy, x, y, cv2.INTER_LINEAR, borderValue=0.0)
        return gx, gy

    def across(self, pts: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """Gradient component along `normals` (..., 2) at points pts (..., 2), bilinear."""
        gx, gy = self.at(pts)
        return gx * normals[..., 0] + gy * normals[..., 1]


def edge_points(
    model: ArmModel,
    camera: FixedCamera,
    joints_rad,
    lines: ModelLines,
    grad: Gradient,
    search_px: float = SEARCH_PX,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For samples along the visible model lines: (link (P,), point in the link frame
    (P, 3), image normal (P, 2), edge position found across the line (P, 2) px), only the
    samples with a clear, single-peaked edge."""
    ends = lines.endpoints_px
    fr_s, owner = [], []
    for i, (a, b) in enumerate(ends):
        n = int(np.linalg.norm(b - a) / STEP_PX)
        if n < 2:
            continue
        t = (np.arange(n) + 0.5) / n  # away from the corners, where edges meet
        owner.append(np.full(n, i))
        fr_s.append(t)
    if not owner:
        empty = np.zeros((0, 2))
        return np.zeros(0, dtype=np.int64), np.zeros((0, 3)), empty, empty
    owner = np.concatenate(owner)
    t = np.concatenate(fr_s)
    a, b = ends[owner, 0], ends[owner, 1]
    d = b - a
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    normal = np.column_stack([-d[:, 1], d[:, 0]])
    p = a + t[:, None] * (b - a)
    offsets = np.arange(-search_px, search_px + 0.25, 0.5)
    probe = p[None, :, :] + offsets[:, None, None] * normal[None, :, :]  # (O, P, 2)
    g = np.abs(grad.across(probe, np.broadcast_to(normal, probe.shape)))
    # another model line crossing the search segment is another edge the search would
    # take for this one (a face seen nearly edge-on puts two edges a pixel or two
    # apart): each sample searches only up to half-way to its nearest neighbour line
    lo_s, hi_s = _neighbour_window(p, normal, owner, ends, search_px)
    inside = (offsets[:, None] > lo_s[None, :]) & (offsets[:, None] < hi_s[None, :])
    g = np.where(inside, g, 0.0)
    best = np.argmax(g, axis=0)
    peak = g[best, np.arange(g.shape[1])]
    ok = (peak >= MIN_GRADIENT) & (best > 0) & (best < len(offsets) - 1)
    ok &= (hi_s - lo_s) >= 2 * MIN_WINDOW_PX
    # the peak must be a maximum inside the window, not where the window cuts a slope
    nb = np.arange(g.shape[1])
    ok &= inside[np.maximum(best - 1, 0), nb] & inside[np.minimum(best + 1, len(offsets) - 1), nb]
    # a clear edge: the peak well above the rest of the profile away from it
    far = np.abs(np.arange(len(offsets))[:, None] - best[None, :]) > 3
    second = np.where(far, g, 0.0).max(axis=0)
    ok &= second < 0.7 * peak
    idx = np.flatnonzero(ok)
    bi = best[idx]
    g0, g1, g2 = g[bi - 1, idx], g[bi, idx], g[bi + 1, idx]
    den = g0 - 2 * g1 + g2
    sub = np.where(np.abs(den) > 1e-6, 0.5 * (g0 - g2) / den, 0.0)
    found = p[idx] + (offsets[bi] + 0.5 * np.clip(sub, -1, 1))[:, None] * normal[idx]
    # the sample's place on the 3D edge, in its link's frame
    k = owner[idx]
    s = lines.s[k, 0] + t[idx] * (lines.s[k, 1] - lines.s[k, 0])
    link = lines.link[k]
    pts3 = points_on_edges(model, link, lines.edge[k], s)
    return link, pts3, normal[idx], found


def _neighbour_window(
    p: np.ndarray, normal: np.ndarray, owner: np.ndarray, ends: np.ndarray, search_px: float
) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) px along each sample's normal: half the signed distance to the nearest
    other model line that crosses the sample's search segment on either side (the
    search range where none does)."""
    a, b = ends[:, 0], ends[:, 1]  # (K, 2)
    d = b - a  # the ray p + s n meets line j at a_j + u d_j
    # solve s n - u d = a - p for every (sample, line)
    det = -normal[:, None, 0] * d[None, :, 1] + normal[:, None, 1] * d[None, :, 0]
    r = a[None, :, :] - p[:, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (-r[..., 0] * d[None, :, 1] + r[..., 1] * d[None, :, 0]) / det
        u = (normal[:, None, 0] * r[..., 1] - normal[:, None, 1] * r[..., 0]) / det
    hit = (np.abs(det) > 1e-9) & (u >= 0.0) & (u <= 1.0) & (np.abs(s) <= search_px + 1.0)
    hit[np.arange(len(p)), owner] = False
    lo = np.where(hit & (s < 0), s, -2 * search_px).max(axis=1)
    hi = np.where(hit & (s > 0), s, 2 * search_px).min(axis=1)
    return np.maximum(lo / 2, -search_px - 0.1), np.minimum(hi / 2, search_px + 0.1)


def refine_on_edges(
    model: ArmModel,
    camera: FixedCamera,
    joints_rad,
    lines: ModelLines,
    grad: Gradient,
    prior_std_rad: float,
) -> tuple[np.ndarray, int, float]:
    """Joint angles (rad) fitted to the edges found across the visible model lines,
    with a Gaussian prior (prior_std_rad) at joints_rad. Returns (joints, edge points
    used, their RMS distance px); joints_rad unchanged when too few edges are found."""
    q0 = np.asarray(joints_rad, dtype=np.float64)
    link, pts3, normal, found = edge_points(model, camera, q0, lines, grad)
    if len(link) < 3 * model.dof:
        return q0, len(link), float("nan")
    # the line through each found edge point, across the model line's normal
    lines = np.column_stack([normal, (normal * found).sum(axis=1)])
    q, r = fit_joints(
        model, camera, q0, link, pts3, lines, q0, prior_std_rad, outlier_px=OUTLIER_PX
    )
    return q, len(link), float(np.sqrt(np.mean(r * r)))
