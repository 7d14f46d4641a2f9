"""python -m drivers.sim.record SCENARIO OUTDIR [--duration S]

Drives a scenario's script (a skid-steer on the ground, or a quadrotor in flight, banking
as it accelerates) and writes a sequence in the shared format with exact
ground truth: the designated box's centre and corners are back-projected onto the
target's own plane at the init frame, then followed geometrically every frame.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from drivers.sim.quadrotor import airborne
from drivers.sim.scenario import load_scenario
from drivers.sim.simulation import Simulation
from drivers.sim.world import Surface, WorldError
from tracking.errors import ConfigError
from tracking.evaluation.sequence import InitSpec, SequenceWriter
from tracking.frames import Pose
from tracking.views import VirtualView


def init_for_target(
    sim: Simulation, target: Surface, margin_px: float = 0.0
) -> tuple[InitSpec, np.ndarray]:
    """A view centred on the target, the box around it (+ margin), and the 5 box points.

    The box points are back-projected onto the target's own plane (world frame)."""
    pose = sim.pose()
    corners = target.corners()[[3, 2, 1, 0]]  # TL, TR, BR, BL as seen from the front
    az, el, _ = sim.direction_of(corners.mean(axis=0))
    view = VirtualView(round(float(az), 4), round(float(el), 4))
    px = view.ray_to_pixel(pose.to_body(corners))
    x0, y0 = np.floor(px.min(axis=0) - margin_px)
    x1, y1 = np.ceil(px.max(axis=0) + margin_px)
    box = (float(x0), float(y0), float(x1 - x0), float(y1 - y0))
    if not (x0 >= 0 and y0 >= 0 and x1 <= view.width - 1 and y1 <= view.height - 1):
        raise ConfigError(f"target {target.name} does not fit one view at the start")
    pts_px = np.array(
        [[x0 + (x1 - x0) / 2, y0 + (y1 - y0) / 2], [x0, y0], [x1, y0], [x1, y1], [x0, y1]]
    )
    rays_w = view.pixel_to_ray(pts_px) @ pose.rotation.T
    n = target.normal
    t = ((target.origin_m - pose.position_m) @ n) / (rays_w @ n)
    points = pose.position_m + t[:, None] * rays_w
    return InitSpec(0, view, box), points


def record(
    scenario_name: str, outdir: str | Path, duration_s: float | None = None, progress: bool = True
) -> Path:
    scenario = load_scenario(scenario_name)
    if not scenario.target:
        raise ConfigError(f"scenario {scenario.name} names no target")
    if scenario.camera_mount != Pose():
        # the format's vehicle frame has its origin at the camera's viewpoint
        raise ConfigError(f"scenario {scenario.name}: sequences need an identity camera mount")
    sim = Simulation(scenario)
    if scenario.body == "quadrotor":
        sim.apply(lambda s: airborne(s, scenario.flight_altitude_m))
    target = sim.world.surface(scenario.target)
    init, points = init_for_target(sim, target, scenario.init_box_margin_px)
    if not sim.visible(points[0]):
        raise ConfigError(f"scenario {scenario.name}: {target.name} is hidden at the start")
    writer = SequenceWriter(outdir, scenario.camera, init)
    n = int(round((duration_s or scenario.duration_s) * scenario.rate_hz)) + 1
    try:
        for i in range(n):
            if i > 0:
                cmd = scenario.scripted_command(sim.t_s)
                if cmd is not None:
                    sim.set_command(cmd)
                sim.step()
            now = points + sim.world.offset_of(target, sim.t_s)  # a moving target carries them
            az, el, rng = sim.direction_of(now)
            deg = np.degrees(np.stack([az, el], axis=-1))
            writer.add(
                sim.render(),
                sim.t_s,
                sim.visible(now[0]),
                deg[0],
                float(rng[0]),
                deg[1:],
                sim.pose(),
            )
            if progress:
                print(f"\rrecording {scenario.name}: {i + 1}/{n}", end="", file=sys.stderr)
    finally:
        writer.close()
        if progress:
            print(file=sys.stderr)
    return Path(outdir)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m drivers.sim.record", description=__doc__)
    ap.add_argument("scenario", help="scenario name (static/scenarios) or path")
    ap.add_argument("outdir")
    ap.add_argument("--duration", type=float, default=None, help="seconds (default: scenario's)")
    a = ap.parse_args(argv)
    try:
        record(a.scenario, a.outdir, a.duration)
    except (ConfigError, WorldError) as exc:
        print(f"record: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
