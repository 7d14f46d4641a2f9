"""Headless loopback: designate a poster 15 m ahead and let the servo loop drive to it."""

import math

import numpy as np

from app.modes.servo import ServoParams
from app.session.intents import Designate, EStop
from app.session.session import Session
from drivers import open_vehicle
from tests.sessions import driving_session, poster_designation

POSTER = "poster-astronaut"
POSTER_HALF_WIDTH_M = 1.2


def run_until_done(session: Session, max_s: float) -> None:
    start = session.vehicle.sim.t_s
    while session.vehicle.sim.t_s - start < max_s:
        snap = session.step()
        if snap.cycles > 2 and not session.driving:
            break


def test_drives_to_poster_and_stops_facing_it():
    # stop when the poster subtends what it would at 2.7 m: a figure of the geometry
    arrive = 2 * math.atan(POSTER_HALF_WIDTH_M / 2.7)
    with open_vehicle("sim://skid-steer?scenario=street") as vehicle:
        session = Session(
            vehicle,
            vehicle.camera,
            speed_limit_m_s=0.6,
            servo=ServoParams(arrive_subtended_rad=arrive),
        )
        session.step()
        sim = vehicle.sim
        centre = sim.world.surface(POSTER).corners().mean(axis=0)
        _, _, rng0 = sim.direction_of(centre)
        assert 14.0 < rng0 < 16.0
        session.inbox.put(Designate(poster_designation(sim, POSTER)))
        run_until_done(session, max_s=60.0)
        assert session.mode_status == "arrived", session.mode_status
        for _ in range(15):  # let it come to rest
            session.step()
        az, _, rng = sim.direction_of(centre)
        assert 1.5 <= rng <= 3.0, rng
        assert abs(math.degrees(az)) <= 10.0
        assert abs(sim.state.forward_m_s) < 1e-6
        moved = [c for _, c in session.sent if c.forward_m_s > 0.1]
        assert len(moved) > 100  # it really drove there under servo control


def test_estop_stops_at_once_and_latches():
    vehicle, session = driving_session(POSTER, steps=30)
    with vehicle:
        session.inbox.put(EStop())
        session.step()
        assert session.sent[-1][1].is_zero
        assert vehicle.sim.last_command.is_zero
        for _ in range(10):
            session.step()
            assert session.sent[-1][1].is_zero and session.estopped
        # a new designation while latched does not move the vehicle
        session.inbox.put(Designate(poster_designation(vehicle.sim, POSTER)))
        for _ in range(5):
            session.step()
        assert all(c.is_zero for _, c in session.sent[-5:])


def test_bad_designations_are_ignored_with_a_notice():
    with open_vehicle("sim://skid-steer") as vehicle:
        session = Session(vehicle, vehicle.camera)
        session.step()
        bad = [
            np.zeros((4, 2)),  # zero-size box
            np.full((4, 2), np.nan),
            np.array([[0.1, 1.4], [0.0, 1.4], [0.0, 1.3], [0.1, 1.3]]),  # above the mirror's rim
            np.array([[2.0, 0.5], [-2.0, 0.5], [-2.0, -0.5], [2.0, -0.5]]),  # wider than a view
        ]
        notices = []
        for corners in bad:
            session.inbox.put(Designate(corners))
            snap = session.step()
            notices += [n for n in snap.notices if "ignored" in n]
        assert len(notices) == len(bad)
        assert not session.driving and all(c.is_zero for _, c in session.sent)
