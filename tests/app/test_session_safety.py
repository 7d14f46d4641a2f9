"""Safety of the control loop: E-stop from any thread, no stale tracks, no bad limits."""

import threading

import numpy as np
import pytest

from app.session.intents import Designate, Inbox, SetSpeedLimit
from app.session.session import Session
from drivers import VelocityCommand, open_vehicle
from drivers.errors import VehicleError
from tests.sessions import driving_session
from tracking.errors import ConfigError

POSTER = "poster-astronaut"


def test_emergency_stop_from_another_thread_is_immediate_and_latched():
    vehicle, session = driving_session()
    t = threading.Thread(target=session.emergency_stop, args=("test",))
    t.start()
    t.join()
    assert vehicle.sim.last_command.is_zero  # before the loop even runs again
    for _ in range(10):
        session.step()
        assert session.sent[-1][1].is_zero
    vehicle.close()


def test_estop_survives_a_flood_of_intents():
    inbox = Inbox()
    for i in range(1000):
        inbox.put(SetSpeedLimit(i / 1000))
    items = inbox.drain()
    assert len(items) == 1 and items[0].speed_m_s == pytest.approx(0.999)


def test_a_track_that_stops_updating_stops_the_vehicle():
    vehicle, session = driving_session()
    frozen = session.modes["servo"].track
    session.modes["servo"].tracker.update = lambda *a, **k: frozen  # the tracker hangs on one state
    for _ in range(8):
        session.step()
    assert session.sent[-1][1].is_zero
    assert "not being updated" in session.mode_status
    vehicle.close()


def test_bad_speed_limits_are_refused():
    vehicle = open_vehicle("sim://skid-steer")
    for bad in (-0.5, float("nan"), float("inf")):
        with pytest.raises(ConfigError):
            Session(vehicle, vehicle.camera, speed_limit_m_s=bad)
    session = Session(vehicle, vehicle.camera)
    session.inbox.put(SetSpeedLimit(-1.0))
    snap = session.step()
    assert session.speed_limit_m_s == 0.5 and any("ignored" in n for n in snap.notices)
    vehicle.close()


@pytest.mark.parametrize(
    "opt", ["command_timeout_s=nan", "command_timeout_s=inf", "command_timeout_s=0", "seed=abc"]
)
def test_deadman_cannot_be_switched_off(opt):
    with pytest.raises(ConfigError):
        open_vehicle(f"sim://skid-steer?{opt}")


def test_no_command_after_close():
    vehicle = open_vehicle("sim://skid-steer")
    vehicle.close()
    with pytest.raises(VehicleError):
        vehicle.send(VelocityCommand(0.5))
    assert vehicle.sim.last_command.is_zero


def test_a_fault_in_the_loop_latches_the_estop():
    vehicle, session = driving_session()

    def broken(*a, **k):
        raise RuntimeError("tracker fault")

    session.modes["servo"].tracker.update = broken
    session.run(threading.Event())
    assert isinstance(session.failure, RuntimeError)
    assert session.estopped and vehicle.sim.last_command.is_zero
    vehicle.close()


def test_failed_redesignation_stops_the_drive():
    vehicle, session = driving_session()
    session.inbox.put(Designate(np.zeros((4, 2))))
    session.step()
    assert not session.driving and session.sent[-1][1].is_zero
    vehicle.close()


def test_target_gone_for_good_stops_the_vehicle_within_2_s():
    vehicle, session = driving_session()
    sim = vehicle.sim
    blank = np.zeros((640, 640), np.uint8)
    sim.render = lambda: blank  # the target (and everything) is gone
    t_lost = sim.t_s
    stopped_at = None
    for _ in range(int(6 * sim.scenario.rate_hz)):
        session.step()
        cmd = session.sent[-1][1]
        if stopped_at is None and cmd.is_zero:
            stopped_at = sim.t_s
        if stopped_at is not None:
            assert cmd.is_zero  # and it stays stopped
        assert cmd.yaw_rate_rad_s == 0.0 and cmd.forward_m_s <= 0.25  # no turning blind
    assert stopped_at is not None and stopped_at - t_lost <= 2.0 + 1 / sim.scenario.rate_hz
    assert session.modes["servo"].track.status in ("wide search", "lost")
    vehicle.close()


def test_a_drive_ends_when_the_controlling_page_is_not_heard():
    from app.session.control import ControlGate
    from app.session.intents import Designate
    from app.session.session import Session
    from drivers import open_vehicle
    from tests.sessions import poster_designation

    class Clock:
        t = 0.0

        def __call__(self):
            return self.t

    clock = Clock()
    gate = ControlGate(0.5, clock=clock)
    with open_vehicle("sim://skid-steer") as vehicle:
        session = Session(vehicle, vehicle.camera, control=gate)
        session.step()
        gate.take("page-7")
        corners = poster_designation(vehicle.sim, "poster-astronaut")
        session.inbox.put(Designate(corners, operator="page-7"))
        for _ in range(20):
            clock.t += 0.05
            gate.beat("page-7")
            session.step()
        assert session.driving and session.sent[-1][1].forward_m_s > 0
        clock.t += 0.6  # the page went quiet (a dead network, a frozen tab)
        snap = session.step()
        assert not session.driving and session.sent[-1][1].is_zero
        assert any("not heard" in n for n in snap.notices)
        gate.beat("page-7")  # it comes back: the old drive does not resume by itself
        session.step()
        assert not session.driving and session.sent[-1][1].is_zero
