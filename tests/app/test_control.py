"""The control gate: one controller, its heartbeat, the token (injected clock)."""

import pytest

from app.session.control import ControlGate, is_loopback_only


class Clock:
    t = 10.0

    def __call__(self):
        return self.t


def test_one_controller_whose_heartbeat_must_stay_fresh():
    clock = Clock()
    g = ControlGate(0.5, clock=clock)
    assert not g.live() and g.controller is None
    assert g.take(1) is None and g.is_controller(1) and g.live()
    clock.t += 0.4
    g.beat(2)  # a watcher's beat counts for nothing
    clock.t += 0.2
    assert not g.live()
    g.beat(1)
    assert g.live()
    assert g.take(2) == 1 and g.is_controller(2) and not g.is_controller(1)
    g.beat(1)
    clock.t += 0.6
    assert not g.live()  # the old controller cannot keep the new one's drive alive
    assert not g.release(1) and g.release(2) and g.controller is None and not g.live()


def test_token_needed_to_take_control_when_reachable_from_elsewhere():
    g = ControlGate(token="s3cret", clock=Clock())
    with pytest.raises(PermissionError):
        g.take(1)
    assert not g.authorise(1, "guess") and not g.may_control(1)
    assert g.authorise(1, " s3cret ")
    g.take(1)
    assert g.is_controller(1)
    g.release(1)
    assert not g.may_control(1)  # a page that left must give the token again
    assert is_loopback_only("127.0.0.1") and not is_loopback_only("0.0.0.0")
    assert not is_loopback_only("127.0.0.2")  # tests bind here to play "elsewhere"
