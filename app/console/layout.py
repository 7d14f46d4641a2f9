"""Where the console's images sit on the page's board: the panorama on top, the tracker's
view below it, the map to the view's right; scene units per image pixel, and the camera
distance that shows them whole (app/web/board.py has the board's mechanics)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from app.console.map_view import MAP_PX
from app.web.board import CAMERA_FOV_RAD, ImagePlane

UNITS_PER_PX = 0.01  # scene units per image pixel


@dataclass(frozen=True)
class Layout:
    panorama: ImagePlane
    view: ImagePlane
    map: ImagePlane
    total_height: float

    @classmethod
    def make(cls, pano_w: int, pano_h: int, view_w: int, view_h: int) -> Layout:
        u = UNITS_PER_PX
        gap = 0.2
        total_h = pano_h * u + gap + view_h * u * 1.5
        top = -total_h / 2
        pano = ImagePlane("panorama", pano_w, pano_h, (0.0, top + pano_h * u / 2), u)
        view_y = top + pano_h * u + gap + view_h * u * 0.75
        view = ImagePlane("view", view_w, view_h, (0.0, view_y), u * 1.5)
        # the map to the view's right, as tall as the view at most, inside the panorama's width
        mu = min(view_h * u * 1.5, pano_w * u / 2 - view_w * u * 0.75 - 2 * gap) / MAP_PX
        mx = view_w * u * 0.75 + gap + MAP_PX * mu / 2
        return cls(pano, view, ImagePlane("map", MAP_PX, MAP_PX, (mx, view_y), mu), total_h)

    def fit_distance(self, aspect: float) -> float:
        """Camera distance that shows both images whole in a canvas of this aspect."""
        t = math.tan(CAMERA_FOV_RAD / 2)
        half_w = self.panorama.width_px * self.panorama.units_per_px / 2 * 1.02
        return max(half_w / (t * max(aspect, 0.1)), self.total_height / 2 * 1.02 / t)
