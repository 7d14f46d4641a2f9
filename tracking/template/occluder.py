"""An occluder across part of a template: the columns of an alignment's error that stand
out from the rest (an upright one: a pole, a passer-by) or, when none do, its rows (a
lying one: a crate or a car's body rising over the target's lower part as the vehicle
nears it). Pure functions on error images."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# columns (rows) whose mean squared error is this many times the median (and at least
# OCCLUDER_MIN, per unit-variance sample) seed a band; it runs on over neighbours at half
# that bar, since an occluder stands out less where the target behind it looks like it
OCCLUDER_RATIO = 4.0
OCCLUDER_MIN = 0.6
# of the template's columns (rows) in the view, the band's core (not its edges): past it
# too little is left (one coming in from a side or from below has reached the designated
# centre by then anyway)
MAX_OCCLUDED = 0.5


def occluder_band(e: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(core, band), each (nx,) bool: the columns of an error image e (ny, nx; the warped
    patch minus the template, both variance-normalised) that an occluder covers, and the
    same with its half-covered edges; None when no column stands out."""
    return _band(e, None)


@dataclass(frozen=True)
class OccluderBand:
    """An occluder's band across a template, in template samples."""

    covered: np.ndarray  # (ny, nx) bool: the samples it covers, with its half-covered edges
    core: np.ndarray  # (k,) int: the columns (upright) or rows (lying) its core covers
    upright: bool
    share: float  # of the columns (rows) in the view, the core's

    def reaches(self, column: float, row: float) -> bool:
        """Whether a point of the template (continuous sample coordinates) is behind the
        band: within half a sample of its core's extent, which is the middle of a
        half-covered edge sample, where the occluder's edge is expected. (The sample
        nearest the point is no such test: a point just inside a core column's
        neighbour is then hidden from up to 1.5 samples beyond the core.)"""
        at = column if self.upright else row
        return bool(np.abs(self.core - at).min() <= 0.5 + EDGE_MARGIN)


# of a sample, beyond the core's extent: the middle of its half-covered edge sample
EDGE_MARGIN = 0.5


def find_occluder(e: np.ndarray, seen: np.ndarray | None = None) -> OccluderBand | None:
    """The band of an occluder across an error image: upright bands first, rows only when
    no column stands out; None when neither does. e: as occluder_band; seen (ny, nx)
    bool: the samples that count (the others, out of the view, are no evidence), all if
    None."""
    ny, nx = e.shape
    seen_t = None if seen is None else seen.T
    for err, valid, upright in ((e, seen, True), (e.T, seen_t, False)):
        found = _band(err, valid)
        if found is not None:
            core, band = found
            lines = len(core) if valid is None else int(valid.any(axis=0).sum())
            covered = band[None, :] if upright else band[:, None]
            return OccluderBand(
                np.broadcast_to(covered, (ny, nx)),
                np.flatnonzero(core),
                upright,
                float(core.sum()) / max(lines, 1),
            )
    return None


def occluder_mask(e: np.ndarray, seen: np.ndarray | None = None) -> tuple[np.ndarray, float] | None:
    """(covered, share) of find_occluder's band, or None."""
    found = find_occluder(e, seen)
    return None if found is None else (found.covered, found.share)


def _band(e: np.ndarray, seen: np.ndarray | None) -> tuple[np.ndarray, np.ndarray] | None:
    """occluder_band over the samples in seen (all if None): columns wholly out of it are
    in neither the median nor the band."""
    if seen is None:
        valid = None
        col = (e * e).mean(axis=0)
    else:
        valid = seen.any(axis=0)
        col = (e * e * seen).sum(axis=0)[valid] / seen.sum(axis=0)[valid]
    if col.size == 0:
        return None
    ordered = np.sort(col)  # the median without np.median's overhead (a few columns)
    m = len(col) // 2
    median = ordered[m] if len(col) % 2 else (ordered[m - 1] + ordered[m]) / 2
    bar = max(OCCLUDER_RATIO * float(median), OCCLUDER_MIN)
    core = col > bar
    if not core.any():
        return None
    # the band runs on over neighbours at half the bar: each run of such columns that
    # holds a column over the bar
    weak = np.concatenate([[False], col > 0.5 * bar, [False]])
    edges = np.flatnonzero(weak[1:] != weak[:-1])  # run starts and ends, alternating
    held = np.concatenate([[0], np.cumsum(core)])
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        if held[b] > held[a]:
            core[a:b] = True
    band = core.copy()
    band[1:] |= core[:-1]
    band[:-1] |= core[1:]
    if valid is None or valid.all():
        return core, band
    core_all, band_all = np.zeros(len(valid), bool), np.zeros(len(valid), bool)
    core_all[valid], band_all[valid] = core, band
    return core_all, band_all
