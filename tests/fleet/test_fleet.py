"""The fleet over Zenoh, with real processes on 127.0.0.1 (multicast scouting off): an
agent (`omniteleop agent`) and consoles' links; control, watching and handoff decided on
the agent; a bad network through a TCP proxy (delay, losses, a partition); malformed
input counted, never acted on."""

import json
import time

import pytest
import zenoh

from app.fleet import keys
from app.fleet.codec import envelope
from app.fleet.zconfig import fleet_config
from app.session.intents import Designate, EStop, ReleaseControl, SetSpeedLimit, TakeControl
from drivers import open_vehicle
from tests.drivers.helpers import wait_for
from tests.fleet.helpers import AgentProcess, Operator, console_link
from tests.netem import TcpProxy
from tests.sessions import poster_designation

pytestmark = pytest.mark.fleet


@pytest.fixture(scope="module")
def poster():
    """The poster's corners as the agent's vehicle sees it at its start (the same world)."""
    with open_vehicle("sim://skid-steer") as v:
        return poster_designation(v.sim, "poster-astronaut")


def moving(link) -> bool:
    snap = link.snapshot()
    return snap is not None and snap.driving and snap.command.forward_m_s > 0.05


def stopped(link) -> bool:
    snap = link.snapshot()
    return snap is not None and snap.command.is_zero


def test_one_console_drives_a_second_watches_then_takes_control(poster):
    agent = AgentProcess("rover-1")
    try:
        with (
            console_link(agent.endpoint, "rover-1", "alpha") as a,
            console_link(agent.endpoint, "rover-1", "beta") as b,
        ):
            op_a, op_b = Operator(a), Operator(b)
            # without the token nobody drives; with it, alpha takes control
            a.post(TakeControl(op_a.name))
            assert wait_for(lambda: "token" in " ".join(op_a.notices()), 5), op_a.notices()
            a.post(TakeControl(op_a.name, agent.token))
            assert wait_for(lambda: b.snapshot().control.owner == op_a.name, 5)
            a.post(Designate(poster, operator=op_a.name))
            assert wait_for(lambda: moving(a), 10), a.snapshot().mode_status
            assert wait_for(lambda: moving(b), 2)  # the watcher sees the same drive
            # the watcher's designation is refused on the agent, and told to it alone
            b.post(Designate(poster, operator=op_b.name))
            assert wait_for(lambda: any("watching" in n for n in op_b.notices()), 5)
            assert not any("watching" in n for n in op_a.notices())
            assert moving(a)
            # handoff: beta takes control (with the token); alpha's drive ends
            b.post(TakeControl(op_b.name, agent.token))
            assert wait_for(lambda: a.snapshot().control.owner == op_b.name, 5)
            assert wait_for(lambda: stopped(a) and not a.snapshot().driving, 5)
            assert any("another page took control" in n.lower() for n in op_a.notices())
            # (each link has its own telemetry: beta's newest may be a cycle behind alpha's)
            assert wait_for(lambda: b.message()["owner"] == op_b.name, 5), b.message()
            assert b.message()["estop_latched"] is False
            for op in (op_a, op_b):
                op.stop()
    finally:
        assert agent.stop() == 0, agent.output()


def test_a_bad_network_a_partition_and_stale_intents(poster):
    """200 ms each way and 5 % of chunks held a retransmission longer: the drive goes on;
    a 3 s partition: the vehicle stops within the deadman, and what the operator posted
    during it never runs after the reconnection; the E-stop still gets through the
    panoramas' flood."""
    agent = AgentProcess(
        "rover-2", "--deadman", "1.5", "--panorama-rate", "15", "--intent-ttl", "0.5"
    )
    proxy = TcpProxy(agent.port, delay_s=0.2, loss=0.05, rto_s=0.2, seed=1)
    try:
        with (
            console_link(proxy.endpoint, "rover-2", "far") as far,
            console_link(agent.endpoint, "rover-2", "near") as near,
        ):
            op = Operator(far)
            far.post(TakeControl(op.name, agent.token))
            assert wait_for(lambda: near.snapshot().control.owner == op.name, 10)

            # 0.4 s of round trip against a 0.5 s time to live: a click may arrive too
            # late; the agent says so to its operator alone, who clicks again
            def refusals() -> int:
                return sum("Not done" in n for n in op.notices())

            for _ in range(5):
                told = refusals()
                far.post(Designate(poster, operator=op.name))
                wait_for(lambda told=told: moving(near) or refusals() > told, 10)
                if moving(near):
                    break
            assert moving(near), (near.snapshot().mode_status, op.notices())
            samples = []
            for _ in range(40):  # 4 s on the bad link
                samples.append(moving(near))
                time.sleep(0.1)
            assert sum(samples) >= 0.9 * len(samples), samples  # the heartbeat holds
            # the partition: the vehicle stops within the deadman (1.5 s)
            proxy.partition(3.0)
            t0 = time.monotonic()
            assert wait_for(lambda: stopped(near), 3.0), near.snapshot().mode_status
            stop_s = time.monotonic() - t0
            assert stop_s <= 1.5 + 0.35, stop_s  # + the last beat's age and a cycle
            assert "not heard" in near.snapshot().mode_status or not near.snapshot().driving
            far.post(SetSpeedLimit(0.123, operator=op.name))  # decided blind
            far.post(Designate(poster, operator=op.name))
            time.sleep(3.2)
            # reconnected: the far console's link hears the agent again; nothing posted
            # during the partition ran (the lost link dropped it), no drive resumed
            assert wait_for(lambda: far.age_s() < 1.0, 10), far.status_line()
            time.sleep(1.0)
            snap = near.snapshot()
            assert snap.speed_limit_m_s != pytest.approx(0.123)
            assert not snap.driving and snap.command.is_zero
            # a partition shorter than the lease keeps the link, and what was posted in
            # it arrives late: older than its time to live (0.5 s), it is refused. 0.4 s:
            # the silence the two sides hear is the partition, the keep-alives' period
            # (0.25 s) and maybe a held retransmission (0.2 s), under the 1 s lease (0.7 s
            # lost the link now and then); the state seen is 0.2 s older than the cut,
            # so what is posted in it is at least 0.6 s old when it arrives
            stale_before = near.message()["agent"]["counters"].get("intents_stale", 0)
            proxy.partition(0.4)
            time.sleep(0.2)
            far.post(SetSpeedLimit(0.123, operator=op.name))
            far.post(Designate(poster, operator=op.name))
            assert wait_for(
                lambda: (
                    near.message()["agent"]["counters"].get("intents_stale", 0) >= stale_before + 2
                ),
                5,
            ), near.message()["agent"]
            snap = near.snapshot()
            assert snap.speed_limit_m_s != pytest.approx(0.123) and not snap.driving
            # the E-stop through the flooded, delayed link
            t_sent = time.monotonic_ns()
            far.post(EStop("test", op.name))
            assert wait_for(lambda: near.snapshot().estopped, 2.0)
            echo = near.message()["estop_echo"]
            latency_s = (echo["latched_ns"] - t_sent) / 1e9
            assert 0.15 < latency_s < 0.2 + 0.2 + 0.15, latency_s  # one way, maybe one hold
            op.stop()
    finally:
        proxy.close()
        assert agent.stop() == 0, agent.output()


