"""Helpers for tests that drive a session on the loopback simulator."""

import dataclasses

import numpy as np

from drivers.sim.simulation import Simulation


def poster_designation(sim: Simulation, name: str) -> np.ndarray:
    """Corner directions (TL, TR, BR, BL) of a poster as the vehicle sees it now (rad)."""
    c = sim.world.surface(name).corners()  # LL, LR, UR, UL seen from the front
    tl_tr_br_bl = np.array([c[3], c[2], c[1], c[0]])
    az, el, _ = sim.direction_of(tl_tr_br_bl)
    return np.stack([az, el], axis=-1)


def driving_session(poster: str = "poster-astronaut", steps: int = 20):
    """A loopback vehicle and session already servoing to a poster."""
    from app.session.intents import Designate
    from app.session.session import Session
    from drivers import open_vehicle

    vehicle = open_vehicle("sim://skid-steer")
    session = Session(vehicle, vehicle.camera)
    session.step()
    session.inbox.put(Designate(poster_designation(vehicle.sim, poster)))
    for _ in range(steps):
        session.step()
    assert session.sent[-1][1].forward_m_s > 0
    return vehicle, session


def as_controller(session, intent):
    """The intent as the session's controlling operator posts it (a script standing in
    for the page that has control)."""
    owner = session.control.controller if session.control is not None else None
    return dataclasses.replace(intent, operator=owner or "")
