"""The loopback simulator: rendering, blooming, noise, kinematics, terrain, safety."""

import json
import math

import numpy as np
import pytest

from drivers import VehicleNotAvailableError, VelocityCommand, open_vehicle
from drivers.sim.kinematics import (
    SkidSteerParams,
    SkidSteerState,
    body_pose_on_terrain,
    step_skid_steer,
)
from drivers.sim.record import record
from drivers.sim.render import ImagingEffects, RayCaster
from drivers.sim.scenario import load_scenario
from drivers.sim.simulation import Simulation
from drivers.sim.world import WorldError, load_world, world_from_dict
from tracking.cameras import PinholeCamera, UnifiedCamera
from tracking.errors import ConfigError
from tracking.evaluation.sequence import load_sequence
from tracking.frames import Pose


def test_render_shapes_mask_and_determinism():
    world = load_world("street.json")
    rc = RayCaster(world, UnifiedCamera(), seed=3)
    img = rc.render(Pose(0, 0, 0.6), 0.0, ImagingEffects(noise_std=0))
    assert img.shape == (640, 640) and img.dtype == np.uint8
    assert img[~rc.mask].max() == 0  # outside the mirror: black
    assert img[rc.mask].std() > 20
    again = rc.render(Pose(0, 0, 0.6), 0.0, ImagingEffects(noise_std=0))
    assert np.array_equal(img, again)
    noisy = rc.render(Pose(0, 0, 0.6), 0.0, ImagingEffects(noise_std=3.0))
    d = noisy.astype(float)[rc.mask] - img.astype(float)[rc.mask]
    assert 2.0 < d.std() < 4.0


def test_a_camera_standing_on_a_surface_corner_still_renders():
    """An outline point at the camera itself has no image: the frame is still drawn."""
    world = load_world("street.json")
    corner = world.surfaces[0].corners()[0]
    for camera in (UnifiedCamera(), PinholeCamera(500.0, 500.0, 319.5, 239.5, 640, 480)):
        img = RayCaster(world, camera).render(Pose(*corner), 0.0, ImagingEffects(noise_std=0))
        assert img.shape == (camera.height, camera.width)
        assert img.std() > 5


def test_gain_scales_the_image():
    rc = RayCaster(load_world("street.json"), UnifiedCamera())
    a = rc.render(Pose(0, 0, 0.6), 0.0, ImagingEffects(noise_std=0)).astype(float)
    b = rc.render(Pose(0, 0, 0.6), 0.0, ImagingEffects(noise_std=0, gain=0.5)).astype(float)
    sel = rc.mask & (a > 20) & (a < 200)
    assert abs(np.median(b[sel] / a[sel]) - 0.5) < 0.02


def test_blooming_saturates_whole_columns_at_the_sun():
    sc = load_scenario("blooming")
    sim = Simulation(sc)
    img = sim.render()
    cam = sc.camera
    u, _ = cam.project(sim.pose().to_body(sim.pose().position_m + sc.world.sun_direction))
    col = int(round(u))
    assert (img[:, col] == 255).all()  # the whole column, as a CCD smears
    assert (img[:, col + 20] == 255).mean() < 0.2


def test_poster_direction_matches_the_rendered_image():
    sim = Simulation(load_scenario("street"))
    poster = sim.world.surface("poster-astronaut")
    az, el, rng = sim.direction_of(poster.corners().mean(axis=0))
    assert abs(az) < 1e-9 and 14.5 < rng < 15.5 and sim.visible(poster.corners().mean(axis=0))
    hidden = np.array([30.0, 0.0, 1.0])  # inside the hall: hidden by its wall
    assert not sim.visible(hidden)


def test_kinematics_limits_and_accel():
    p = SkidSteerParams()
    s = SkidSteerState()
    for _ in range(100):
        s = step_skid_steer(s, VelocityCommand(5.0, yaw_rate_rad_s=9.0), 0.01, p)
    assert s.forward_m_s == pytest.approx(p.max_forward_m_s)
    assert s.yaw_rate_rad_s == pytest.approx(p.max_yaw_rate_rad_s)
    s2 = step_skid_steer(SkidSteerState(), VelocityCommand(0.8), 0.1, p)
    assert s2.forward_m_s == pytest.approx(p.max_accel_m_s2 * 0.1)


