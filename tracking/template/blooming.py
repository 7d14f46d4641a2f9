"""Blooming suppression: saturated CCD columns in the raw disc image, filled from both sides.

A bright source smears charge along the sensor's columns: a saturated core a few columns
wide, often in a soft glow that adds a column-constant brightness fading over tens of
columns, along the whole column or part of it (a smear that stops short of the rim).
The glow is measured (the median over rows of each column's step to the next: content
varies from row to row, the glow does not) and subtracted; each pixel of the saturated
core is replaced by interpolation between the nearest clean pixels on either side,
taken along whichever of the two natural curves through it crosses the band more
squarely (the paper's choice): the radial line through the disc centre where the pixel
is left or right of the centre, the circle about the centre where it is above or below.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

SATURATED = 250
MIN_RUN = 0.25  # a bloom saturates its columns over at least this share of the rows
MAX_BAND_PX = 48  # wider saturated areas are not a column's bloom (an overexposed sky)
GLOW_REACH_PX = 48  # columns either side of the core where a glow is looked for
MIN_GLOW = 8.0  # grey levels at the core's edge for a glow to count


@dataclass(frozen=True)
class Band:
    """Bloomed columns [u0, u1) of the disc image (the saturated core), over rows
    [v0, v1) (None: every row), with the glow it adds: `glow` (grey levels) over columns
    [glow_u0, glow_u0 + len(glow))."""

    u0: int
    u1: int
    v0: int | None = None
    v1: int | None = None
    glow_u0: int = 0
    glow: np.ndarray | None = field(default=None, compare=False, repr=False)

    def shifted(self, du: int) -> Band:
        """The same band in an image whose columns start du further left."""
        return replace(self, u0=self.u0 + du, u1=self.u1 + du, glow_u0=self.glow_u0 + du)


def find_bloomed_columns(
    image: np.ndarray, min_fraction: float = MIN_RUN, row_step: int = 8
) -> list[Band]:
    """Bands of columns saturated over at least min_fraction of sampled rows, each with
    its rows and its glow."""
    rows = image[::row_step]
    if rows.ndim == 2 and cv2.minMaxLoc(rows)[1] < SATURATED:
        return []  # nothing saturated at all: the usual frame, in one C call
    sat = rows >= SATURATED
    frac = np.count_nonzero(sat, axis=0) / rows.shape[0]
    cols = np.flatnonzero(frac >= min_fraction)
    if cols.size == 0:
        return []
    splits = np.flatnonzero(np.diff(cols) > 1)
    starts = np.concatenate([[cols[0]], cols[splits + 1]])
    ends = np.concatenate([cols[splits], [cols[-1]]]) + 1
    out = []
    for a, b in zip(starts, ends, strict=True):
        if b - a > MAX_BAND_PX:
            continue
        core = sat[:, a:b].mean(axis=1) > 0.5
        v0, v1 = _longest_run(core)
        if (v1 - v0) < 0.9 * len(core):
            band = Band(int(a), int(b), v0 * row_step, min(image.shape[0], v1 * row_step))
        else:
            band = Band(int(a), int(b))
        out.append(_with_glow(image, band))
    return out


def _longest_run(flags: np.ndarray, gap: int = 2) -> tuple[int, int]:
    """[start, end) of the longest run of True, bridging gaps of up to `gap`."""
    idx = np.flatnonzero(flags)
    if idx.size == 0:
        return 0, 0
    breaks = np.flatnonzero(np.diff(idx) > gap + 1)
    s = np.concatenate([[idx[0]], idx[breaks + 1]])
    e = np.concatenate([idx[breaks], [idx[-1]]]) + 1
    k = int(np.argmax(e - s))
    return int(s[k]), int(e[k])


def _column_medians(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Each column's median over its valid rows (0 where none): np.nanmedian's answer
    without its masked-array path, which cost most of a bloomed frame."""
    n = np.count_nonzero(valid, axis=0)
    ordered = np.sort(np.where(valid, values, np.inf), axis=0)  # the invalid ones last
    lo = np.maximum(n - 1, 0) // 2
    hi = np.maximum(n, 1) // 2
    a = np.take_along_axis(ordered, lo[None, :], axis=0)[0]
    b = np.take_along_axis(ordered, np.minimum(hi, len(values) - 1)[None, :], axis=0)[0]
    return np.where(n > 0, (a + b) / 2, 0.0).astype(np.float32)


