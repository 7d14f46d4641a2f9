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
from tracking.cameras import Camera, PinholeCamera, UnifiedCamera, pixel_ray_grid
from tracking.frames import Pose


@dataclass(frozen=True)
class ImagingEffects:
    """What the sensor adds: noise (grey levels), global gain, blooming; and what a cheaper
    camera adds: motion blur (the turn swept during the exposure, about the image centre),
    a response curve (out = 255 (in / 255)^gamma) and JPEG compression (quality 1-100)."""

    noise_std: float = 2.0
    gain: float = 1.0
    blooming: bool = True
    blur_deg: float = 0.0
    gamma: float = 1.0
    jpeg_quality: int = 0  # 0: none


_MAP_COLS = 512  # remap maps are 2-D: the ground pixels go through in rows this long


@dataclass(frozen=True)
class _GroundGeometry:
    """What the sky and ground need that depends only on the camera's tilt and height."""

    key: tuple
    sky: np.ndarray  # (H, W) uint8
    box: tuple[int, int, int, int] | None  # pixels below the horizon, or None
    below_u8: np.ndarray | None  # (h, w) of the box
    t_box: np.ndarray | None  # (h, w) float32: range to the ground along each ray (m)
    rays: np.ndarray | None  # (N, 1, 3) float32: ground rays by level, camera frame
    ts: np.ndarray | None  # (N,) float32: range times texels per metre at the level
    levels: tuple  # (level, start, n, n_padded, flat image indices)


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
        self._ground: _GroundGeometry | None = None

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
        for s, box in zip(surfaces, self._boxes(surfaces, R_cw, C), strict=True):
            if box is not None:
                self._draw_surface(s, box, R_cw, C, depth, img)
        bloom = None
        if self.world.sun_direction is not None:
            bloom = self._sun(R_cw, depth, img, effects.blooming)
        out = img
        if effects.blur_deg:
            out = self._turn_blur(img, effects.blur_deg)
        if effects.gain != 1.0:
            out = cv2.convertScaleAbs(out, alpha=effects.gain)
        if effects.noise_std > 0:
            cv2.randn(self._noise, 0.0, effects.noise_std)
            out = cv2.add(out, self._noise, dtype=cv2.CV_8U)
        else:
            out = out.copy()
        out = cv2.multiply(out, self._mask_u8)
        if bloom is not None:  # a CCD smears the charge along the column
            self._bloom(out, *bloom)
        if effects.gamma != 1.0:
            curve = 255.0 * (np.arange(256) / 255.0) ** effects.gamma
            out = cv2.LUT(out, np.clip(np.round(curve), 0, 255).astype(np.uint8))
        if effects.jpeg_quality:
            ok, buf = cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, effects.jpeg_quality])
            if not ok:
                raise RuntimeError("JPEG encoding of a rendered frame failed")
            out = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
        return out

    def _turn_blur(self, img: np.ndarray, sweep_deg: float, samples: int = 5) -> np.ndarray:
        """The image averaged over a turn of sweep_deg about the principal point (an
        upward omnicam's yaw), as an exposure that lasts while the vehicle turns."""
        cam = self.camera
        centre = (
            float(getattr(cam, "cx", img.shape[1] / 2)),
            float(getattr(cam, "cy", img.shape[0] / 2)),
        )
        acc = np.zeros(img.shape, np.float32)
        for a in np.linspace(-sweep_deg / 2, sweep_deg / 2, samples):
            M = cv2.getRotationMatrix2D(centre, float(a), 1.0)
            acc += cv2.warpAffine(img, M, (img.shape[1], img.shape[0]), flags=cv2.INTER_LINEAR)
        return (acc / samples + 0.5).astype(np.uint8)

    def _bloom(self, out: np.ndarray, u0: int, u1: int, v_sun: int) -> None:
        w = self.world
        if w.sun_bloom_style == "column":
            out[:, u0:u1] = 255
            return
        H, W = out.shape
        rows = slice(0, H)
        if w.sun_bloom_style == "smear":  # toward the nearer edge of the frame, part way
            reach = int(round(w.sun_bloom_reach * (v_sun if v_sun < H / 2 else H - v_sun)))
            rows = (
                slice(max(0, v_sun - reach), v_sun + 1)
                if v_sun < H / 2
                else slice(v_sun, min(H, v_sun + reach + 1))
            )
        halo = max(w.sun_bloom_halo_px, 1e-3)
        lo, hi = max(0, u0 - int(3 * halo)), min(W, u1 + int(3 * halo))
        u = np.arange(lo, hi, dtype=np.float32)
        dist = np.maximum(0.0, np.maximum(u0 - u, u - (u1 - 1)))
        glow = 255.0 * np.exp(-0.5 * (dist / halo) ** 2)  # 255 over the core, fading out
        block = out[rows, lo:hi].astype(np.float32)
        out[rows, lo:hi] = np.clip(block + glow[None, :], 0, 255).astype(np.uint8)

    def _sky_and_ground(
        self, R_wc: np.ndarray, C: np.ndarray, depth: np.ndarray, img: np.ndarray
    ) -> None:
        g = self._ground_geometry(R_wc, C)
        img[...] = g.sky
        if g.box is None:
            return
        x0, y0, x1, y1 = g.box
        cv2.copyTo(g.t_box, g.below_u8, depth[y0:y1, x0:x1])
        tex = self.world.ground.texture
        ppm = self.world.ground.texture_scale[0]
        rw = cv2.transform(g.rays, R_wc)  # (N, 1, 3): the ground rays, in world axes
        flat = img.reshape(-1)
        for k, start, n, n_pad, idx in g.levels:
            scale = 0.5**k
            h, wd = tex.levels[k].shape
            ox = np.float32((C[0] * ppm * scale) % wd - 0.5)
            oy = np.float32((C[1] * ppm * scale) % h - 0.5)
            ts = g.ts[start : start + n_pad]
            mx = (ts * rw[start : start + n_pad, 0, 0] + ox).reshape(-1, _MAP_COLS)
            my = (ts * rw[start : start + n_pad, 0, 1] + oy).reshape(-1, _MAP_COLS)
            vals = cv2.remap(tex.levels[k], mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
            flat[idx] = vals.reshape(-1)[:n]

    def _ground_geometry(self, R_wc: np.ndarray, C: np.ndarray) -> _GroundGeometry:
        """Sky, ground depth and the ground pixels grouped by texture level: they depend
        only on the camera's tilt (the world's up axis in the camera) and height, so a
        vehicle on flat ground builds them once; yaw and position change only the
        texture coordinates."""
        key = (R_wc[2].tobytes(), float(C[2]))
        if self._ground is not None and self._ground.key == key:
            return self._ground
        w = self.world
        # sky: brightness by world elevation, whole image
        rz = cv2.transform(self.rays, R_wc[2:3]).reshape(self.mask.shape)
        sky = np.maximum(rz, np.float32(0)) * np.float32(w.sky_zenith - w.sky_horizon) + np.float32(
            w.sky_horizon
        )
        sky = sky.astype(np.uint8)
        x0, y0, x1, y1 = self._ground_bbox(R_wc)
        rays_box = self.rays[y0:y1, x0:x1]
        rz = cv2.transform(rays_box, R_wc)[..., 2]
        below = rz < -1e-4
        if not below.any():
            self._ground = _GroundGeometry(key, sky, None, None, None, None, None, ())
            return self._ground
        # distance along the ray to the plane z = 0, capped so coordinates stay bounded
        tex = w.ground.texture
        ppm = w.ground.texture_scale[0]
        top = len(tex.levels) - 1
        t_max = np.float32(2.0 ** (top + 1) / (self.pixel_angle * ppm))
        t = np.minimum(np.float32(-C[2]) / np.minimum(rz, np.float32(-1e-6)), t_max)
        # level of detail: footprint of one pixel in texels, one level per octave. On the
        # ground a pixel's footprint is stretched along the range by 1 / sin(depression):
        # taking the geometric mean of the two sides keeps the far ground from aliasing
        # (it shimmered from frame to frame) without blurring it across
        stretch = np.sqrt(np.float32(1.0) / np.maximum(-rz, np.float32(1.0 / 64)))
        foot = t * np.float32(self.pixel_angle * ppm) * stretch
        level = np.zeros(t.shape, np.uint8)
        for k in range(1, top + 1):
            level += (foot >= np.float32(2.0**k)).view(np.uint8)
        # the ground pixels ordered by level, each level padded to whole map rows
        W = self.mask.shape[1]
        by, bx = np.nonzero(below)
        lv = level[by, bx]
        order = np.argsort(lv, kind="stable")
        by, bx, lv = by[order], bx[order], lv[order]
        first = np.concatenate([[0], np.cumsum(np.bincount(lv, minlength=top + 1))])
        levels, rays, ts = [], [], []
        start = 0
        for k in range(top + 1):
            s = slice(int(first[k]), int(first[k + 1]))
            n = s.stop - s.start
            if n == 0:
                continue
            n_pad = -(-n // _MAP_COLS) * _MAP_COLS
            r = np.zeros((n_pad, 1, 3), np.float32)
            r[:n, 0] = rays_box[by[s], bx[s]]
            tk = np.zeros(n_pad, np.float32)
            tk[:n] = t[by[s], bx[s]] * np.float32(ppm * 0.5**k)
            idx = (by[s] + y0) * W + (bx[s] + x0)
            levels.append((k, start, n, n_pad, idx))
            rays.append(r)
            ts.append(tk)
            start += n_pad
        self._ground = _GroundGeometry(
            key,
            sky,
            (x0, y0, x1, y1),
            below.view(np.uint8),
            t,
            np.concatenate(rays),
            np.concatenate(ts),
            tuple(levels),
        )
        return self._ground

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

    def _boxes(self, surfaces: list[Surface], R_cw: np.ndarray, C: np.ndarray) -> list:
        """Per surface, the pixel rectangle (x0, y0, x1, y1) holding its image, or None
        when it faces away or is off screen (all surfaces projected in one batch)."""
        if not surfaces:
            return []
        H, W = self.mask.shape
        pts = np.concatenate([s.outline_m for s in surfaces])
        cam = (pts - C) @ R_cw.T
        n = len(surfaces)
        # an outline point at the camera itself has no image (and the camera model refuses
        # a zero ray): project a stand-in and take that surface's box as the whole image
        tiny = np.linalg.norm(cam, axis=1) < 1e-9
        uv = self.camera.project(np.where(tiny[:, None], [1.0, 0.0, 0.0], cam)).reshape(n, -1, 2)
        whole = ~np.isfinite(uv).all(axis=(1, 2)) | tiny.reshape(n, -1).any(axis=1)
        behind = np.zeros(n, bool)
        if isinstance(self.camera, PinholeCamera):  # partly behind: clip, do not take all
            for i in np.flatnonzero(whole):
                front = _in_front_of_pinhole(cam.reshape(n, -1, 3)[i])
                if len(front):
                    uv[i] = self.camera.project(front)[np.arange(uv.shape[1]) % len(front)]
                    whole[i] = not np.isfinite(uv[i]).all()
                else:
                    behind[i] = True
        uv[whole] = 0.0
        lo = np.floor(uv.min(axis=1)).astype(int) - 2
        hi = np.ceil(uv.max(axis=1)).astype(int) + 3
        boxes = []
        for s, (x0, y0), (x1, y1), w, b in zip(
            surfaces, lo.tolist(), hi.tolist(), whole.tolist(), behind.tolist(), strict=True
        ):
            if b or (s.origin_m - C) @ s.normal >= 0:  # behind the camera, or seen from behind
                boxes.append(None)
            elif w:
                boxes.append((0, 0, W, H))
            else:
                x0, y0, x1, y1 = max(0, x0), max(0, y0), min(W, x1), min(H, y1)
                boxes.append((x0, y0, x1, y1) if x1 > x0 and y1 > y0 else None)
        return boxes

    def _draw_surface(
        self,
        s: Surface,
        box: tuple[int, int, int, int],
        R_cw: np.ndarray,
        C: np.ndarray,
        depth: np.ndarray,
        img: np.ndarray,
    ) -> None:
        n = s.normal
        d = s.origin_m - C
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
        foot = _lower_quartile(t[hit][::7]) * self.pixel_angle * max(su, sv)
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
    ) -> tuple[int, int, int] | None:
        """Draw the sun if it is in view; the columns it blooms and its row, if any."""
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
            return max(0, ui - hw), min(W, ui + hw + 1), vi
        return None


def _in_front_of_pinhole(outline: np.ndarray, near_m: float = 1e-3) -> np.ndarray:
    """The points of a closed outline (n, 3) (pinhole frame: x forward) in front of the
    near plane x = near_m, with the outline's crossings of that plane: for a flat polygon
    seen partly from behind, their images bound what is visible."""
    nxt = np.roll(outline, -1, axis=0)
    front = outline[:, 0] > near_m
    cross = front != (nxt[:, 0] > near_m)
    a, b = outline[cross], nxt[cross]
    at = a + ((near_m - a[:, 0]) / (b[:, 0] - a[:, 0]))[:, None] * (b - a)
    return np.concatenate([outline[front], at])


def _lower_quartile(x: np.ndarray) -> float:
    """np.percentile(x, 25) (linear interpolation) by one partition: the renderer asks
    for it once per surface per frame, and percentile's own overhead was most of that."""
    q = 0.25 * (x.size - 1)
    i = int(q)
    j = min(i + 1, x.size - 1)
    part = np.partition(x, (i, j))
    a, b = float(part[i]), float(part[j])
    return a + (b - a) * (q - i)