def test_terrain_pitches_and_rolls():
    sc = load_scenario("rough_terrain")
    p = SkidSteerParams()
    log = [f for f in sc.world.terrain if f.kind == "log"][0]
    x = float(log.p0[0]) - p.wheelbase_m / 2  # front wheels on the log
    pose = body_pose_on_terrain(SkidSteerState(x, 0.0, 0.0), sc.world.ground_height, p)
    assert pose.pitch_rad < -0.05  # nose up is negative pitch (REP-103)
    curb = load_scenario("curb_drop")
    c = curb.world.terrain[0]
    # crossing the curb line at an angle: one side drops first, so the vehicle rolls
    st = SkidSteerState(float(c.p0[0]) + 0.05, 0.0, math.radians(40))
    pose = body_pose_on_terrain(st, curb.world.ground_height, p)
    assert abs(pose.roll_rad) > 0.02 and pose.z_m < p.camera_height_m


def test_sim_vehicle_stops_itself_on_stale_commands():
    with open_vehicle("sim://skid-steer?command_timeout_s=0.5") as v:
        v.send(VelocityCommand(0.8))
        for _ in range(10):
            v.camera.read()
        assert v.telemetry().forward_m_s > 0.3
        for _ in range(30):  # 2 s at 15 Hz without a fresh command
            v.camera.read()
        assert v.telemetry().forward_m_s == 0.0
        assert v.sim.timeouts >= 1


def test_commands_are_clamped_and_close_is_idempotent():
    v = open_vehicle("sim://skid-steer")
    sent = v.send(VelocityCommand(3.0, yaw_rate_rad_s=-7.0))
    assert sent.forward_m_s == 0.8 and sent.yaw_rate_rad_s == -2.0
    v.close()
    v.close()
    assert v.sim.last_command.is_zero
    with pytest.raises(ValueError):
        VelocityCommand(float("nan"))


@pytest.mark.parametrize(
    "url", ["bogus://x", "no-scheme", "sim://hovercraft", "sim://skid-steer?colour=red"]
)
def test_bad_vehicle_urls(url):
    with pytest.raises((VehicleNotAvailableError, ConfigError)):
        open_vehicle(url)


def test_bad_world_and_scenario_files(tmp_path):
    with pytest.raises(WorldError, match="not found"):
        load_scenario("no-such-scenario")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(WorldError, match="not valid JSON"):
        load_scenario(tmp_path / "bad.json")
    with pytest.raises(WorldError, match="size"):
        world_from_dict({"boxes": [{"center": [0, 0], "size": [1, -1, 1]}]})
    with pytest.raises(WorldError, match="texture"):
        world_from_dict({"boxes": [{"center": [0, 0], "size": [1, 1, 1], "texture": "nope.png"}]})
    with pytest.raises(WorldError, match="'on'"):
        world_from_dict({"posters": [{"on": "ghost", "texture": "poster_text.png"}]})
    for vehicle, match in (
        ({"body": "hovercraft"}, "body must be one of"),
        ({"body": "quadrotor", "altitude_m": -1}, "altitude_m"),
        ({"body": "quadrotor", "max_accel_m_s2": 0}, "max_accel_m_s2"),
    ):
        (tmp_path / "v.json").write_text(json.dumps({"vehicle": vehicle}))
        with pytest.raises(WorldError, match=match):
            load_scenario(tmp_path / "v.json")


