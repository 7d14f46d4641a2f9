"""The tracker's sweep: one small window per 20 deg sector of azimuth at the lost
target's elevation, searched by normalised correlation, nearest the start first: the
four beside the start's while recovering (the vehicle on its way; the recovery's own
search covers the start's), all around in the wide search (the vehicle stopped), a
share of them a frame besides the one the sweep started in.

The sectors' lookup tables are built once, the first time each is searched, sampled at
the template's own spacing, so that each sweep is a remap and a matchTemplate per sector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from tracking.cameras import Camera
from tracking.template.warp import lowpass
from tracking.views import VirtualView, lookup_maps

SWEEP_FRAMES = 3  # frames a whole sweep takes (the start's sector is searched in each)


@dataclass(eq=False)
class Sector:
    """One window of the sweep: its view, lookup maps into the camera image (w x h
    samples at `scale` view pixels each, centred on the view), made the first time the
    sector is searched (a sweep's tables cost 13-18 ms: spread over its frames)."""

    view: VirtualView
    camera: Camera
    scale: float
    size: tuple[int, int]
    _maps: tuple[np.ndarray, np.ndarray] | None = None

    def maps(self) -> tuple[np.ndarray, np.ndarray]:
        """(map_x, map_y) into the camera image, float32 (cv2.remap's)."""
        if self._maps is None:
            w, h = self.size
            jj, ii = np.mgrid[0:h, 0:w].astype(np.float64)
            v, s = self.view, self.scale
            px = np.stack(
                [
                    (ii - (w - 1) / 2) * s + (v.width - 1) / 2,
                    (jj - (h - 1) / 2) * s + (v.height - 1) / 2,
                ],
                axis=-1,
            )
            self._maps = lookup_maps(self.camera, v.pixel_to_ray(px))
        return self._maps

    def centre_ray(self, loc: tuple[int, int], n: tuple[int, int]) -> np.ndarray:
        """The ray at the template's centre for a correlation peak at loc (top-left)."""
        nx, ny = n
        s, view = self.scale, self.view
        cx = (loc[0] + (nx - 1) / 2 - (self.size[0] - 1) / 2) * s + (view.width - 1) / 2
        cy = (loc[1] + (ny - 1) / 2 - (self.size[1] - 1) / 2) * s + (view.height - 1) / 2
        return view.pixel_to_ray(np.array([cx, cy]))


class WideSearch:
    """The sweep started at `since_s` from a target last seen at (az0, el0), rad (the
    tracker's wide search restarts the clock of one begun while recovering)."""

    def __init__(
        self,
        camera: Camera,
        view: VirtualView,
        az0: float,
        el0: float,
        scale: float,
        n: tuple[int, int],
        search_samples: int,
        sector_deg: float,
        since_s: float,
    ) -> None:
        self.since_s = since_s
        self.scale = scale
        self.next_sector = 0  # the next of the other sectors to search
        # the sector whose peak was aligned last and did not fit: searched every frame
        # until one does (a target coming out from behind what hid it fits a few frames
        # later, not a whole sweep later)
        self.hot: Sector | None = None
        half_sector = math.radians(sector_deg) / 2
        nx, ny = n
        w = int(math.ceil(2 * view.f * math.tan(half_sector) / scale)) + nx + 2
        h = ny + 2 * search_samples + 2
        self.sectors: list[Sector] = []
        count = int(round(360 / sector_deg))
        # nearest the start first, either way: a sweep's first frame covers the sectors
        # that a turn while the target was hidden most likely carried it into
        order = sorted(range(count), key=lambda i: (min(i, count - i), i > count - i))
        for i in order:
            v = VirtualView(
                float(az0 + i * math.radians(sector_deg)),
                float(np.clip(el0, -1.4, 1.4)),
                view.width,
                view.height,
                view.f,
            )
            self.sectors.append(Sector(v, camera, scale, (w, h)))

    def peaks(
        self,
        image: np.ndarray,
        template_u8: np.ndarray,
        nearest: int | None = None,
        frames: int = SWEEP_FRAMES,
        with_start: bool = True,
    ) -> list[tuple]:
        """(rho, sector, loc) of the correlation peaks in a (debloomed) camera image of the
        sector holding the search's start (unless not `with_start`: a search about the
        start covers it) and of the next 1/frames of the others (all of them, or the
        `nearest` - 1 nearest the start): a whole sweep takes `frames` frames, so that a
        frame's time stays bounded; the start's sector first."""
        rest = self.sectors[1:nearest]
        m = math.ceil(len(rest) / frames)
        take = [rest[(self.next_sector + j) % len(rest)] for j in range(m)] if rest else []
        self.next_sector = (self.next_sector + m) % max(len(rest), 1)
        searched = (self.sectors[:1] if with_start else []) + take
        if self.hot is not None and all(self.hot is not sec for sec in searched):
            searched.append(self.hot)
        search_img = lowpass(image, self.scale)  # the sectors sample at the template's spacing
        out = []
        for sector in searched:
            map_x, map_y = sector.maps()
            win = cv2.remap(
                search_img,
                map_x,
                map_y,
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_CONSTANT,
            ).astype(np.float32)
            score = cv2.matchTemplate(win, template_u8, cv2.TM_CCOEFF_NORMED)
            _, rho, _, loc = cv2.minMaxLoc(score)
            out.append((float(rho), sector, loc))
        return out
