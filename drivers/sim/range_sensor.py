"""A planar range scanner in the loopback world: beams cast against its surfaces.

Horizontal beams from a point height_m above the vehicle frame's origin's ground,
turned by the vehicle's yaw only (a gimballed scanner; the rough-terrain pitch is left
to the camera). Each return gets Gaussian noise; a beam that hits nothing within
max_range_m returns inf, and `dropout` of the beams return nothing at all (a real
scanner's dark or glancing surfaces).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.base import RangeScan
from drivers.sim.world import World, plane_hits
from tracking.frames import Pose


@dataclass(frozen=True)
class ScannerParams:
    beams: int = 180
    max_range_m: float = 8.0
    noise_m: float = 0.02
    height_m: float = 0.3  # above the ground under the vehicle
    dropout: float = 0.02


class PlanarScanner:
    def __init__(self, params: ScannerParams = ScannerParams(), seed: int = 0) -> None:
        self.params = params
        n = params.beams
        self.angles_rad = -math.pi + (np.arange(n) + 0.5) * (2 * math.pi / n)
        self.rng = np.random.default_rng(seed)

    def scan(self, world: World, pose: Pose, ground_z_m: float, t_s: float) -> RangeScan:
        """One sweep from the vehicle at `pose` (world), on the vehicle's clock t_s."""
        p = self.params
        origin = np.array([pose.x_m, pose.y_m, ground_z_m + p.height_m])
        a = self.angles_rad + pose.yaw_rad
        rays = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=-1)
        best = np.full(len(a), np.inf)
        for s in world.surfaces_at(t_s):
            if abs(s.normal[2]) > 0.5:  # a roof or a box top: never in a horizontal beam
                continue
            t, hit = plane_hits(s, origin, rays)
            best = np.where(hit & (t < best), t, best)
        r = best + self.rng.normal(0.0, p.noise_m, len(a))
        r[(best > p.max_range_m) | (self.rng.random(len(a)) < p.dropout)] = np.inf
        return RangeScan(t_s, self.angles_rad.copy(), np.maximum(r, 0.01), p.max_range_m)
