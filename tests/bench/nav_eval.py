"""Waypoint and map-mode evaluations (issue 6): tables, not asserts.

    python -m tests.bench.nav_eval waypoints [--trials 50]   (make waypoints)
    python -m tests.bench.nav_eval map [--trials 50]         (make map)

Waypoints: random ground clicks at 2-15 m from random starts in the street world,
quantised to the panorama pixel the operator would click. The truth is where that
pixel's ray meets the true ground from the true camera pose, so what is measured is the
system's error (flat-ground assumption, the vehicle's attitude and terrain under it,
dead-reckoning slip, control), not the pixel's size. Rough terrain puts washboards and
logs around, one under the start. The vehicle's stop is compared with the truth, with
and without the ground-tracker refinement.

Map: random obstacle fields; the goal across the field; the map built from the
simulated scanner with wheel slip; reached, collisions, driven length over the shortest
path on the known map (same footprint), and each step's D* Lite repair against A* from
scratch on the same cost map.
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import replace

import numpy as np

from app.modes.base import Cycle
from app.modes.map_nav import MapMode
from app.modes.waypoints import WaypointMode, WaypointParams
from app.nav.grid import GridSpec, Inflation, cost_map
from app.nav.planner import astar
from app.session.localiser import Localiser, LocaliserParams
from drivers.sim.scenario import load_scenario
from drivers.sim.vehicle import SimVehicle
from drivers.sim.world import TerrainFeature
from tests.bench.nav_worlds import obstacle_world
from tracking.frames import direction_to_ray, ray_to_direction
from tracking.views import Panorama

SLIP = 0.03
SPEED_M_S = 0.6


def _terrain(rng, start) -> tuple[TerrainFeature, ...]:
    feats = [
        TerrainFeature("washboard", start + [-1.5, 1.5], start + [-1.5, -1.5], 0.05, 3.0, 0.35)
    ]
    for _ in range(6):
        c = start + rng.uniform(-12, 12, 2)
        a = rng.uniform(0, math.pi)
        d = np.array([math.cos(a), math.sin(a)]) * rng.uniform(1, 3)
        if rng.random() < 0.5:
            feats.append(TerrainFeature("log", c - d, c + d, rng.uniform(0.06, 0.14)))
        else:
            feats.append(
                TerrainFeature("washboard", c - d, c + d, rng.uniform(0.02, 0.05), 2.0, 0.4)
            )
    return tuple(feats)


def waypoint_trial(seed: int, rough: bool, refine: bool, pano: Panorama):
    rng = np.random.default_rng(seed)
    base = load_scenario("street")
    world = base.world
    for _ in range(1000):  # a start with room around it
        start = rng.uniform([-4, -5], [9, 5])
        if world.clearance(start, 0.0) > 1.5:
            break
    yaw = float(rng.uniform(-math.pi, math.pi))
    if rough:
        world = replace(world, terrain=_terrain(rng, start))
    sc = replace(base, world=world, start_xy_m=tuple(start), start_yaw_rad=yaw)
    v = SimVehicle(sc, seed=seed, slip=SLIP)
    sim = v.sim
    frame = v.camera.read()
    for _ in range(1000):  # a ground point in view, with a clear straight way to it
        rng_m = rng.uniform(2, 15)
        a = rng.uniform(-math.pi, math.pi)
        goal = start + rng_m * np.array([math.cos(a), math.sin(a)])
        pose = sim.pose()
        q = np.array([*goal, 0.0])
        ray = (q - pose.position_m) / np.linalg.norm(q - pose.position_m)
        t, name = world.first_hit(pose.position_m, ray, 0.0)
        way = np.linspace(start, goal, 40)
        if name == "ground" and min(world.clearance(p, 0.0) for p in way) > 0.5:
            break
    az, el = ray_to_direction(pose.to_body(q))
    px = np.round(pano.direction_to_pixel(az, el))
    az, el = pano.pixel_to_direction(px)
    ray_w = pose.rotation @ direction_to_ray(float(az), float(el))
    truth = pose.position_m[:2] + ray_w[:2] * (pose.z_m / -ray_w[2])
    mode = WaypointMode(sc.camera, air=False, params=WaypointParams(refine=refine))
    maps = Localiser(LocaliserParams(centre_m=tuple(start)))
    tel = v.telemetry()
    maps.observe(tel)
    wp = mode.add(float(az), float(el), maps.map_pose(tel.pose), frame)
    click_err = float(np.hypot(*(wp.xy_m - truth)))
    done = False
    for _ in range(int(60 * sc.rate_hz)):
        tel = v.telemetry()
        maps.observe(tel)
        tel = replace(tel, pose=maps.map_pose(tel.pose))
        mode.observe(Cycle(frame if refine else None, tel, SPEED_M_S))
        out = mode.command(Cycle(frame, tel, SPEED_M_S))
        v.send(out.command)
        if out.done:
            done = True
            break
        if refine:
            frame = v.camera.read()
        else:
            sim.step()
    for _ in range(15):  # let it come to rest
        v.send(out.command)
        sim.step()
    end = sim.pose()
    err = float(np.hypot(end.x_m - truth[0], end.y_m - truth[1]))
    return {
        "range": float(np.hypot(*(truth - start))),
        "err": err,
        "click": click_err,
        "done": done,
        "collisions": sim.collisions,
    }


def run_waypoints(trials: int, terrains=("flat", "rough")) -> None:
    model = load_scenario("street").camera
    pano = Panorama(model, 1024)
    print(f"# waypoints: {trials} clicks at 2-15 m per row, slip {SLIP}, speed {SPEED_M_S} m/s")
    print(
        "| terrain | refinement | stop error median / mean / p90 (m) | click estimate mean (m)"
        " | far (>8 m) stop median (m) | reached | collisions | wall s |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for rough in (t == "rough" for t in terrains):
        for refine in (False, True):
            t0 = time.perf_counter()
            rows = [waypoint_trial(s, rough, refine, pano) for s in range(trials)]
            e = np.array([r["err"] for r in rows])
            far = np.array([r["err"] for r in rows if r["range"] > 8])
            print(
                f"| {'rough' if rough else 'flat'} | {'on' if refine else 'off'} | "
                f"{np.median(e):.2f} / {e.mean():.2f} / {np.percentile(e, 90):.2f} | "
                f"{np.mean([r['click'] for r in rows]):.2f} | "
                f"{np.median(far) if len(far) else math.nan:.2f} ({len(far)}) | "
                f"{sum(r['done'] for r in rows)}/{trials} | "
                f"{sum(r['collisions'] for r in rows)} | {time.perf_counter() - t0:.0f} |",
                flush=True,
            )


def known_map_length(sc, spec: GridSpec, start, goal, inflation: Inflation) -> float:
    """The shortest path (m) on the true map, same footprint, no soft margin."""
    occ = np.zeros(spec.shape, bool)
    for a, b in sc.world.wall_segments(0.0):
        n = int(np.hypot(*(b - a)) / (spec.resolution_m / 3)) + 2
        rows, cols = spec.cells_of(np.linspace(a, b, n))
        ok = (rows >= 0) & (rows < spec.shape[0]) & (cols >= 0) & (cols < spec.shape[1])
        occ[rows[ok], cols[ok]] = True
    cost = cost_map(occ, spec.resolution_m, replace(inflation, margin_m=0.0))
    plan = astar(cost, spec.cell_of(start), spec.cell_of(goal))
    return plan.cost * spec.resolution_m if plan.found else math.nan


def map_trial(seed: int, scan_match: bool, max_s: float = 120.0):
    """One obstacle world driven in map mode for at most max_s (simulated): its figures."""
    sc, start, goal = obstacle_world(seed)
    v = SimVehicle(sc, seed=seed, slip=SLIP)
    sim = v.sim
    params = LocaliserParams(
        size_m=20.0, resolution_m=0.1, centre_m=(0.0, 0.0), scan_match=scan_match
    )
    loc = Localiser(params)
    mode = MapMode(air=False, localiser=loc)
    tel = v.telemetry()
    loc.observe(tel)
    mode.set_goal(goal)
    driven, prev, status = 0.0, start.copy(), ""
    dstar_s, astar_s = [], []
    reached = False
    for step in range(int(max_s * sc.rate_hz)):
        tel = v.telemetry()
        loc.observe(tel)
        n_before = len(mode.plan_s)
        out = mode.command(Cycle(None, replace(tel, pose=loc.map_pose(tel.pose)), 0.8))
        status = out.status
        if step % 10 == 5 and len(mode.plan_s) > n_before and mode.planner is not None:
            # the same step's problem from scratch: A* on the same cost map and cells
            dstar_s.append(mode.plan_s[-1])
            spec = mode.grid.spec
            here = loc.map_pose(tel.pose)
            t0 = time.perf_counter()
            astar(mode.cost(), spec.cell_of((here.x_m, here.y_m)), spec.cell_of(goal))
            astar_s.append(time.perf_counter() - t0)
        v.send(out.command)
        if out.done:
            reached = status == "arrived"
            break
        sim.step()
        p = sim.pose()
        xy = np.array([p.x_m, p.y_m])
        driven += float(np.hypot(*(xy - prev)))
        prev = xy
    end = sim.pose()
    tel = v.telemetry()
    drift = math.hypot(tel.pose.x_m - end.x_m, tel.pose.y_m - end.y_m)
    mp = loc.map_pose(tel.pose)
    map_err = math.hypot(mp.x_m - end.x_m, mp.y_m - end.y_m)
    optimal = known_map_length(sc, mode.grid.spec, start, goal, mode.params.inflation)
    goal_err = math.hypot(end.x_m - goal[0], end.y_m - goal[1])
    return {
        "reached": reached and goal_err < 0.3,
        "within_half": reached and goal_err < 0.5,
        "goal_err": goal_err if reached else math.nan,
        "ratio": driven / optimal if reached else math.nan,
        "collisions": sim.collisions,
        "dstar": dstar_s,
        "astar": astar_s,
        "plan_all": list(mode.plan_s[1:]),
        "drift": drift,
        "map_err": map_err,
        "status": status,
    }


def run_map(trials: int) -> None:
    print(f"# map mode: {trials} obstacle worlds per row, 200 x 200 cells of 0.1 m, slip {SLIP}")
    print(
        "| scan matching | within 0.3 m / 0.5 m of the goal | stop error median (m) |"
        " collisions | length / optimal (median, p90) |"
        " odometry drift at end (mean m) | map pose error at end (mean m) |"
        " replan per step p50 / p95 (ms) | A* from scratch p50 (ms) | A* / D* Lite (median of"
        " per-step ratios) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for sm in (True, False):
        t0 = time.perf_counter()
        rows = [map_trial(s, sm) for s in range(trials)]
        ratio = np.array([r["ratio"] for r in rows if np.isfinite(r["ratio"])] or [math.nan])
        d = np.concatenate([r["dstar"] for r in rows])
        a = np.concatenate([r["astar"] for r in rows])
        allp = np.concatenate([r["plan_all"] for r in rows])
        fails = [r["status"] for r in rows if not r["reached"] and r["status"] != "arrived"]
        print(
            f"| {'on' if sm else 'off'} | {sum(r['reached'] for r in rows)}/{trials} / "
            f"{sum(r['within_half'] for r in rows)}/{trials} | "
            f"{np.nanmedian([r['goal_err'] for r in rows]):.2f} | "
            f"{sum(r['collisions'] for r in rows)} | "
            f"{np.median(ratio):.3f}, {np.percentile(ratio, 90):.3f} | "
            f"{np.mean([r['drift'] for r in rows]):.2f} | "
            f"{np.mean([r['map_err'] for r in rows]):.2f} | "
            f"{np.median(allp) * 1e3:.1f} / {np.percentile(allp, 95) * 1e3:.1f} | "
            f"{np.median(a) * 1e3:.1f} | {np.median(a / d):.1f}x |",
            flush=True,
        )
        if fails:
            print(f"  not reached ({time.perf_counter() - t0:.0f} s): {fails}", flush=True)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("which", choices=("waypoints", "map"))
    ap.add_argument("--trials", type=int, default=50)
    ap.add_argument("--terrain", choices=("flat", "rough", "both"), default="both")
    args = ap.parse_args(argv)
    if args.which == "map":
        run_map(args.trials)
    else:
        both = ("flat", "rough")
        run_waypoints(args.trials, both if args.terrain == "both" else (args.terrain,))


if __name__ == "__main__":
    main()
