"""Waypoints and map mode: back-projection, the planners, the scanner, scan matching, and
a loopback drive in each mode through the session."""

import math
from dataclasses import replace

import numpy as np
import pytest

from app.modes.base import Cycle
from app.modes.map_nav import MapMode
from app.nav.grid import (
    BLOCKED,
    L_FREE,
    L_MAX,
    L_OCC,
    GridSpec,
    OccupancyGrid,
    cost_map,
    scan_in_world,
)
from app.nav.planner import DStarLite, astar
from app.session.intents import AddWaypoint, MapClick, PaintArea, SetMode
from app.session.localiser import Localiser, LocaliserParams
from app.session.session import Session
from drivers import open_vehicle
from drivers.sim.vehicle import SimVehicle
from tests.bench.nav_worlds import obstacle_world
from tracking.errors import GroundPointError
from tracking.frames import Pose
from tracking.ground.point import ground_direction, ground_point


def test_back_projection_is_exact_on_flat_ground_for_any_attitude():
    rng = np.random.default_rng(3)
    for _ in range(200):
        pose = Pose(
            *rng.uniform(-5, 5, 2),
            rng.uniform(0.3, 2.0),
            *rng.uniform(-0.3, 0.3, 2),
            rng.uniform(-math.pi, math.pi),
        )
        xy = np.array([pose.x_m, pose.y_m]) + rng.uniform(-10, 10, 2)
        gz = float(rng.uniform(-0.2, 0.2))
        az, el = ground_direction(pose, xy, gz)
        gp = ground_point(pose, az, el, gz, max_range_m=50)
        assert np.allclose(gp.xy_m, xy, atol=1e-9)
        assert gp.cov_m2.shape == (2, 2) and np.all(np.linalg.eigvalsh(gp.cov_m2) > 0)


def test_a_pitched_vehicle_does_not_throw_a_click_far_away():
    level = Pose(0, 0, 0.6)
    nose_down = Pose(0, 0, 0.6, 0.0, math.radians(5), 0.0)
    az, el = ground_direction(level, np.array([8.0, 0.0]), 0.0)
    # the same image direction seen from a pitched vehicle points elsewhere: through its
    # attitude the click lands where that ray really meets the ground, not at 8 m
    gp = ground_point(nose_down, az, el, 0.0)
    az2, el2 = ground_direction(nose_down, gp.xy_m, 0.0)
    assert abs(az2 - az) < 1e-9 and abs(el2 - el) < 1e-9
    assert gp.range_m < 8.0


def test_clicks_above_the_horizon_or_too_far_are_refused():
    pose = Pose(0, 0, 0.6)
    with pytest.raises(GroundPointError, match="above the horizon"):
        ground_point(pose, 0.0, math.radians(2.0), 0.0)
    with pytest.raises(GroundPointError, match="beyond"):
        ground_point(pose, 0.0, -math.atan(0.6 / 30.0), 0.0, max_range_m=15.0)
    with pytest.raises(GroundPointError, match="finite"):
        ground_point(pose, math.nan, -0.3, 0.0)


def test_planners_find_the_known_shortest_paths():
    free = np.ones((5, 5))
    p = astar(free, (0, 0), (4, 4))
    assert p.cells == tuple((i, i) for i in range(5))
    assert p.cost == pytest.approx(4 * 1.414)
    wall = np.ones((7, 7))
    wall[3, :] = BLOCKED
    wall[3, 6] = 1.0  # one gap, at the far end
    p = astar(wall, (0, 0), (6, 0))
    assert (3, 6) in p.cells and all(wall[c] != BLOCKED for c in p.cells)
    d = DStarLite(wall, (0, 0), (6, 0)).plan()
    assert d.cost == pytest.approx(p.cost)
    wall[3, 6] = BLOCKED
    assert not astar(wall, (0, 0), (6, 0)).found


