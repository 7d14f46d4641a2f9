"""The loopback servo run end to end through the real drivers: the session's commands go
out as CAN frames to a simulated AgileX base, and as MAVLink to a simulated ArduPilot
quadrotor, which move the simulated vehicle whose omnicam the tracker watches. Real time:
the drivers' streams and deadmen run on the wall clock."""

from __future__ import annotations

import math
import socket

import can

from app.modes.servo import ServoParams
from app.session.intents import Designate
from app.session.session import Session
from drivers import open_vehicle
from drivers.sim.can_peers import AgilexBasePeer, SimulationPlant
from drivers.sim.mavlink_peer import MavlinkQuadrotorPeer, SimulationQuadrotor
from drivers.sim.vehicle import SimVehicle
from tests.drivers.helpers import free_port
from tests.sessions import poster_designation

POSTER = "poster-astronaut"
ARRIVE = 2 * math.atan(1.2 / 2.7)  # the poster's width seen from 2.7 m


def servo_to_poster(vehicle, world: SimVehicle) -> tuple[Session, float, float]:
    sim = world.sim
    session = Session(
        vehicle, world.camera, speed_limit_m_s=0.6, servo=ServoParams(arrive_subtended_rad=ARRIVE)
    )
    session.step()
    session.inbox.put(Designate(poster_designation(sim, POSTER)))
    start = sim.t_s
    while sim.t_s - start < 60.0:
        snap = session.step()
        if snap.cycles > 2 and not session.driving:
            break
    for _ in range(15):
        session.step()
    az, _, rng = sim.direction_of(sim.world.surface(POSTER).corners().mean(axis=0))
    return session, float(math.degrees(az)), float(rng)


def test_servo_through_the_can_driver_and_a_simulated_agilex_base():
    world = SimVehicle("street", realtime=True)
    bus = can.Bus(interface="virtual", channel="servo-e2e")
    peer = AgilexBasePeer(bus, SimulationPlant(world.sim)).start()
    try:
        with open_vehicle("can://virtual/servo-e2e?profile=agilex") as vehicle:
            session, az_deg, rng = servo_to_poster(vehicle, world)
            assert session.mode_status == "arrived", session.mode_status
            t = vehicle.telemetry()
            assert not t.faults and t.counters.get("undecodable_frames", 0) == 0
            # the driver's odometry agrees with where the simulated vehicle went
            assert (
                math.hypot(t.pose.x_m - world.sim.state.x_m, t.pose.y_m - world.sim.state.y_m) < 0.3
            )
        assert 1.5 <= rng <= 3.0 and abs(az_deg) <= 10.0
        assert len(peer.frames(0x111)) > 500  # it really drove over the bus
        assert world.sim.commands_received > 500
    finally:
        peer.close()
        bus.shutdown()


def test_servo_through_the_mavlink_driver_and_a_simulated_ardupilot_quadrotor():
    world = SimVehicle("street", realtime=True, body="quadrotor")
    port = free_port(socket.SOCK_DGRAM)
    peer = MavlinkQuadrotorPeer(
        f"udpout:127.0.0.1:{port}", "ardupilot", plant=SimulationQuadrotor(world.sim)
    ).start()
    try:
        with open_vehicle(f"mavlink://udpin:127.0.0.1:{port}") as vehicle:
            vehicle.takeoff(0.45)  # the camera 0.6 m above the street, as on the ground robot
            while world.sim.state.phase != "flying" and world.sim.t_s < 10:
                world.camera.read()
            assert world.sim.state.phase == "flying"
            session, az_deg, rng = servo_to_poster(vehicle, world)
            assert session.mode_status == "arrived", session.mode_status
            assert vehicle.mode == "GUIDED" and not vehicle.telemetry().faults
        assert 1.5 <= rng <= 3.0 and abs(az_deg) <= 10.0
        assert len(peer.setpoints) > 300
    finally:
        peer.close()
