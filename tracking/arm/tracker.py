"""Model-based tracking of an articulated arm from one stationary camera (the
knowledge-based tracking seed): the visible wireframe at the predicted joint angles is
matched to image line segments by Mahalanobis distance, the joint angles are fitted by
Levenberg-Marquardt to the distance of the model's visible end points from the
infinitely extended image lines, match and fit alternate, and a constant-velocity Kalman
filter predicts the next frame. Beyond the seed: an automatic initialisation (a search
over the joint ranges scored on the image's edges) that also re-acquires the arm when
the fit stops being consistent, which is what keeps errors from accumulating.

Frames as tracking/arm_model.py; pixels and line angles as tracking/line_segments.py.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from tracking.arm.edges import Gradient, refine_on_edges
from tracking.arm.fit import fit_joints
from tracking.arm.lines import LineExtractor, Segments, midpoint_form
from tracking.arm.model import (
    ArmModel,
    FixedCamera,
    ModelLines,
    edge_points_m,
    project_with_jacobian,
    visible_lines,
)
from tracking.kalman import JointFilter

# The seed's gate of 10, taken as a squared distance: between the 95 % (9.49) and 99 %
# (13.28) points of chi-square with 4 degrees of freedom (xm, ym, theta, l).
GATE_SQ = 10.0
IMAGE_STD_PX = 1.5  # where an edge lands for a model line at the true state
THETA_STD_RAD = math.radians(2.0)  # line direction noise at the true state
EDGE_PRIOR_STD = math.radians(1.5)  # how far the edge refinement may move a joint
EDGE_PASSES = 1
FIT_COV = math.radians(0.5) ** 2  # joint variance after a fit: re-matching is tight
# once lost, after a search of the whole ranges that found nothing the next
# SEARCH_HOLDOFF frame(s) hold the last trusted angles without searching: a link that cannot
# be seen (its grey that of what is behind it) is not found by searching every frame,
# and each such search costs several frames' time
SEARCH_HOLDOFF = 1


# ------------------------------------------------------------------------- matching
def line_variances(
    model: ArmModel, camera: FixedCamera, joints_rad, lines: ModelLines, joints_cov
) -> np.ndarray:
    """(K, 3) a-priori variances of each model line's position across itself (px^2),
    along itself (px^2) and direction (rad^2): image noise plus the joint uncertainty
    carried through the line's image Jacobian. A line whose image direction the uncertain
    joints cannot change gets a small direction variance (the seed's a-priori knowledge,
    here computed rather than written by hand)."""
    pts = edge_points_m(model, lines).reshape(-1, 3)
    link = np.repeat(lines.link, 2)
    p, J = project_with_jacobian(model, camera, joints_rad, link, pts)
    p0, dp = p.reshape(-1, 2, 2), J.reshape(len(lines), 2, 2, -1)  # (K, end, xy, joint)
    d = p0[:, 1] - p0[:, 0]
    length = np.maximum(np.linalg.norm(d, axis=1), 1e-6)
    u = d / length[:, None]  # along
    n = np.column_stack([-u[:, 1], u[:, 0]])  # across
    dm = dp.mean(axis=1)  # (K, xy, joint): the midpoint's motion
    G = np.stack(
        [
            np.einsum("kx,kxj->kj", n, dm),
            np.einsum("kx,kxj->kj", u, dm),
            np.einsum("kx,kxj->kj", n, dp[:, 1] - dp[:, 0]) / length[:, None],
        ],
        axis=1,
    )
    cov = np.asarray(joints_cov, dtype=np.float64)
    spread = np.einsum("kaj,jl,kal->ka", G, cov, G)
    base = np.array([IMAGE_STD_PX**2, IMAGE_STD_PX**2, THETA_STD_RAD**2])
    return spread + base


def mahalanobis_sq(model_mf: np.ndarray, model_var: np.ndarray, data_mf: np.ndarray) -> np.ndarray:
    """(M, D) squared Mahalanobis distances between model lines (M, 4) and data lines
    (D, 4), both (xm, ym, theta mod pi, l), with the model lines' variances (M, 3)
    (across, along, theta). The covariance is diagonal in the model line's own frame:
    across, along, direction, length. A data segment may be a fragment of the model
    line, so along-line and length variances grow with the length it is missing (the
    seed's length-dependent terms)."""
    if len(model_mf) == 0 or len(data_mf) == 0:
        return np.full((len(model_mf), len(data_mf)), np.inf)
    th = model_mf[:, 2:3]
    ux, uy = np.cos(th), np.sin(th)
    dx = data_mf[None, :, 0] - model_mf[:, 0:1]
    dy = data_mf[None, :, 1] - model_mf[:, 1:2]
    along = dx * ux + dy * uy
    across = -dx * uy + dy * ux
    dth = np.abs(data_mf[None, :, 2] - th)
    dth = np.minimum(dth, math.pi - dth)
    lm, ld = model_mf[:, 3:4], data_mf[None, :, 3]
    missing = np.maximum(lm - ld, 0.0)
    var_along = model_var[:, 1:2] + (missing / 2) ** 2
    var_len = (0.1 * lm + 2.0) ** 2 + missing**2  # shorter: a fragment; longer: 10 %
    return (
        across**2 / model_var[:, 0:1]
        + along**2 / var_along
        + dth**2 / model_var[:, 2:3]
        + (ld - lm) ** 2 / var_len
    )


def match_lines(d2: np.ndarray, gate_sq: float = GATE_SQ) -> np.ndarray:
    """(M,) the data line matched to each model line, -1 for none: nearest under the
    gate, each data line used once (the closest pairs first)."""
    M = d2.shape[0]
    out = np.full(M, -1, dtype=np.int64)
    if d2.size == 0:
        return out
    pairs = np.argwhere(d2 < gate_sq)
    if len(pairs) == 0:
        return out
    order = np.argsort(d2[pairs[:, 0], pairs[:, 1]])
    used_data = set()
    for i, j in pairs[order]:
        if out[i] < 0 and j not in used_data:
            out[i] = j
            used_data.add(int(j))
    return out


# ----------------------------------------------------------------------- estimation


@dataclass(frozen=True, eq=False)
class ArmEstimate:
    """One frame's result: joint angles (rad), the fit's state and the time it took."""

    joints_rad: np.ndarray
    status: str  # "tracking", "initialised", "reacquired"; "uncertain", "unsupported": not
    # trusted (unsupported: the fit converged, but a link's wireframe is short of edges)
    residual_px: float  # the seed's criterion: mean end-point error, weighted (see _score)
    mean_error_px: float  # plain mean |end-point distance| of the matched lines
    matched: int
    unmatched_model: int
    unmatched_data: int
    rounds: int
    timings_ms: dict = field(default_factory=dict)
    model_lines: ModelLines | None = field(default=None, repr=False)  # seen at the estimate

    @property
    def consistent(self) -> bool:
        return self.status in ("tracking", "initialised", "reacquired")


def _score(
    err_px: np.ndarray, length_px: np.ndarray, n_model: int, matched: int, n_data: int
) -> float:
    """The seed's residual: the length-weighted mean error per matched segment, weighted
    up by the fractions of model lines and of nearby data lines left unmatched."""
    if matched == 0:
        return math.inf
    mean = float((err_px * length_px).sum() / max(length_px.sum(), 1e-9))
    unmatched_model = (n_model - matched) / max(n_model, 1)
    unmatched_data = (n_data - matched) / max(n_data, 1)
    return (mean + 0.5) * (1.0 + unmatched_model) * (1.0 + 0.5 * unmatched_data)


class ArmTracker:
    """Tracks the arm frame by frame: predict, extract lines near the prediction, match
    and fit for up to `rounds` rounds keeping the best set, update the filter. Re-acquires
    the arm by the global search when `lost_after` frames in a row are not consistent."""

    def __init__(
        self,
        model: ArmModel,
        camera: FixedCamera,
        rounds: int = 10,
        gate_sq: float = GATE_SQ,
        lost_after: int = 3,
        extractor: LineExtractor | None = None,
        refine_edges: bool = True,
    ) -> None:
        self.model = model
        self.camera = camera
        self.rounds = rounds
        self.gate_sq = gate_sq
        self.lost_after = lost_after
        self.extractor = extractor or LineExtractor()
        self.refine_edges = refine_edges
        self._last_good: np.ndarray | None = None
        self._last_lines: ModelLines | None = None
        self._gradient: Gradient | None = None
        self._lo = np.array([j.limits_rad[0] for j in model.joints])
        self._hi = np.array([j.limits_rad[1] for j in model.joints])
        self.filter: JointFilter | None = None
        self.bad_frames = 0
        self.reacquisitions = 0
        self._holdoff = 0  # frames left before the next search may run

    # ---------------------------------------------------------------- one frame
    def step(self, image: np.ndarray, stamp_s: float, initial_rad=None) -> ArmEstimate:
        """Track one grey frame (H, W) uint8 taken at stamp_s (s). initial_rad, when
        given, replaces the search on the first frame (the seed gave it by hand)."""
        timings: dict[str, float] = {}
        # while tracking, edges are only needed around where the arm was
        roi = None
        if self.filter is not None and self._last_lines is not None and len(self._last_lines):
            roi = _box_around(self._last_lines, image.shape, ROI_MARGIN_PX)
        tv = time.perf_counter()
        dist = edge_distance(image, roi)
        timings["verification"] = (time.perf_counter() - tv) * 1e3
        te = time.perf_counter()
        self._gradient = Gradient(image, roi)
        timings["verification"] += (time.perf_counter() - te) * 1e3
        if self.filter is None:
            if initial_rad is None and self._last_good is not None and self._holdoff > 0:
                self._holdoff -= 1  # lost, and the last search found nothing: hold
                return _held(self._last_good, len(self._last_lines or ()), timings)
            if roi is not None:
                dist = edge_distance(image)
                self._gradient = Gradient(image)
            t0 = time.perf_counter()
            if initial_rad is None:
                starts = search_joints(self.model, self.camera, dist)
            else:
                starts = [np.asarray(initial_rad, dtype=np.float64)]
            timings["initialise"] = (time.perf_counter() - t0) * 1e3
            est = self._best_of(image, dist, starts, timings)
            if est.consistent:
                self.filter = JointFilter(est.joints_rad, stamp_s)
                self._last_good = est.joints_rad
                self._last_lines = est.model_lines
                self._holdoff = 0
                return _with_status(est, "initialised")
            self._holdoff = SEARCH_HOLDOFF
            # not found: hold the last trusted angles (if any) rather than a failed fit
            return est if self._last_good is None else _with_joints(est, self._last_good)
        tp = time.perf_counter()
        pred = self.filter.predict(stamp_s)
        cov = self.filter.joints_cov
        timings["filter"] = (time.perf_counter() - tp) * 1e3
        est = self._verified(self._track(image, pred, cov, timings), dist, timings)
        if not est.consistent:  # re-search the chain from the first link that lost its edges
            t1 = time.perf_counter()
            if roi is not None:
                dist = edge_distance(image)
                self._gradient = Gradient(image)
            first = self._first_unsupported(est, dist)
            starts = search_joints(
                self.model,
                self.camera,
                dist,
                base_rad=est.joints_rad,
                first_joint=first,
                window_rad=REACQUIRE_WINDOW_RAD,
            )
            timings["initialise"] = (time.perf_counter() - t1) * 1e3
            again = self._best_of(image, dist, starts, timings)
            if again.consistent:
                self.reacquisitions += 1
                est = _with_status(again, "reacquired")
        tf = time.perf_counter()
        if est.consistent:
            self._last_good = est.joints_rad
            self._last_lines = est.model_lines
            if est.status == "reacquired":  # the old rates belong to the lost fit
                self.filter = JointFilter(est.joints_rad, stamp_s)
            else:
                self.filter.update(est.joints_rad)
            self.bad_frames = 0
        elif est.status == "unsupported":
            # the fit matched and converged, but a link's wireframe is short of edges (a
            # link end-on, or in front of the like-coloured wall): not vouched for, yet
            # better than the prediction, which a moving arm leaves behind
            self.filter.update(est.joints_rad, weight=WEAK_UPDATE_WEIGHT)
            self.bad_frames += 1
        else:  # not trusted: report the prediction, which a failed fit cannot beat
            est = _with_joints(est, pred)
            self.filter.miss()
            self.bad_frames += 1
        timings["filter"] += (time.perf_counter() - tf) * 1e3
        if self.bad_frames >= self.lost_after:  # nothing holds: start again from scratch
            self.filter = None
            self.bad_frames = 0
        return est

    def machine_stopped(self) -> None:
        """The watched machine was told to stop: it is no longer moving as predicted (the
        filter keeps the angles, drops the rates), like a control input."""
        if self.filter is not None:
            self.filter.miss()

    def _best_of(self, image, dist, starts, timings) -> ArmEstimate:
        """Of the candidates whose fit is consistent and whose wireframe lies on edges, the
        best supported; else the one with the smallest residual. The line segments are
        extracted once, over the region all the candidates span."""
        best = None
        wide = np.diag(np.full(self.model.dof, math.radians(4.0) ** 2))
        te = time.perf_counter()
        boxes = []
        for q in starts:
            lines = visible_lines(self.model, self.camera, q)
            boxes.append(
                _roi(lines, line_variances(self.model, self.camera, q, lines, wide), image.shape)
            )
        b = np.array(boxes)
        roi = (b[:, 0].min(), b[:, 1].min(), b[:, 2].max(), b[:, 3].max())
        segs = self.extractor.extract(image, roi)
        timings["extraction"] = timings.get("extraction", 0.0) + (time.perf_counter() - te) * 1e3
        found = []
        for q in starts:
            e = self._track(image, q, wide, timings, use_prior=False, segs=segs)
            e = self._verified(e, dist, timings)
            if e.consistent:
                found.append(e)
            elif best is None or e.residual_px < best.residual_px:
                best = e
        if found:
            # of the fits that pass, the one whose least-supported link lies most on the
            # edges: the first to pass may be a link folded onto other edges (a forearm
            # 90 degrees off along the clutter passed with 0.39 where the truth had 0.61)
            return max(found, key=lambda e: min(self._link_support(e, dist).values()))
        return best

    def _link_support(self, est: ArmEstimate, dist: np.ndarray) -> dict[int, float]:
        lines = est.model_lines
        if lines is None:
            lines = visible_lines(self.model, self.camera, est.joints_rad)
        return link_support(dist, lines, self._gradient)

    def _verified(self, est: ArmEstimate, dist: np.ndarray, timings) -> ArmEstimate:
        """Uncertain unless every moving link's visible wireframe lies on image edges."""
        if not est.consistent:
            return est
        tv = time.perf_counter()
        support = self._link_support(est, dist)
        timings["verification"] += (time.perf_counter() - tv) * 1e3
        values = list(support.values())
        if values and (min(values) < MIN_SUPPORT or sum(values) / len(values) < MEAN_SUPPORT):
            return _with_status(est, "unsupported")
        return est

    def _first_unsupported(self, est: ArmEstimate, dist: np.ndarray) -> int:
        """The first joint whose link's wireframe is off the edges (0 if none is sure)."""
        support = self._link_support(est, dist)
        for k, j in enumerate(self.model.joints):
            if support.get(j.child, 0.0) < MIN_SUPPORT:
                return k
        return 0

    def _track(
        self, image, pred, cov, timings, use_prior: bool = True, segs: Segments | None = None
    ) -> ArmEstimate:
        model, camera = self.model, self.camera
        tm = time.perf_counter()
        lines = visible_lines(model, camera, pred)
        var = line_variances(model, camera, pred, lines, cov)
        roi = _roi(lines, var, image.shape)
        timings["matching"] = timings.get("matching", 0.0) + (time.perf_counter() - tm) * 1e3
        te = time.perf_counter()
        if segs is None:
            segs = self.extractor.extract(image, roi)
        seg_lines = segs.lines()  # once: every round fits to the same segments
        timings["extraction"] = timings.get("extraction", 0.0) + (time.perf_counter() - te) * 1e3
        prior_std = np.sqrt(np.maximum(np.diag(cov), 1e-8)) * 2.0 if use_prior else None
        q = np.asarray(pred, dtype=np.float64)
        best = None
        last_pairs = None
        rounds = 0
        for rounds in range(1, self.rounds + 1):  # noqa: B007 - reported
            tm = time.perf_counter()
            if rounds > 1:  # after a fit the state is known to the fit's precision
                lines = visible_lines(model, camera, q)
                var = line_variances(model, camera, q, lines, FIT_COV * np.eye(model.dof))
            mf = midpoint_form(lines.endpoints_px)
            d2 = mahalanobis_sq(mf, var, segs.midpoint_form)
            match = match_lines(d2, self.gate_sq)
            ok = match >= 0
            pairs = tuple(zip(lines.link[ok], lines.edge[ok], match[ok], strict=True))
            timings["matching"] += (time.perf_counter() - tm) * 1e3
            if ok.sum() < 2 or pairs == last_pairs:
                break
            last_pairs = pairs
            tl = time.perf_counter()
            pts = edge_points_m(model, _subset(lines, ok))
            # a short fragment fixes its line's direction poorly: its end-point distances
            # count by the share of the model line it covers
            cover = np.minimum(1.0, segs.midpoint_form[match[ok], 3] / mf[ok, 3])
            q_new, r = fit_joints(
                model,
                camera,
                q,
                np.repeat(lines.link[ok], 2),
                pts.reshape(-1, 3),
                np.repeat(seg_lines[match[ok]], 2, axis=0),
                pred if use_prior else None,
                prior_std,
                np.repeat(np.sqrt(cover), 2),
            )
            r = r.reshape(-1, 2)
            timings["lm"] = timings.get("lm", 0.0) + (time.perf_counter() - tl) * 1e3
            err = np.abs(r).mean(axis=1)
            n_data = _near(segs, lines)
            score = _score(err, mf[ok, 3], len(lines), int(ok.sum()), n_data)
            if best is None or score < best[0]:
                # the lines the extractor can find at all: it drops segments shorter
                # than its minimum, so a model line shorter than that is never matched
                findable = int((mf[:, 3] >= self.extractor.min_length_px).sum())
                best = (score, q_new, err, int(ok.sum()), len(lines), n_data, findable)
            q = q_new
        if best is None:
            return ArmEstimate(
                q,
                "uncertain",
                math.inf,
                math.inf,
                0,
                len(lines),
                len(segs),
                rounds,
                timings,
                lines,
            )
        score, q, err, matched, n_model, n_data, findable = best
        if self.refine_edges and self._gradient is not None:
            tr = time.perf_counter()
            for _ in range(EDGE_PASSES):  # the edges are searched again where the fit moved
                lines = visible_lines(model, camera, q)
                q, _, _ = refine_on_edges(model, camera, q, lines, self._gradient, EDGE_PRIOR_STD)
                q = np.clip(q, self._lo, self._hi)
            timings["edges"] = timings.get("edges", 0.0) + (time.perf_counter() - tr) * 1e3
        final = visible_lines(model, camera, q)
        mean_err = float(err.mean())
        consistent = matched >= max(4, MIN_MATCHED_SHARE * findable) and mean_err < 2.5
        return ArmEstimate(
            q,
            "tracking" if consistent else "uncertain",
            score,
            mean_err,
            matched,
            n_model - matched,
            max(n_data - matched, 0),
            rounds,
            timings,
            final,
        )


def _held(joints_rad: np.ndarray, n_model: int, timings: dict) -> ArmEstimate:
    """A frame not looked at: the held angles, not trusted."""
    q = np.asarray(joints_rad, dtype=np.float64).copy()
    return ArmEstimate(q, "uncertain", math.inf, math.inf, 0, n_model, 0, 0, timings, None)


def _with_status(est: ArmEstimate, status: str) -> ArmEstimate:
    return dataclasses.replace(est, status=status)


def _with_joints(est: ArmEstimate, joints_rad: np.ndarray) -> ArmEstimate:
    return dataclasses.replace(est, joints_rad=np.asarray(joints_rad, dtype=np.float64).copy())


def _subset(lines: ModelLines, keep: np.ndarray) -> ModelLines:
    return ModelLines(lines.link[keep], lines.edge[keep], lines.s[keep], lines.endpoints_px[keep])


def _roi(lines: ModelLines, var: np.ndarray, shape) -> tuple[int, int, int, int]:
    """The region the arm can be in: the predicted wireframe's box widened by three
    sigma of its uncertainty and a margin."""
    return _box_around(lines, shape, 3.0 * math.sqrt(float(var[:, :2].max())) + 25.0)


def _near(segs: Segments, lines: ModelLines, pad_px: float = 10.0) -> int:
    """Data segments whose midpoint lies in the model wireframe's box (+ pad)."""
    if len(segs) == 0 or len(lines) == 0:
        return 0
    p = lines.endpoints_px.reshape(-1, 2)
    lo, hi = p.min(axis=0) - pad_px, p.max(axis=0) + pad_px
    m = segs.midpoint_form[:, :2]
    return int(np.all((m >= lo) & (m <= hi), axis=1).sum())


# ------------------------------------------------------------------ initialisation
# the share of the visible wireframe that must lie on image edges (across the line):
# every link at least MIN_SUPPORT, all of them MEAN_SUPPORT on average; and of the
# findable model lines, MIN_MATCHED_SHARE matched. Chosen on the TUNE split of
# drivers/sim/arm_record.py only: at 0.35 and 0.35 the right pose went untrusted in
# 2-10 % of its frames (an end-on link, JPEG-softened lines); at these, no trusted frame
# of that split was more than 5 degrees off. The HELD_OUT split is reported, not tuned on
MIN_SUPPORT = 0.28
MIN_MATCHED_SHARE = 0.25
WEAK_UPDATE_WEIGHT = 1 / 9  # an unsupported fit counts as a measurement 3x as noisy
REACQUIRE_WINDOW_RAD = math.radians(45)  # how far a lost joint is looked for, either side
MEAN_SUPPORT = 0.5
ON_EDGE_PX = 2.0
MIN_EDGE_GRADIENT = 2.0  # grey levels / px at a sample that is on an edge
ACROSS_SIN = 0.5  # the gradient within 30 degrees of the model line's normal


ROI_MARGIN_PX = 80  # how far the arm's wireframe may move in a frame, and then some
FAR_PX = 1e3  # the distance to an edge outside the region that was looked at


def edge_distance(image: np.ndarray, roi: tuple[int, int, int, int] | None = None) -> np.ndarray:
    """Distance (px, float32) from every pixel to the nearest Canny edge; only inside
    roi = (x0, y0, x1, y1) when given (FAR_PX elsewhere)."""
    x0, y0, x1, y1 = roi or (0, 0, image.shape[1], image.shape[0])
    crop = image[y0:y1, x0:x1]
    blurred = cv2.GaussianBlur(crop, (0, 0), 1.5)
    edges = cv2.Canny(blurred, 10, 30)
    d = cv2.distanceTransform(255 - edges, cv2.DIST_L2, 3)
    if roi is None:
        return d
    out = np.full(image.shape, FAR_PX, np.float32)
    out[y0:y1, x0:x1] = d
    return out


def _box_around(lines: ModelLines, shape, margin_px: float) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) px: the wireframe's box widened by margin_px, inside the image
    of shape (H, W); the whole image when there is no wireframe."""
    if len(lines) == 0:
        return (0, 0, shape[1], shape[0])
    p = lines.endpoints_px.reshape(-1, 2)
    x0, y0 = np.floor(p.min(axis=0) - margin_px).astype(int)
    x1, y1 = np.ceil(p.max(axis=0) + margin_px).astype(int)
    return (max(0, x0), max(0, y0), min(shape[1], x1), min(shape[0], y1))


def _samples(lines: ModelLines, step_px: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """Points every step_px along each model line, ends included (P, 2), and the line
    each is on (P,)."""
    a, b = lines.endpoints_px[:, 0], lines.endpoints_px[:, 1]
    if len(a) == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=np.int64)
    n = np.maximum(2, (np.linalg.norm(b - a, axis=1) / step_px).astype(np.int64))
    owner = np.repeat(np.arange(len(n)), n)
    first = np.cumsum(n) - n
    t = (np.arange(len(owner)) - first[owner]) / (n[owner] - 1)
    return a[owner] + t[:, None] * (b - a)[owner], owner


def _on_edges(dist: np.ndarray, pts: np.ndarray) -> np.ndarray:
    h, w = dist.shape
    p = np.round(pts).astype(np.int64)
    inside = (p[:, 0] >= 0) & (p[:, 0] < w) & (p[:, 1] >= 0) & (p[:, 1] < h)
    on = np.zeros(len(p), bool)
    on[inside] = dist[p[inside, 1], p[inside, 0]] <= ON_EDGE_PX
    return on


def link_support(
    dist: np.ndarray, lines: ModelLines, grad: Gradient | None = None
) -> dict[int, float]:
    """Per link: the share of its visible wireframe (sampled) within ON_EDGE_PX of an
    image edge and, when the gradient is given, with the image gradient there across
    the model line (an edge of another direction does not support it). An independent
    check of a fit: it does not depend on which segments were matched."""
    pts, owner = _samples(lines)
    if len(pts) == 0:
        return {}
    on = _on_edges(dist, pts)
    if grad is not None:
        d = lines.endpoints_px[owner, 1] - lines.endpoints_px[owner, 0]
        d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
        gx, gy = grad.at(pts)
        mag = np.hypot(gx, gy)
        along = np.abs(gx * d[:, 0] + gy * d[:, 1])
        on &= (mag >= MIN_EDGE_GRADIENT) & (along <= ACROSS_SIN * mag)
    link = lines.link[owner]
    return {int(k): float(on[link == k].mean()) for k in np.unique(link)}


def _evidence(dist: np.ndarray, lines: ModelLines) -> float:
    """Score of a wireframe for the search: samples on an edge minus half those off one."""
    pts, _ = _samples(lines)
    if len(pts) == 0:
        return -math.inf
    on = _on_edges(dist, pts)
    return float(on.sum() - 0.5 * (~on).sum())


def search_joints(
    model: ArmModel,
    camera: FixedCamera,
    dist: np.ndarray,
    base_rad=None,
    first_joint: int = 0,
    keep: int = 4,
    beam: int = 6,
    window_rad: float | None = None,
) -> list[np.ndarray]:
    """Candidate joint states from the image's edges alone (the seed's future work:
    automatic initialisation): joint by joint down the chain from first_joint (the ones
    before it held at base_rad), each over its range with a beam of the best candidates
    so far, scored by how much of that link's visible wireframe lies on edges. The
    candidates are then ranked on the whole wireframe; up to `keep`, best first. With
    window_rad, each joint is searched only that far either side of base_rad."""
    lo = np.array([j.limits_rad[0] for j in model.joints])
    hi = np.array([j.limits_rad[1] for j in model.joints])
    start = (lo + hi) / 2 if base_rad is None else np.asarray(base_rad, dtype=np.float64).copy()
    beams = [start]
    for k in range(first_joint, model.dof):
        joint = model.joints[k]
        a0, a1 = lo[k], hi[k]
        if window_rad is not None:
            a0, a1 = max(a0, start[k] - window_rad), min(a1, start[k] + window_rad)
        steps = max(8, int(math.degrees(a1 - a0) / 6.0))
        scored = []
        for q in beams:
            for a in np.linspace(a0, a1, steps):
                cand = q.copy()
                cand[k] = a
                lines = visible_lines(model, camera, cand, links=(joint.child,))
                scored.append((_evidence(dist, lines), cand))
        scored.sort(key=lambda s: -s[0])
        beams = _distinct([c for _, c in scored], k, math.radians(10), beam)
    full = sorted(beams, key=lambda q: -_evidence(dist, visible_lines(model, camera, q)))
    return full[:keep]


def initialise(
    model: ArmModel, camera: FixedCamera, image: np.ndarray, keep: int = 4
) -> list[np.ndarray]:
    """Candidate joint states (rad) for a grey frame with no prior, best first."""
    return search_joints(model, camera, edge_distance(image), keep=keep)


def _distinct(cands: list[np.ndarray], k: int, min_sep_rad: float, n: int) -> list[np.ndarray]:
    out: list[np.ndarray] = []
    for c in cands:
        if all(np.abs(c[: k + 1] - o[: k + 1]).max() > min_sep_rad for o in out):
            out.append(c)
        if len(out) == n:
            break
    return out
