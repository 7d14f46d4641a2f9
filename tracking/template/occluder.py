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
MAX_OCCLUDED = 0.4


def occluder_columns(e: np.ndarray, edges: bool = True) -> np.ndarray | None:
    """(nx,) bool: the columns of an error image e (ny, nx; the warped patch minus the
    template, both variance-normalised) that an occluder's band covers, with its
    half-covered edges (edges=False: without them); None when no column stands out."""
    col = (e * e).mean(axis=0)
    bar = max(OCCLUDER_RATIO * float(np.median(col)), OCCLUDER_MIN)
    bad = col > bar
    if not bad.any():
        return None
    weak = col > 0.5 * bar
    while True:
        grown = bad.copy()
        grown[1:] |= bad[:-1]
        grown[:-1] |= bad[1:]
        grown &= weak
        grown |= bad
        if (grown == bad).all():
            break
        bad = grown
    if edges:
        bad[1:] |= bad[:-1].copy()
        bad[:-1] |= bad[1:].copy()
    return bad
