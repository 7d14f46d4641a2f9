"""An occluder across part of a template: the columns of an alignment's error that stand
out from the rest (an upright one: a pole, a passer-by) or, when none do, its rows (a
lying one: a crate or a car's body rising over the target's lower part as the vehicle
nears it). Pure functions on error images."""

from __future__ import annotations

import numpy as np

# columns whose mean squared error is this many times the median (and at least
# OCCLUDER_MIN, per unit-variance sample) seed a band; it runs on over neighbours at half
# that bar, since an occluder stands out less where the target behind it looks like it
OCCLUDER_RATIO = 4.0
OCCLUDER_MIN = 0.6
# of the template's columns, the band's core (not its edges): past it too little is left
# (one coming in from a side has reached the designated centre by then anyway)
MAX_OCCLUDED = 0.5


def occluder_band(
    e: np.ndarray, seen: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray] | None:
    """(core, band), each (nx,) bool: the columns of an error image e (ny, nx; the warped
    patch minus the template, both variance-normalised) that an occluder covers, and the
    same with its half-covered edges; None when no column stands out. seen (ny, nx) bool:
    the samples that count (the others, out of the view, are no evidence), all if None."""
    if seen is None:
        col = (e * e).mean(axis=0)
    else:
        col = (e * e * seen).sum(axis=0) / np.maximum(seen.sum(axis=0), 1)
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
    return core, band


def occluder_mask(e: np.ndarray, seen: np.ndarray | None = None) -> tuple[np.ndarray, float] | None:
    """(covered, share): the samples (ny, nx bool) an occluder's band covers, with its
    half-covered edges, and the share of the columns (upright band) or rows (lying band)
    its core covers; upright bands first, rows only when no column stands out. None when
    neither does. e, seen: as occluder_band."""
    ny, nx = e.shape
    found = occluder_band(e, seen)
    if found is not None:
        core, band = found
        return np.broadcast_to(band[None, :], (ny, nx)), float(core.mean())
    found = occluder_band(e.T, None if seen is None else seen.T)
    if found is not None:
        core, band = found
        return np.broadcast_to(band[:, None], (ny, nx)), float(core.mean())
    return None
