"""Drift correction of the designated box (Matthews, Ishikawa & Baker's template-update
correction): the first template, aligned over the whole grown box (the part of it in the
view) by a homography of its own coordinates.

Each re-cut carries the designated box on one estimate, and their small errors of scale
add up at the corners of a box that has grown far beyond the template; a large box seen
obliquely is also no parallelogram, which the affine warp of the (central) template
cannot show at its corners. The homography P of the first template's coordinates,
normalised by s0 (its larger half side), follows both. Inverse compositional: the
steepest-descent images and the Hessian are made once, from the first template.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tracking.template.occluder import MAX_OCCLUDED, occluder_mask
from tracking.template.warp import mean_square, normalised_error, sample_homography

DRIFT_CORRECTION_MAX = 0.15  # of the box's diagonal: the largest corner move kept


@dataclass(frozen=True, eq=False)
class FirstTemplate:
    """The first template (normalised), its steepest-descent images (8, n) and inverse
    Hessian for a homography of its coordinates normalised by s0."""

    T: np.ndarray
    sd_T: np.ndarray
    H_inv: np.ndarray
    s0: float

    @classmethod
    def of(cls, T: np.ndarray, gx: np.ndarray, gy: np.ndarray, xs, ys, s0: float):
        """From the normalised template T, its gradients and sample coordinates."""
        x, y = xs / s0, ys / s0
        sd = s0 * np.stack(
            [
                gx * x,
                gx * y,
                gx,
                gy * x,
                gy * y,
                gy,
                -(gx * x + gy * y) * x,
                -(gx * x + gy * y) * y,
            ],
            axis=-1,
        ).reshape(-1, 8)
        Hm = sd.T @ sd
        return cls(T, np.ascontiguousarray(sd.T), np.linalg.pinv(Hm), s0)

    def to_view(self, aff: np.ndarray, P: np.ndarray) -> np.ndarray:
        """The homography from centred first-template samples to view pixels: the
        tracked affine warp (3 x 3) after P in the normalised coordinates."""
        s0 = self.s0
        return aff @ np.diag([s0, s0, 1.0]) @ P @ np.diag([1.0 / s0, 1.0 / s0, 1.0])

    def align(
        self,
        roi: np.ndarray,
        origin: np.ndarray,
        aff: np.ndarray,
        P: np.ndarray,
        n: tuple[int, int],
        iterations: int,
        max_residual: float,
        seen: np.ndarray | None = None,
    ) -> np.ndarray | None:
        """P refined so that the first template matches roi (view pixels from `origin`,
        already low-passed at the template's sampling); None when the template does not
        match (residual over max_residual) or the patch is flat. seen (nx * ny,) bool,
        row-major: the samples in the view, when part of the box is out of it (the rest is
        then aligned, normalised over itself). Where an occluder's band (columns or rows)
        stands across the box, the alignment runs again without it (normalised over
        the rest), which would pull the correction with them; that fit is kept only when
        the rest then matches better than the whole box did (the band carried the error;
        the kept samples' own fit would always do better on them than the whole box's
        fit)."""
        P_whole = self._refine(roi, origin, aff, P, n, iterations, seen, projective=True)
        e = None if P_whole is None else self._error(roi, origin, aff, P_whole, n, seen)
        if e is None:
            return None
        found = _band(e, n, seen)
        if found is None:
            return None if mean_square(e) > max_residual else P_whole
        covered, share = found
        if share > MAX_OCCLUDED:
            return None
        keep = ~covered.reshape(-1) if seen is None else ~covered.reshape(-1) & seen
        P_rest = self._refine(roi, origin, aff, P, n, iterations, keep)
        e_rest = None if P_rest is None else self._error(roi, origin, aff, P_rest, n, keep)
        if e_rest is None:
            return None
        residual = mean_square(e_rest)
        if residual >= mean_square(e) or residual > max_residual:
            return None
        return P_rest

    def occluded_share(
        self, roi, origin, aff: np.ndarray, P: np.ndarray, n, seen: np.ndarray | None = None
    ) -> float:
        """The share of the first template's columns (or rows) in the view that an
        occluder's band covers in its error at the tracked warp (aff after P; roi, origin
        and seen as for align), 0 when none stands out. A template updated frame by frame
        takes in what creeps across the target a little at a time, and then fits it well;
        the first template never saw it, so it stands out in this error however well the
        updated one fits."""
        e = self._error(roi, origin, aff, P, n, seen)
        found = None if e is None else _band(e, n, seen)
        return 0.0 if found is None else found[1]

    def _error(self, roi, origin, aff, P, n, keep=None) -> np.ndarray | None:
        """The normalised error at P: over every sample (ny, nx), or over those in keep
        (flat), both sides normalised over them."""
        nx, ny = n
        warped = sample_homography(roi, origin, self.to_view(aff, P), nx, ny)
        if keep is None:
            return normalised_error(warped, self.T)
        w = warped.reshape(-1)[keep].astype(np.float64)
        T = self.T.reshape(-1)[keep].astype(np.float64)
        if w.std() < 1e-6 or T.std() < 1e-6:
            return None
        return (w - w.mean()) / w.std() - (T - T.mean()) / T.std()

    def _refine(
        self, roi, origin, aff, P, n, iterations, keep, projective=False
    ) -> np.ndarray | None:
        """Inverse-compositional Gauss-Newton on P over the samples in keep (all: None).
        Over some, affine only unless `projective`: the projective terms would bend the
        box freely where left-out columns inside it no longer hold it (a margin beyond
        the view's edge leaves the rest of the box whole, and holds them)."""
        sd_T, H_inv = self.sd_T, self.H_inv
        if keep is not None:
            # the kept samples' template is normalised over them: its gradients are the
            # whole template's over their spread, which scales the step by it
            spread = float(self.T.reshape(-1)[keep].std())
            k = 8 if projective else 6
            sd_k = sd_T[:k, keep]
            H_inv = np.zeros((8, 8))
            H_inv[:k, :k] = np.linalg.pinv(sd_k @ sd_k.T) * spread
            sd_T = np.vstack([sd_k, np.zeros((8 - k, sd_k.shape[1]))])
        P = P.copy()
        for _ in range(iterations):
            e = self._error(roi, origin, aff, P, n, keep)
            if e is None:
                return None
            dp = H_inv @ (sd_T @ e.reshape(-1))
            step = np.array(
                [[1 + dp[0], dp[1], dp[2]], [dp[3], 1 + dp[4], dp[5]], [dp[6], dp[7], 1]]
            )
            P = P @ np.linalg.inv(step)
            P /= P[2, 2]
            if np.abs(dp).max() < 1e-4:
                break
        return P


def _band(e: np.ndarray, n, seen: np.ndarray | None):
    """occluder_mask of an error image: e (ny, nx) over every sample, or (flat) over the
    seen samples ((nx * ny,) bool, row-major), put back in place for the band's columns."""
    if seen is None:
        return occluder_mask(e)
    nx, ny = n
    img = np.zeros(nx * ny)
    img[seen] = e
    return occluder_mask(img.reshape(ny, nx), seen.reshape(ny, nx))


def modest(before: np.ndarray, after: np.ndarray) -> bool:
    """A correction moves every corner by under DRIFT_CORRECTION_MAX of the box's
    diagonal: a larger one is the first template matching something else."""
    size = float(np.linalg.norm(before[2] - before[0]))
    return bool(np.all(np.isfinite(after))) and not (
        np.abs(after - before).max() > DRIFT_CORRECTION_MAX * size
    )
