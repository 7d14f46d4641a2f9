"""Blooming suppression: saturated CCD columns in the raw disc image, filled from both sides.

A bright source smears charge along whole columns of the sensor. Each bloomed pixel is
replaced by interpolation between the nearest clean pixels on either side of the band,
taken along whichever of the two natural curves through it crosses the band more
squarely (the paper's choice): the radial line through the disc centre where the pixel
is left or right of the centre, the circle about the centre where it is above or below.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

SATURATED = 250


@dataclass(frozen=True)
class Band:
    """Bloomed columns [u0, u1) of the disc image."""

    u0: int
    u1: int


def find_bloomed_columns(
    image: np.ndarray, min_fraction: float = 0.9, row_step: int = 8
) -> list[Band]:
    """Bands of columns saturated over at least min_fraction of sampled rows."""
    rows = image[::row_step]
    if rows.ndim == 2 and cv2.minMaxLoc(rows)[1] < SATURATED:
        return []  # nothing saturated at all: the usual frame, in one C call
    frac = np.count_nonzero(rows >= SATURATED, axis=0) / rows.shape[0]
    cols = np.flatnonzero(frac >= min_fraction)
    if cols.size == 0:
        return []
    splits = np.flatnonzero(np.diff(cols) > 1)
    starts = np.concatenate([[cols[0]], cols[splits + 1]])
    ends = np.concatenate([cols[splits], [cols[-1]]]) + 1
    return [Band(int(a), int(b)) for a, b in zip(starts, ends, strict=True)]


def suppress_blooming(
    image: np.ndarray,
    cx: float,
    cy: float,
    rows: tuple[int, int] | None = None,
    bands: list[Band] | None = None,
) -> np.ndarray:
    """A copy of image with bloomed bands filled in (the image itself if none).

    rows limits the work to image rows [r0, r1) (the tracker's region); None: all rows.
    """
    bands = find_bloomed_columns(image) if bands is None else bands
    if not bands:
        return image
    out = image.copy()
    H, W = image.shape[:2]
    r0, r1 = (0, H) if rows is None else (max(0, rows[0]), min(H, rows[1]))
    if r1 <= r0:
        return out
    src = image.astype(np.float32)
    for band in bands:
        left, right = band.u0 - 1.0, float(band.u1)  # clean columns either side
        if left < 0 or right > W - 1:
            continue
        v, u = np.mgrid[r0:r1, band.u0 : band.u1].astype(np.float64)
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
        a, b = _column_at(src, left, vl), _column_at(src, right, vr)
        w = ((u - left) / (right - left)).astype(np.float32)
        out[r0:r1, band.u0 : band.u1] = np.clip(a * (1 - w) + b * w + 0.5, 0, 255).astype(out.dtype)
    return out


def _column_at(src: np.ndarray, u: float, v: np.ndarray) -> np.ndarray:
    """src sampled (bilinear) at column u and rows v."""
    return cv2.remap(
        src,
        np.full(v.shape, u, np.float32),
        v.astype(np.float32),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