def test_camera_mount_moves_the_rendered_viewpoint(tmp_path):
    import json

    (tmp_path / "m.json").write_text(
        json.dumps(
            {
                "world": "street.json",
                "camera_mount": {"yaw_deg": 90.0},
                "camera": {
                    "model": "pinhole",
                    "fx": 200,
                    "fy": 200,
                    "cx": 159.5,
                    "cy": 119.5,
                    "width": 320,
                    "height": 240,
                },
            }
        )
    )
    sim = Simulation(load_scenario(tmp_path / "m.json"))
    assert abs(sim.camera_pose().yaw_rad - math.pi / 2) < 1e-9
    assert sim.render().shape == (240, 240 * 4 // 3)


def test_posters_move_with_their_box_and_occluders_occlude():
    world = world_from_dict(
        {
            "boxes": [
                {
                    "name": "van",
                    "center": [10, 0],
                    "size": [2, 2, 2],
                    "path": [{"t_s": 0, "xy": [10, 0]}, {"t_s": 10, "xy": [10, 5]}],
                }
            ],
            "posters": [
                {
                    "name": "sign",
                    "on": "van",
                    "face": "-x",
                    "center_height_m": 1.0,
                    "width_m": 1.0,
                    "height_m": 1.0,
                    "texture": "poster_text.png",
                }
            ],
        }
    )
    sign = world.surface("sign")
    later = next(s for s in world.surfaces_at(10.0) if s.name == "sign")
    assert np.allclose(later.origin_m - sign.origin_m, [0, 5, 0])
    assert np.allclose(world.offset_of(sign, 5.0), [0, 2.5, 0])
    sc = load_scenario("occlusion")
    sim = Simulation(sc)
    centre = sim.world.surface(sc.target).corners().mean(axis=0)
    hidden = []
    for _ in range(int(10 * sc.rate_hz)):
        sim.step()
        hidden.append(not sim.visible(centre))
    assert 3 <= sum(hidden) <= 40  # the walker crosses the line of sight for a while


# ------------------------------------------------------------------ sim://quadrotor
def test_quadrotor_flies_tilts_the_right_way_and_lands_disarmed():
    from drivers import CommandRejectedError

    with open_vehicle("sim://quadrotor?camera=forward") as v:
        assert v.capabilities.kind == "air" and v.camera.model.width == 640
        v.send(VelocityCommand(1.0))
        v.camera.read()
        assert v.sim.state.phase == "landed" and v.telemetry().counters["refused_setpoints"] == 1
        with pytest.raises(CommandRejectedError, match="not armed"):
            v.takeoff(2.0)
        v.arm()
        v.takeoff(2.0)
        for _ in range(90):
            v.camera.read()
        assert v.sim.state.phase == "flying"
        assert v.telemetry().pose.z_m == pytest.approx(2.0, abs=0.03)
        v.send(VelocityCommand(2.0, yaw_rate_rad_s=0.0))
        v.camera.read()
        v.camera.read()
        assert v.telemetry().pose.pitch_rad > 0.1  # accelerating forward: nose down (REP-103)
        v.send(VelocityCommand(0.0, 2.0))
        v.camera.read()
        v.camera.read()
        assert v.telemetry().pose.roll_rad < -0.05  # accelerating left: left side down
        with pytest.raises(CommandRejectedError, match="in flight"):
            v.disarm()
        v.land()
        for _ in range(150):
            v.camera.read()
        t = v.telemetry()
        assert t.mode == "landed" and not t.armed
        assert t.pose.z_m == pytest.approx(v.sim.params.rest_height_m)


def test_quadrotor_stops_by_itself_on_stale_commands():
    with open_vehicle("sim://quadrotor") as v:
        v.arm()
        v.takeoff(1.0)
        while v.sim.state.phase != "flying":
            v.camera.read()
        v.send(VelocityCommand(1.0))
        for _ in range(45):  # 3 s of simulated time, no new command
            v.camera.read()
        assert abs(v.sim.state.forward_m_s) < 1e-6
        assert v.telemetry().counters["stale_stops"] == 1


def test_a_quadrotor_scenario_records_its_flight(tmp_path):
    """The recorder flies a quadrotor scenario from the start: it holds the scenario's
    altitude, weaves sideways and banks with the attitude loop's lag, not in one frame."""
    seq = load_sequence(record("quad_bank_yaw", tmp_path / "q", duration_s=3.0, progress=False))
    poses = np.loadtxt(seq.path / "poses.csv", delimiter=",", skiprows=1)
    z, roll = poses[:, 4], poses[:, 5]
    assert np.allclose(z, 1.4, atol=0.01)
    assert 8.0 < np.abs(roll).max() < 15.0  # banks toward 10 deg at 1.7 m/s^2
    assert np.abs(np.diff(roll)).max() < 5.0  # deg per frame at 15 Hz
    assert seq.truth.visible.all()