def test_dstar_lite_repairs_to_what_astar_finds_from_scratch():
    rng = np.random.default_rng(1)
    for _ in range(15):
        n = 30
        cost = np.ones((n, n)) + rng.random((n, n)) * (rng.random((n, n)) < 0.2)
        cost[rng.random((n, n)) < 0.25] = BLOCKED
        s, t = (0, 0), (n - 1, n - 1)
        cost[s] = cost[t] = 1.0
        d = DStarLite(cost, s, t)
        plan = d.plan()
        for _ in range(4):
            cost = d.cost.copy()
            cost[rng.random((n, n)) < 0.03] = BLOCKED
            cost[rng.random((n, n)) < 0.03] = 1.0
            here = plan.cells[1] if plan.found and len(plan.cells) > 2 else s
            cost[here] = cost[t] = 1.0
            d.update_costs(cost)
            d.move_to(here)
            plan = d.plan()
            ref = astar(cost, here, t)
            assert plan.found == ref.found
            if ref.found:
                assert plan.cost == pytest.approx(ref.cost)


def test_keep_out_is_never_entered_and_risk_is_avoided_when_it_can_be():
    grid = OccupancyGrid(GridSpec((0.0, 0.0), 0.1, (40, 40)))
    start, goal = (20, 2), (20, 37)
    grid.paint("keep-out", (1.5, 0.0), (2.5, 3.4))  # a wall across, open at the top
    cost = cost_map(grid.occupied, 0.1, risk=grid.risk, keep_out=grid.keep_out)
    plan = astar(cost, start, goal)
    assert plan.found and not any(grid.keep_out[c] for c in plan.cells)
    grid.paint("risk", (0.0, 3.5), (4.0, 4.0), cost=50.0)  # the gap is risky, not closed
    risky = cost_map(grid.occupied, 0.1, risk=grid.risk, keep_out=grid.keep_out)
    p2 = astar(risky, start, goal)
    assert p2.found and not any(grid.keep_out[c] for c in p2.cells)
    assert p2.cost > plan.cost


def test_a_scan_counts_once_per_cell_and_occupied_wins():
    # 0.1 m cells, beams sampled every 0.05 m: each crossed cell is sampled twice
    grid = OccupancyGrid(GridSpec((0.0, 0.0), 0.1, (10, 10)))
    # one beam ends at (0.75, 0.55); the next passes through that cell and leaves the grid;
    # a third, up column 0 with no return, frees what it crosses and occupies nothing
    ends = np.array([[0.75, 0.55], [2.05, 0.55], [0.05, 0.88]])
    scan = scan_in_world(
        0.05,
        0.55,
        0.0,
        np.arctan2(*(ends - [0.05, 0.55]).T[::-1]),
        np.hypot(*(ends - [0.05, 0.55]).T),
        1.5,
    )
    scan = replace(scan, hit=np.array([True, True, False]))
    for k in (1, 2):
        grid.integrate(scan)
        row = grid.logodds[5]
        assert row[7] == pytest.approx(min(k * L_OCC, L_MAX))  # occupied, though crossed
        assert np.allclose(row[:7], k * L_FREE) and np.allclose(row[8:], k * L_FREE)
        assert np.allclose(grid.logodds[6:9, 0], k * L_FREE)  # the beam with no return
        assert grid.logodds[9, 0] == 0.0 and grid.scans == k
        assert np.count_nonzero(grid.logodds) == 10 + 3  # nothing else touched


def test_the_map_benchmark_drives_a_world_to_its_figures():
    # `make map`'s own trial, cut short: it broke unseen once (a parameter that moved)
    from tests.bench.nav_eval import map_trial

    r = map_trial(0, True, max_s=2.0)
    assert not r["reached"] and r["collisions"] == 0 and len(r["plan_all"]) >= 1
    assert math.isfinite(r["drift"]) and math.isfinite(r["map_err"]) and r["map_err"] < 0.5


def test_the_scanner_sees_a_wall_where_it_is():
    sc, start, goal = obstacle_world(4)
    v = SimVehicle(sc)
    scan = v.telemetry().scan
    assert scan is not None and len(scan.ranges_m) == 180
    pose = v.sim.pose()
    s = scan_in_world(
        pose.x_m, pose.y_m, pose.yaw_rad, scan.angles_rad, scan.ranges_m, scan.max_range_m
    )
    d = np.array([sc.world.clearance(p, 0.0) for p in s.ends_m[s.hit]])
    assert len(d) > 10 and np.median(d) < 0.05  # every return lies on a wall


