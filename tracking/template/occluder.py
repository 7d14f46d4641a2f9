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


def occluder_band(e: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """(core, band), each (nx,) bool: the columns of an error image e (ny, nx; the warped
    patch minus the template, both variance-normalised) that an occluder covers, and the
    same with its half-covered edges; None when no column stands out."""
    col = (e * e).mean(axis=0)
    bar = max(OCCLUDER_RATIO * float(np.median(col)), OCCLUDER_MIN)
    core = col > bar
    if not core.any():
        return None
    weak = col > 0.5 * bar
    while True:
        grown = core.copy()
        grown[1:] |= core[:-1]
        grown[:-1] |= core[1:]
        grown &= weak
        grown |= core
        if (grown == core).all():
            break
        core = grown
    band = core.copy()
    band[1:] |= core[:-1]
    band[:-1] |= core[1:]
    return core, band
