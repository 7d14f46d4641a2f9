"""A fault in the arm monitor stops an attached vehicle on its drive bus: real CAN
frames through python-can's virtual bus to the simulated AgileX base."""

import math

import can
import numpy as np

from app.monitor.envelope import EnvelopeMonitor, StopAll, VehicleStop
from drivers import VelocityCommand, open_vehicle
from drivers.sim.can_peers import AgilexBasePeer
from tests.drivers.helpers import drive_for, wait_for
from tracking.arm.model import load_arm_model
from tracking.arm.tracker import ArmEstimate


class Recorder:
    def __init__(self):
        self.stops = []

    def stop(self, t_s):
        self.stops.append(t_s)


def test_a_fault_stops_the_vehicle_on_the_bus_at_once():
    model = load_arm_model()
    bus = can.Bus(interface="virtual", channel="omniteleop-arm-stop")
    peer = AgilexBasePeer(bus).start()
    vehicle = open_vehicle("can://virtual/omniteleop-arm-stop?profile=agilex")
    try:
        arm = Recorder()
        mon = EnvelopeMonitor(model, machine=StopAll(arm, VehicleStop(vehicle)))
        drive_for(vehicle, VelocityCommand(0.5), 0.6)
        assert peer.plant.state.forward_m_s > 0.4
        before = len(peer.frames(0x111))
        hi = mon.envelope.joint_limits_rad[0, 1]
        out = ArmEstimate(
            np.array([hi + math.radians(3), 0.7, -1.0]), "tracking", 1.0, 0.5, 10, 2, 3, 2
        )
        event = mon.observe(1.0, out)
        assert event is not None and arm.stops == [1.0]
        # the stop frame is on the bus now, not after the base's own 0.5 s timeout
        assert wait_for(lambda: len(peer.frames(0x111)) > before, 0.1)
        assert peer.frames(0x111)[-1][:4] == bytes(4)  # zero speed, zero turn
        assert wait_for(lambda: peer.plant.state.forward_m_s == 0, 1.0)
    finally:
        vehicle.close()
        peer.close()
        bus.shutdown()
