"""An upright occluder (a pole, a passer-by) across part of a template: the columns of an
alignment's error that stand out from the rest. Pure functions on error images."""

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
