"""Intents with out-of-range values (hypothesis): NaN and infinite boxes, boxes off the
image or wider than any view, clicks behind the vehicle, speeds past the limit, unknown
modes and commands, as JSON from outside too. The loop never faults, every command it
sends is finite and within the vehicle's limits, and a refusal is told."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.session.intents import (
    AddWaypoint,
    Cancel,
    Designate,
    FlightCommand,
    MapClick,
    PaintArea,
    Resume,
    SetMode,
    SetSpeedLimit,
    intent_from_dict,
)
from app.session.session import Session
from drivers import open_vehicle
from tracking.errors import ConfigError

wild = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-10, 10),
    st.sampled_from([0.0, -0.0, 1e308, -1e308, 5e-324, math.pi, -math.pi]),
)
intents = st.one_of(
    st.builds(
        lambda a: Designate(np.array(a, dtype=np.float64).reshape(4, 2)),
        st.lists(wild, min_size=8, max_size=8),
    ),
    st.builds(AddWaypoint, wild, wild, wild),
    st.builds(MapClick, wild, wild),
    st.builds(
        PaintArea,
        st.sampled_from(["risk", "keep-out", "clear", "lava", ""]),
        wild,
        wild,
        wild,
        wild,
    ),
    st.builds(SetSpeedLimit, wild),
    st.builds(SetMode, st.sampled_from(["servo", "waypoints", "map", "warp", ""])),
    st.builds(FlightCommand, st.sampled_from(["arm", "takeoff", "selfdestruct"]), wild),
    st.just(Resume()),
    st.just(Cancel("fuzz")),
)


@pytest.fixture(scope="module")
def session():
    v = open_vehicle("sim://skid-steer")
    s = Session(v, v.camera)
    s.step()
    yield s
    s.close()


@settings(
    max_examples=150,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(batch=st.lists(intents, min_size=1, max_size=6))
def test_wild_intents_never_fault_the_loop_or_exceed_the_limits(session, batch):
    caps = session.vehicle.capabilities
    for intent in batch:
        session.inbox.put(intent)
    for _ in range(2):
        snap = session.step()
        cmd = snap.command
        for v, m in (
            (cmd.forward_m_s, caps.max_forward_m_s),
            (cmd.yaw_rate_rad_s, caps.max_yaw_rate_rad_s),
        ):
            assert math.isfinite(v) and abs(v) <= m + 1e-12
        assert (
            math.isfinite(snap.speed_limit_m_s)
            and 0 <= snap.speed_limit_m_s <= caps.max_forward_m_s
        )
    assert session.failure is None


@settings(max_examples=150, deadline=None, derandomize=True)
@given(
    st.recursive(
        st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=12)),
        lambda inner: st.one_of(
            st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=8), inner, max_size=4)
        ),
        max_leaves=12,
    )
)
def test_any_json_is_an_intent_or_a_clear_error(data):
    try:
        intent_from_dict(data)
    except ConfigError:
        pass
    try:
        intent_from_dict({"kind": "Designate", "fields": {"corners_rad": data}})
    except ConfigError:
        pass
