"""Skid-steer bases on a CAN bus (python-can): the vehicle (skid_steer.py) over the bus
link (bus.py), with one profile per base (agilex.py: AgilexRobotics UGV protocol V2;
odrive.py: two ODrive axes, CANSimple). URL: can://<interface>/<channel>?profile=..."""

from drivers.can.skid_steer import CanProfile, CanSkidSteer, open_can

__all__ = ["CanProfile", "CanSkidSteer", "open_can"]