def test_malformed_input_is_counted_and_never_acted_on():
    agent = AgentProcess("rover-3")
    z = zenoh.open(fleet_config(connect=[agent.endpoint]))
    try:
        with console_link(agent.endpoint, "rover-3", "probe") as link:
            for junk in (
                b"",
                b"\xff\xfe garbage",
                b"[1, 2]",
                b'{"intent": {"kind": "Nope"}}',
                json.dumps(
                    {"intent": {"kind": "SetSpeedLimit", "fields": {"speed_m_s": "fast"}}}
                ).encode(),
            ):
                z.put(keys.key("rover-3", "intents"), junk)
            z.put(keys.key("rover-3", "heartbeat"), b"not json")
            z.put(keys.key("rover-3", "heartbeat"), b'{"operator": "x"}')  # saw nothing
            assert wait_for(
                lambda: link.message()["agent"]["counters"].get("intents_malformed", 0) >= 5, 5
            ), link.message()["agent"]
            c = link.message()["agent"]["counters"]
            assert c.get("heartbeats_malformed", 0) == 1 and c.get("heartbeats_blind", 0) == 1
            assert not link.snapshot().estopped
            # any payload on estop latches, garbage too
            z.put(keys.key("rover-3", "estop"), b"\x00")
            assert wait_for(lambda: link.snapshot().estopped, 2)
    finally:
        z.close()
        assert agent.stop() == 0, agent.output()


def test_times_no_agent_ever_sent_are_refused(poster):
    """A console's heartbeats and intents carry the agent time of the state they acted on:
    one from the future (a bug, or a console gaming the deadman) never holds the deadman
    off nor makes an intent fresh; stopping and letting go act whatever their age."""
    agent = AgentProcess("rover-3", "--deadman", "1.0")
    try:
        with console_link(agent.endpoint, "rover-3", "gamer") as link:
            op = Operator(link)
            link.post(TakeControl(op.name, agent.token))
            assert wait_for(lambda: link.snapshot().control.owner == op.name, 10)
            link.post(Designate(poster, operator=op.name))
            assert wait_for(lambda: moving(link), 10), link.snapshot().mode_status
            z = zenoh.open(fleet_config(connect=[agent.endpoint]))
            try:
                counters = lambda: link.message()["agent"]["counters"]  # noqa: E731
                before = counters().get("heartbeats_malformed", 0)
                op.stop()  # from now on only beats that claim a future state
                t0 = time.monotonic()
                while time.monotonic() - t0 < 2.5 and not stopped(link):
                    beat = {"operator": op.name, "seen_agent_s": 1e300, "sent_s": 0.0}
                    z.put(keys.key("rover-3", "heartbeat"), json.dumps(beat))
                    time.sleep(0.2)
                stop_s = time.monotonic() - t0
                assert stopped(link) and stop_s <= 1.0 + 0.5, stop_s
                assert counters().get("heartbeats_malformed", 0) > before
                # a designation claiming a future state: refused, counted
                bad = json.loads(envelope(Designate(poster, operator=op.name), 0.0))
                bad["seen_agent_s"] = 1e300
                malformed = counters().get("intents_malformed", 0)
                z.put(keys.key("rover-3", "intents"), json.dumps(bad))
                assert wait_for(lambda: counters().get("intents_malformed", 0) > malformed, 5)
                assert not link.snapshot().driving
                # letting go, from a state long gone (agent time 0): acts all the same
                z.put(keys.key("rover-3", "intents"), envelope(ReleaseControl(op.name), 0.0))
                assert wait_for(lambda: link.snapshot().control.owner in ("", None), 5)
            finally:
                z.close()
    finally:
        assert agent.stop() == 0, agent.output()