def _with_glow(image: np.ndarray, band: Band) -> Band:
    """The band with the glow about its core measured (None if there is none)."""
    H, W = image.shape[:2]
    g0, g1 = max(0, band.u0 - GLOW_REACH_PX), min(W, band.u1 + GLOW_REACH_PX)
    r0, r1 = (0, H) if band.v0 is None else (band.v0, band.v1)
    rows = image[r0:r1:4, g0:g1].astype(np.float32)
    if rows.shape[0] < 8 or g1 - g0 < 4:
        return band
    step = rows[:, 1:] - rows[:, :-1]
    clipped = (rows[:, 1:] >= SATURATED) | (rows[:, :-1] >= SATURATED) | (rows[:, 1:] <= 2)
    d = _column_medians(step, ~clipped)
    glow = np.zeros(g1 - g0, np.float32)
    cl, cr = band.u0 - g0, band.u1 - g0  # the core within the window
    glow[1 : cl + 1] = np.cumsum(d[:cl])  # from the far left, rising toward the core
    glow[cr - 1 : len(glow) - 1] = np.cumsum(-d[cr - 1 :][::-1])[::-1]  # from the far right
    glow[cl:cr] = 255.0
    glow = np.clip(glow, 0.0, 255.0)
    left, right = glow[cl - 1] if cl > 0 else 0.0, glow[cr] if cr < len(glow) else 0.0
    if max(left, right) < MIN_GLOW:
        return band
    return replace(band, glow_u0=g0, glow=glow)


def suppress_blooming(
    image: np.ndarray,
    cx: float,
    cy: float,
    rows: tuple[int, int] | None = None,
    bands: list[Band] | None = None,
    filled: list[tuple[int, int, int, int]] | None = None,
) -> np.ndarray:
    """A copy of image with bloomed bands filled in (the image itself if none).

    rows limits the work to image rows [r0, r1) (the tracker's region); None: all rows.
    filled, when given, receives each filled block (u0, u1, v0, v1): what was invented.
    """
    bands = find_bloomed_columns(image) if bands is None else bands
    if not bands:
        return image
    out = image.copy()
    H, W = image.shape[:2]
    r0, r1 = (0, H) if rows is None else (max(0, rows[0]), min(H, rows[1]))
    if r1 <= r0:
        return out
    for band in bands:
        b0, b1 = r0, r1
        if band.v0 is not None:
            b0, b1 = max(r0, band.v0), min(r1, band.v1)
        if b1 <= b0:
            continue
        u0, u1 = band.u0, band.u1
        if band.glow is not None:
            # the glow is additive: take it away; where it saturated the content is
            # lost, and the core to fill widens to those columns
            g0 = band.glow_u0
            g1 = g0 + len(band.glow)
            block = out[b0:b1, g0:g1].astype(np.float32)
            lost = block >= SATURATED
            out[b0:b1, g0:g1] = np.clip(block - band.glow[None, :] + 0.5, 0, 255).astype(out.dtype)
            wide = np.flatnonzero(lost.mean(axis=0) > 0.2) + g0
            if wide.size:
                u0, u1 = min(u0, int(wide.min())), max(u1, int(wide.max()) + 1)
        _fill_core(out, u0, u1, b0, b1, cx, cy)
        if filled is not None:
            filled.append((u0, u1, b0, b1))
    return out


def _fill_core(out, u0: int, u1: int, r0: int, r1: int, cx: float, cy: float) -> None:
    """Columns [u0, u1) of rows [r0, r1) of out interpolated from the clean columns either
    side (read before any of the band is written)."""
    W = out.shape[1]
    left, right = u0 - 1.0, float(u1)  # clean columns either side
    if left < 0 or right > W - 1:
        return
    v, u = np.mgrid[r0:r1, u0:u1].astype(np.float64)
    du, dv = u - cx, v - cy
    radial = np.abs(du) >= np.abs(dv)  # left/right of centre: radial line is ~horizontal
    # radial line through the centre and the pixel, at the two clean columns
    with np.errstate(divide="ignore", invalid="ignore"):
        kl = (left - cx) / du
        kr = (right - cx) / du
    vl_rad, vr_rad = cy + kl * dv, cy + kr * dv
    # circle about the centre through the pixel, at the two clean columns
    r2 = du * du + dv * dv
    sign = np.where(dv >= 0, 1.0, -1.0)
    vl_circ = cy + sign * np.sqrt(np.clip(r2 - (left - cx) ** 2, 0, None))
    vr_circ = cy + sign * np.sqrt(np.clip(r2 - (right - cx) ** 2, 0, None))
    vl = np.where(radial, vl_rad, vl_circ)
    vr = np.where(radial, vr_rad, vr_circ)
    vl, vr = np.nan_to_num(vl, nan=cy), np.nan_to_num(vr, nan=cy)
    a, b = _column_at(out, int(left), vl), _column_at(out, int(right), vr)
    w = (u - left) / (right - left)
    if a.ndim > w.ndim:  # a colour image: the same weight for each channel
        w = w[..., None]
    out[r0:r1, u0:u1] = np.clip(a * (1 - w) + b * w + 0.5, 0, 255).astype(out.dtype)


def _column_at(image: np.ndarray, u: int, v: np.ndarray) -> np.ndarray:
    """image's column u at rows v (linear between rows, the end rows beyond them): the
    one column read, where a remap would need the whole image as floats."""
    column = image[:, u].astype(np.float32)
    rows = np.arange(len(column), dtype=np.float32)
    if column.ndim == 1:
        return np.interp(v, rows, column)
    return np.stack([np.interp(v, rows, c) for c in column.T], axis=-1)
