"""Cameras to test with: the sequence format's v1.1 examples, and checkerboards rendered
through a camera model (photographs with known answers)."""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

# shared/specs/omni-sequence.md's format v1.1 examples
SPEC_MEI = {
    "model": "mei",
    "xi": 0.95,
    "fx": 224.0,
    "fy": 228.5,
    "cx": 515.3,
    "cy": 508.7,
    "k1": -0.01,
    "k2": 0.0005,
    "p1": 0.0004,
    "p2": -0.0003,
    "width": 1024,
    "height": 1024,
    "min_elevation_deg": -55.0,
    "max_elevation_deg": 35.0,
}
SPEC_EQUIRECT = {"model": "equirectangular", "width": 1440, "height": 720}


_RAYS: dict[tuple[str, int], np.ndarray] = {}


def _sample_rays(model, s: int) -> np.ndarray:
    """The model's rays through every sub-pixel sample (H s, W s, 3): the same for every
    board a test renders through that model, so made once."""
    key = (repr(model), s)
    if key not in _RAYS:
        v, u = np.mgrid[0 : model.height * s, 0 : model.width * s].astype(np.float64)
        uv = np.stack([(u + 0.5) / s - 0.5, (v + 0.5) / s - 0.5], axis=-1)
        _RAYS.clear()  # one model at a time: the tests go model by model
        _RAYS[key] = model.pixel_to_ray(uv)
    return _RAYS[key]


def render_board(
    model, rvec, t, cols: int, rows: int, square_m: float, seed: int = 0, supersample: int = 3
) -> np.ndarray:
    """A grey (H, W) photograph of a board of cols x rows inner corners at pose (rvec,
    t: board -> optical), through `model`, with a margin, sensor noise and a little blur.
    The board's corner (i, j) is at (i, j) squares from its first inner corner."""
    W, H = model.width, model.height
    rays = _sample_rays(model, supersample)
    R = Rotation.from_rotvec(rvec).as_matrix()
    rb = rays @ R  # rays in the board frame (R^T r)
    ob = -(R.T @ np.asarray(t, float))  # the camera centre in the board frame
    with np.errstate(all="ignore"):
        k = -ob[2] / rb[..., 2]
        x = (ob[0] + k * rb[..., 0]) / square_m
        y = (ob[1] + k * rb[..., 1]) / square_m
    hit = np.isfinite(k) & (k > 0)
    on = hit & (x > -2) & (x < cols + 1) & (y > -2) & (y < rows + 1)
    squares = hit & (x > -1) & (x < cols) & (y > -1) & (y < rows)
    dark = (np.floor(np.nan_to_num(x)) + np.floor(np.nan_to_num(y))) % 2 == 0
    img = np.full(rays.shape[:2], 110.0)
    img[on] = 225.0
    img[squares & dark] = 30.0
    img = cv2.resize(img.astype(np.float32), (W, H), interpolation=cv2.INTER_AREA)
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(img, (0, 0), 0.7) + rng.normal(0, 2.0, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def poses_around(
    n: int, distance_m: float, seed: int = 0, axis_spread_deg: float = 60.0, board_m: float = 0.3
) -> list[tuple[np.ndarray, np.ndarray]]:
    """n board poses facing the camera from directions spread about its axis."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        az = 2 * np.pi * k / n + rng.uniform(-0.2, 0.2)
        off = np.radians(rng.uniform(0.3, 1.0) * axis_spread_deg)
        d = np.array([np.sin(off) * np.cos(az), np.sin(off) * np.sin(az), np.cos(off)])
        centre = d * distance_m * rng.uniform(0.85, 1.15)
        # the board faces the camera (its z toward it), tilted a little, turned at random
        z = -d
        x = np.cross([0.0, 1.0, 0.0], z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        R = np.stack([x, y, z], axis=1)
        tilt = Rotation.from_rotvec(rng.uniform(-0.35, 0.35, 3) * [1, 1, 3]).as_matrix()
        R = R @ tilt
        # the board's origin is its first inner corner: centre the board on the ray
        t = centre - R @ np.array([board_m / 2, board_m * 0.35, 0.0])
        out.append((Rotation.from_matrix(R).as_rotvec(), t))
    return out
