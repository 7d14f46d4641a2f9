"""Random worlds for the navigation evaluations and tests: obstacle fields for map mode,
open ground with random clicks for the waypoints. Seeded: the same seed, the same world."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from drivers.sim.scenario import Scenario, load_scenario
from drivers.sim.world import world_from_dict

FIELD_M = 16.0  # the obstacle field's side; the 20 m map holds it with a margin


def obstacle_world(seed: int, boxes: int = 14) -> tuple[Scenario, np.ndarray, np.ndarray]:
    """(scenario, start xy, goal xy): random boxes on a 16 m field, start and goal at
    opposite sides, both at least 1 m clear of every box."""
    rng = np.random.default_rng(seed)
    half = FIELD_M / 2
    start = np.array([-half + 1.0, rng.uniform(-half + 1.5, half - 1.5)])
    goal = np.array([half - 1.0, rng.uniform(-half + 1.5, half - 1.5)])
    items = []
    while len(items) < boxes:
        c = rng.uniform(-half + 1.0, half - 1.0, 2)
        size = [rng.uniform(0.4, 3.0), rng.uniform(0.4, 3.0), 1.0]
        r = math.hypot(*size[:2]) / 2 + 1.0
        if np.hypot(*(c - start)) < r or np.hypot(*(c - goal)) < r:
            continue
        items.append(
            {
                "name": f"box{len(items)}",
                "center": c.tolist(),
                "size": size,
                "yaw_deg": float(rng.uniform(0, 90)),
                "texture": "brick.png",
                "px_per_m": 64,
            }
        )
    world = world_from_dict({"name": f"obstacles-{seed}", "boxes": items}, f"obstacles-{seed}")
    base = load_scenario("street")
    yaw = math.atan2(*(goal - start)[::-1])
    sc = replace(base, name=world.name, world=world, start_xy_m=tuple(start), start_yaw_rad=yaw)
    return sc, start, goal