def test_map_mode_replans_around_what_it_finds_and_scan_matching_holds_the_pose():
    sc, start, goal = obstacle_world(1)
    v = SimVehicle(sc, seed=1, slip=0.05)
    loc = Localiser(LocaliserParams(size_m=20.0, resolution_m=0.1, centre_m=(0.0, 0.0)))
    mode = MapMode(False, loc)
    tel = v.telemetry()
    loc.observe(tel)
    mode.set_goal(goal)
    first_path = None
    for _ in range(1500):
        tel = v.telemetry()
        loc.observe(tel)
        out = mode.command(in_map(loc, tel, 0.8))
        if first_path is None and len(mode.path_xy_m):
            first_path = mode.path_xy_m.copy()
        v.send(out.command)
        if out.done:
            break
        v.sim.step()
    end = v.sim.pose()
    tel = v.telemetry()
    assert out.status == "arrived"
    assert v.sim.collisions == 0
    assert math.hypot(end.x_m - goal[0], end.y_m - goal[1]) < 0.5
    drift = math.hypot(tel.pose.x_m - end.x_m, tel.pose.y_m - end.y_m)
    mp = loc.map_pose(tel.pose)
    assert drift > 0.3  # the wheels slipped
    assert math.hypot(mp.x_m - end.x_m, mp.y_m - end.y_m) < drift / 3
    # the first plan went through places later seen blocked: it was replanned around them
    rows, cols = mode.grid.spec.cells_of(first_path[1:-1])
    assert np.any(mode.cost()[rows, cols] == BLOCKED)
    assert len(mode.plan_s) > 10


def in_map(loc: Localiser, tel, speed_m_s: float, frame=None) -> Cycle:
    """A mode's cycle: the telemetry with its pose in the localiser's map frame."""
    return Cycle(frame, replace(tel, pose=loc.map_pose(tel.pose)), speed_m_s)


def _run_until(session, pred, steps):
    for _ in range(steps):
        snap = session.step()
        if pred(snap):
            return snap
    return snap


def test_a_waypoint_drive_through_the_session_ends_where_the_click_points():
    vehicle = open_vehicle("sim://skid-steer")
    session = Session(vehicle, vehicle.camera, speed_limit_m_s=0.6)
    try:
        snap = session.step()
        session.inbox.put(SetMode("waypoints"))
        snap = session.step()
        pose = vehicle.sim.pose()
        target = np.array([3.0, 1.0])
        az, el = ground_direction(pose, target, 0.0)
        session.inbox.put(AddWaypoint(az, el, snap.frame.stamp_s))
        session.inbox.put(AddWaypoint(0.0, math.radians(3.0), snap.frame.stamp_s))  # sky
        snap = _run_until(session, lambda s: s.mode_status == "arrived", 400)
        assert snap.mode_status == "arrived"
        notices = " ".join(session.notices_since(0)[1])
        assert "waypoint 1 at" in notices and "above the horizon" in notices
        end = vehicle.sim.pose()
        assert math.hypot(end.x_m - target[0], end.y_m - target[1]) < 0.25
        for _ in range(3):  # and it stays stopped
            assert session.step().command.is_zero
    finally:
        session.close()


