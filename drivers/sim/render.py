"""Ray-casting renderer: the camera's per-pixel rays are built once; each frame only
rotates the scene into the camera frame and intersects.

Each surface is intersected only inside the image rectangle its outline projects to,
so the per-frame cost follows what is on screen, not the size of the world.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from drivers.sim.world import Surface, World
from tracking.frames import Pose
from tracking.omnicam import Camera, UnifiedCamera, pixel_ray_grid

_EDGE_SAMPLES = 12


@dataclass(frozen=True)
class ImagingEffects:
    """What the sensor adds: noise (grey levels), global gain, blooming."""

    noise_std: float = 2.0
    gain: float = 1.0
    blooming: bool = True


class RayCaster:
    """Renders grey 8-bit images of a World through any camera model."""

    def __init__(self, world: World, camera: Camera, seed: int = 0) -> None:
        self.world = world
        self.camera = camera
        rays, mask = pixel_ray_grid(camera)
        self.rays = np.ascontiguousarray(rays)  # (H, W, 3) float32, camera frame
        self.mask = mask
        self._mask_u8 = mask.astype(np.uint8)
        self.pixel_angle = camera.nominal_pixel_angle_rad()
        H, W = mask.shape
        self._depth = np.empty((H, W), np.float32)
        self._image = np.empty((H, W), np.uint8)
        self._noise = np.empty((H, W), np.int16)
        cv2.setRNGSeed(seed)

    # ------------------------------------------------------------------ per frame
    def render(
        self, camera_pose: Pose, t_s: float = 0.0, effects: ImagingEffects = ImagingEffects()
    ) -> np.ndarray:
        """A new image (H, W) uint8 of the world at time t_s from a camera pose (world)."""
        R_wc = camera_pose.rotation.astype(np.float32)
        C = camera_pose.position_m
        depth, img = self._depth, self._image
        depth.fill(np.inf)
        self._sky_and_ground(R_wc, C, depth, img)
        surfaces = self.world.surfaces_at(t_s)
        R_cw = R_wc.T.astype(np.float64)
        for s in surfaces:
            self._draw_surface(s, R_cw, C, depth, img)
        bloom = None
        if self.world.sun_direction is not None:
            bloom = self._sun(R_cw, depth, img, effects.blooming)
        out = img
        if effects.gain != 1.0:
            out = cv2.convertScaleAbs(img, alpha=effects.gain)
        if effects.noise_std > 0:
            cv2.randn(self._noise, 0.0, effects.noise_std)
            out = cv2.add(out, self._noise, dtype=cv2.CV_8U)
        else:
            out = out.copy()
        out = cv2.multiply(out, self._mask_u8)
        if bloom is not None:  # a CCD smears the charge along the whole column
            out[:, bloom[0] : bloom[1]] = 255
        return out

    def _sky_and_ground(
        self, R_wc: np.ndarray, C: np.ndarray, depth: np.ndarray, img: np.ndarray
    ) -> None:
        w = self.world
        # sky: brightness by world elevation, whole image
        rz = cv2.transform(self.rays, R_wc[2:3]).reshape(self.mask.shape)
        sky = np.maximum(rz, np.float32(0)) * np.float32(w.sky_zenith - w.sky_horizon) + np.float32(
            w.sky_horizon
        )
        img[...] = sky.astype(np.uint8)
        x0, y0, x1, y1 = self._ground_bbox(R_wc)
        rw = cv2.transform(self.rays[y0:y1, x0:x1], R_wc)
        rz = rw[..., 2]
        below = rz < -1e-4
        if not below.any():
            return
        # distance along the ray to the plane z = 0, capped so coordinates stay bounded
        tex = w.ground.texture
        ppm = w.ground.texture_scale[0]
        top = len(tex.levels) - 1
        t_max = np.float32(2.0 ** (top + 1) / (self.pixel_angle * ppm))
        t = np.minimum(np.float32(-C[2]) / np.minimum(rz, np.float32(-1e-6)), t_max)
        dsub, isub = depth[y0:y1, x0:x1], img[y0:y1, x0:x1]
        below_u8 = below.view(np.uint8)
        cv2.copyTo(t, below_u8, dsub)
        # level of detail: footprint of one pixel in texels, one level per octave. On the
        # ground a pixel's footprint is stretched along the range by 1 / sin(depression):
        # taking the geometric mean of the two sides keeps the far ground from aliasing
        # (it shimmered from frame to frame) without blurring it across
        stretch = np.sqrt(np.float32(1.0) / np.maximum(-rz, np.float32(1.0 / 64)))
        foot = t * np.float32(self.pixel_angle * ppm) * stretch
        level = np.zeros(t.shape, np.uint8)
        for k in range(1, top + 1):
            level += (foot >= np.float32(2.0**k)).view(np.uint8)
        level[~below] = 255
        coarse = level[::8, ::8]
        for k in range(top + 1):
            ys, xs = np.nonzero(coarse == k)
            if ys.size == 0:
                continue
            a0, a1 = max(0, ys.min() * 8 - 8), min(t.shape[0], ys.max() * 8 + 9)
            b0, b1 = max(0, xs.min() * 8 - 8), min(t.shape[1], xs.max() * 8 + 9)
            scale = 0.5**k
            h, wd = tex.levels[k].shape
            ox = np.float32((C[0] * ppm * scale) % wd - 0.5)
            oy = np.float32((C[1] * ppm * scale) % h - 0.5)
            ts = t[a0:a1, b0:b1] * np.float32(ppm * scale)
            mx = ts * rw[a0:a1, b0:b1, 0] + ox
            my = ts * rw[a0:a1, b0:b1, 1] + oy
            vals = cv2.remap(tex.levels[k], mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            sel = (level[a0:a1, b0:b1] == k).view(np.uint8)
            cv2.copyTo(vals, sel, isub[a0:a1, b0:b1])

    def _ground_bbox(self, R_wc: np.ndarray) -> tuple[int, int, int, int]:
        """Pixel rectangle holding every ray that points below the world horizon."""
        H, W = self.mask.shape
        a = np.linspace(-math.pi, math.pi, 73)
        horizon = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)
        nadir = np.array([[0.0, 0.0, -1.0]])
        cam = np.concatenate([horizon, nadir]) @ R_wc.astype(np.float64)  # world -> camera
        uv = self.camera.project(cam)
        if not np.all(np.isfinite(uv)):
            return 0, 0, W, H
        x0, y0 = np.floor(uv.min(axis=0)).astype(int) - 3
        x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 4
        return max(0, x0), max(0, y0), max(1, min(W, x1)), max(1, min(H, y1))

    def _bbox(self, surface: Surface, R_cw: np.ndarray, C: np.ndarray):
        """Pixel rectangle (x0, y0, x1, y1) holding the surface's image, or None."""
        H, W = self.mask.shape
        k = np.linspace(0.0, 1.0, _EDGE_SAMPLES)
        c = surface.corners()
        pts = np.concatenate([c[i] + np.outer(k, c[(i + 1) % 4] - c[i]) for i in range(4)])
        cam = (pts - C) @ R_cw.T
        if np.any(np.linalg.norm(cam, axis=1) < 1e-9):
            return 0, 0, W, H
        uv = self.camera.project(cam)
        if not np.all(np.isfinite(uv)):
            return 0, 0, W, H
        x0, y0 = np.floor(uv.min(axis=0)).astype(int) - 2
        x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + 3
        x0, y0, x1, y1 = max(0, x0), max(0, y0), min(W, x1), min(H, y1)
        if x1 <= x0 or y1 <= y0:
            return None
        return x0, y0, x1, y1

    def _draw_surface(
        self, s: Surface, R_cw: np.ndarray, C: np.ndarray, depth: np.ndarray, img: np.ndarray
    ) -> None:
        n = s.normal
        d = s.origin_m - C
        if d @ n >= 0:  # seen from behind
            return
        box = self._bbox(s, R_cw, C)
        if box is None:
            return
        x0, y0, x1, y1 = box
        M = np.stack([R_cw @ s.u_axis, R_cw @ s.v_axis, R_cw @ n]).astype(np.float32)
        uvn = cv2.transform(self.rays[y0:y1, x0:x1], M)  # ray . u, ray . v, ray . n
        nr = uvn[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.float32(d @ n) / nr
        sm = t * uvn[..., 0] - np.float32(d @ s.u_axis)  # metres along u from the origin
        qm = t * uvn[..., 1] - np.float32(d @ s.v_axis)  # metres up v
        dsub = depth[y0:y1, x0:x1]
        # anti-aliased edges: each pixel's coverage from its distance to the nearest edge,
        # in pixels (footprint t * pixel angle / |cos incidence|), so an edge moves smoothly
        # across the image instead of in whole-pixel steps
        with np.errstate(divide="ignore", invalid="ignore"):
            inside = np.minimum(
                np.minimum(sm, np.float32(s.width_m) - sm),
                np.minimum(qm, np.float32(s.height_m) - qm),
            )
            alpha = np.clip(inside * (-nr / (t * np.float32(self.pixel_angle))) + 0.5, 0, 1)
        hit = (nr < 0) & (t < dsub) & (alpha > 0)
        if not hit.any():
            return
        su, sv = s.texture_scale
        foot = float(np.percentile(t[hit][::7], 25)) * self.pixel_angle * max(su, sv)
        k = int(np.clip(math.floor(math.log2(max(foot, 1.0))), 0, len(s.texture.levels) - 1))
        scale = 0.5**k
        # texel i covers [i, i+1) of the continuous coordinate: its centre is i + 0.5
        mx = sm * np.float32(su * scale) - np.float32(0.5)
        my = (np.float32(s.height_m) - qm) * np.float32(sv * scale) - np.float32(0.5)
        border = cv2.BORDER_WRAP if s.px_per_m is not None else cv2.BORDER_REPLICATE
        vals = cv2.remap(s.texture.levels[k], mx, my, cv2.INTER_LINEAR, borderMode=border)
        if s.brightness != 1.0:
            vals = cv2.convertScaleAbs(vals, alpha=s.brightness)
        isub = img[y0:y1, x0:x1]
        base = isub.astype(np.float32)
        blended = base + alpha * (vals.astype(np.float32) - base)
        hit_u8 = hit.view(np.uint8)
        cv2.copyTo((blended + 0.5).astype(np.uint8), hit_u8, isub)
        cv2.copyTo(t, (hit & (alpha >= 0.5)).view(np.uint8), dsub)

    def _sun(
        self, R_cw: np.ndarray, depth: np.ndarray, img: np.ndarray, blooming: bool
    ) -> tuple[int, int] | None:
        """Draw the sun if it is in view; the columns it blooms, if any."""
        sun_cam = R_cw @ self.world.sun_direction
        if not bool(self.camera.imaged(sun_cam)):
            return None
        u, v = self.camera.project(sun_cam)
        H, W = img.shape
        ui, vi = int(round(u)), int(round(v))
        if not (0 <= ui < W and 0 <= vi < H) or np.isfinite(depth[vi, ui]):
            return None  # occluded by something: no sun, no bloom
        cv2.circle(img, (ui, vi), 5, 255, -1)
        if blooming and isinstance(self.camera, UnifiedCamera):
            hw = self.world.sun_bloom_half_width_px
            return max(0, ui - hw), min(W, ui + hw + 1)
        return None