def test_a_map_drive_through_the_session_goes_around_an_obstacle():
    from dataclasses import replace

    from drivers.sim.scenario import load_scenario
    from drivers.sim.world import world_from_dict

    world = world_from_dict(
        {
            "boxes": [
                {
                    "name": "wall",
                    "center": [3.0, 0.0],
                    "size": [0.4, 3.0, 1.0],
                    "texture": "brick.png",
                }
            ]
        }
    )
    sc = replace(load_scenario("street"), world=world, start_xy_m=(0.0, 0.0))
    vehicle = SimVehicle(sc)
    session = Session(vehicle, vehicle.camera, speed_limit_m_s=0.8)
    try:
        session.step()
        session.inbox.put(SetMode("map"))
        session.inbox.put(MapClick(3.0, 0.0))  # inside the wall: refused
        session.inbox.put(MapClick(6.0, 0.0))
        session.inbox.put(PaintArea("keep-out", 1.0, 1.6, 5.0, 3.0))  # not round the left
        snap = _run_until(session, lambda s: s.mode_status.startswith(("arrived", "stopped")), 500)
        assert snap.mode_status == "arrived", snap.mode_status
        notices = " ".join(session.notices_since(0)[1])
        assert "goal refused" in notices and "keep-out area painted" in notices
        end = vehicle.sim.pose()
        assert math.hypot(end.x_m - 6.0, end.y_m) < 0.3
        assert vehicle.sim.collisions == 0
        assert end.y_m < 0.5  # it went round the right, not through the keep-out
    finally:
        session.close()


def test_the_quadrotor_flies_to_a_waypoint_at_its_altitude():
    from app.modes.waypoints import WaypointMode

    with open_vehicle("sim://quadrotor") as v:
        v.arm()
        v.takeoff(2.0)
        while v.sim.state.phase != "flying":
            v.sim.step()
        mode = WaypointMode(v.camera.model, air=True)
        mode.add_world([4.0, 3.0])
        heights = []
        for _ in range(600):
            t = v.telemetry()
            out = mode.command(Cycle(None, t, 1.0))
            v.send(out.command)
            if out.done:
                break
            v.sim.step()
            heights.append(v.sim.pose().z_m)
        assert out.done and out.status == "arrived"
        p = v.sim.pose()
        assert math.hypot(p.x_m - 4.0, p.y_m - 3.0) < 0.15
        assert max(abs(h - 2.0) for h in heights) < 0.1


def test_map_mode_refuses_without_a_scanner_and_stops_when_scans_stop():
    loc = Localiser()
    mode = MapMode(False, loc)
    v = SimVehicle("street")
    tel = v.telemetry()
    loc.observe(replace(tel, scan=None))
    with pytest.raises(ValueError, match="range sensor"):
        mode.set_goal((3.0, 0.0))
    loc.observe(tel)
    mode.set_goal((3.0, 0.0))
    out = mode.command(in_map(loc, tel, 0.5))
    assert not out.command.is_zero
    later = replace(tel, stamp_s=tel.stamp_s + 1.5, scan=None)
    out = mode.command(in_map(loc, later, 0.5))
    assert out.command.is_zero and "no fresh range scan" in out.status


def test_the_refinement_finds_the_clicked_ground_again_and_undoes_the_slip():
    """Wheels that slip 8 % put the unrefined stop off the click; finding the clicked
    ground again on the way (tracking/ground_patch.py) takes part of that out (a third
    here: the last matches, within 3 m, are only as sharp as the far click's patch)."""
    from app.modes.waypoints import WaypointMode, WaypointParams
    from drivers.sim.scenario import load_scenario

    sc = load_scenario("street")
    stops = {}
    for refine in (False, True):
        v = SimVehicle(sc, seed=3, slip=0.08)
        frame = v.camera.read()
        pose = v.sim.pose()
        target = pose.position_m[:2] + 6.0 * np.array(
            [math.cos(pose.yaw_rad - 0.15), math.sin(pose.yaw_rad - 0.15)]
        )
        mode = WaypointMode(sc.camera, air=False, params=WaypointParams(refine=refine))
        tel = v.telemetry()
        az, el = ground_direction(tel.pose, target, 0.0)
        wp = mode.add(az, el, tel.pose, frame)
        assert wp.tracking == refine
        for _ in range(int(40 * sc.rate_hz)):
            tel = v.telemetry()
            mode.observe(Cycle(frame, tel, 0.6))
            out = mode.command(Cycle(frame, tel, 0.6))
            v.send(out.command)
            if out.done:
                break
            frame = v.camera.read()
        assert out.done
        end = v.sim.pose()
        stops[refine] = math.hypot(end.x_m - target[0], end.y_m - target[1])
        v.close()
    assert stops[False] > 0.15, stops  # the slip shows without the refinement
    assert stops[True] < 0.8 * stops[False], stops
