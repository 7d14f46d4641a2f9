# ruff: noqa: E501  (a report: its table rows are long on purpose)
"""The fleet's figures, agents in processes of their own on 127.0.0.1:

    python -m tests.bench.bench_fleet [--quick]

1. E-STOP latency (the console's publish to the agent's latch, one host's monotonic
   clock), over loopback idle, over loopback while panoramas flood (30 a second), and
   through the TCP proxy (tests/netem.py: 200 ms each way, 5 % of chunks held 200 ms
   more) while they flood;
2. command latency: an intent posted to its effect seen in the telemetry (a round trip
   and up to one control cycle), direct and through the proxy;
3. bandwidth per vehicle, by key, at the default rates;
4. ten simulated vehicles in one console (frame rate per vehicle, CPU).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from app.session.intents import EStop, Resume, SetSpeedLimit, TakeControl
from tests.drivers.helpers import wait_for
from tests.fleet.helpers import AgentProcess, Operator, console_link
from tests.netem import TcpProxy

TICKS = os.sysconf("SC_CLK_TCK")


def pct(values, q) -> float:
    return float(np.percentile(values, q)) if values else float("nan")


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICKS


def estop_latencies(link, op, n: int) -> list[float]:
    out = []
    for _ in range(n):
        link.post(EStop("bench", op.name))
        assert wait_for(lambda: link.snapshot().estopped, 5)
        echo = link.message().get("estop_echo") or {}
        if echo.get("sent_ns") and echo.get("latched_ns"):
            out.append((echo["latched_ns"] - echo["sent_ns"]) / 1e6)
        link.post(Resume(op.name))
        assert wait_for(lambda: not link.snapshot().estopped, 5)
        time.sleep(0.05)
    return out


def command_latencies(link, op, n: int) -> list[float]:
    out = []
    for i in range(n):
        v = round(0.1 + 0.01 * (i % 30), 2)
        t0 = time.monotonic()
        link.post(SetSpeedLimit(v, operator=op.name))
        if wait_for(lambda v=v: abs(link.snapshot().speed_limit_m_s - v) < 1e-9, 5, 0.001):
            out.append((time.monotonic() - t0) * 1e3)
        time.sleep(0.05)
    return out


def latency_rows(n: int) -> list[str]:
    rows = []
    cases = [
        ("loopback, idle (panoramas 5/s)", "5", None),
        ("loopback, panoramas flooding (30/s)", "30", None),
        (
            "through the proxy (200 ms each way, 5 % held 200 ms), panoramas flooding (30/s)",
            "30",
            dict(delay_s=0.2, loss=0.05, rto_s=0.2),
        ),
    ]
    for name, rate, net in cases:
        agent = AgentProcess("bench-1", "--panorama-rate", rate, "--deadman", "2.0")
        proxy = TcpProxy(agent.port, seed=3, **net) if net else None
        try:
            ep = proxy.endpoint if proxy else agent.endpoint
            with console_link(ep, "bench-1", "bench") as link:
                op = Operator(link)
                link.post(TakeControl(op.name, agent.token))
                owner = op.name
                assert wait_for(lambda owner=owner: link.snapshot().control.owner == owner, 10)
                time.sleep(1.0)
                e = estop_latencies(link, op, n)
                c = command_latencies(link, op, n)
                op.stop()
            rows.append(
                f"| {name} | {pct(e, 50):.2f} | {pct(e, 99):.2f} | {max(e):.2f} | {len(e)} "
                f"| {pct(c, 50):.1f} | {pct(c, 99):.1f} |"
            )
        finally:
            if proxy:
                proxy.close()
            agent.stop()
    return rows


def bandwidth_rows(seconds: float) -> list[str]:
    agent = AgentProcess("bench-2")
    try:
        with console_link(agent.endpoint, "bench-2", "bench") as link:
            time.sleep(1.0)
            before = dict(link.bytes_in)
            cnt = dict(link.counters)
            time.sleep(seconds)
            after = dict(link.bytes_in)
            cnt2 = dict(link.counters)
    finally:
        agent.stop()
    rows = []
    total = 0.0
    for k in ("telemetry", "panorama", "view", "map"):
        b = (after.get(k, 0) - before.get(k, 0)) / seconds
        m = (cnt2.get(k, 0) - cnt.get(k, 0)) / seconds
        total += b
        rows.append(f"| {k} | {m:.1f} | {b / 1e3:.1f} | {b / max(m, 1e-9) / 1e3:.1f} |")
    rows.append(f"| **all** | | **{total / 1e3:.1f}** | |")
    return rows


def fleet_rows(n: int, rate: str, seconds: float) -> list[str]:
    import zenoh

    from app.fleet.console import FleetConsole
    from app.fleet.zconfig import fleet_config
    from tests.drivers.helpers import free_port

    hub = free_port()
    z = zenoh.open(fleet_config(listen=[f"tcp/127.0.0.1:{hub}"]))
    console = FleetConsole(z, "127.0.0.1", 0, "desk")
    agents = []
    try:
        for i in range(n):
            agents.append(
                AgentProcess(
                    f"car-{i}",
                    "--vehicle",
                    f"sim://skid-steer?rate_hz={rate}",
                    connect=f"tcp/127.0.0.1:{hub}",
                )
            )
        assert wait_for(lambda: len(console.vehicles) == n, 60), list(console.vehicles)
        time.sleep(3.0)
        t0 = time.monotonic()
        c0 = {a.id: cpu_s(a.pid) for a in agents}
        me0 = os.times()
        start = {
            v: (e.link.snapshot().cycles, e.link.counters["panorama"], e.ui.frames_shown)
            for v, e in console.vehicles.items()
        }
        time.sleep(seconds)
        dt = time.monotonic() - t0
        me1 = os.times()
        rows = []
        agent_cpu = sum(cpu_s(a.pid) - c0[a.id] for a in agents) / dt
        for v, e in sorted(console.vehicles.items()):
            s0 = start[v]
            s1 = (e.link.snapshot().cycles, e.link.counters["panorama"], e.ui.frames_shown)
            rows.append(
                f"| {v} | {(s1[0] - s0[0]) / dt:.1f} | {(s1[1] - s0[1]) / dt:.1f} | {(s1[2] - s0[2]) / dt:.1f} |"
            )
        console_cpu = ((me1.user - me0.user) + (me1.system - me0.system)) / dt
        rows.append(
            f"| CPU: the {n} agents {agent_cpu * 100:.0f} % of a core, the console {console_cpu * 100:.0f} % | | | |"
        )
        return rows
    finally:
        for a in agents:
            a.stop()
        console.close()
        z.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true", help="fewer samples")
    a = ap.parse_args(argv)
    n = 20 if a.quick else 100
    print(
        "E-STOP and command latency (ms; the E-STOP one way, the command a round trip to its effect)\n"
    )
    print("| link | E-STOP p50 | p99 | max | samples | command p50 | p99 |")
    print("|---|---|---|---|---|---|---|")
    for row in latency_rows(n):
        print(row, flush=True)
    print("\nBandwidth per vehicle, default rates (one console)\n")
    print("| key | messages / s | kB / s | kB per message |")
    print("|---|---|---|---|")
    for row in bandwidth_rows(5.0 if a.quick else 10.0):
        print(row, flush=True)
    for rate in ("15", "5"):
        print(
            f"\nTen simulated vehicles in one console, cameras at {rate} frames/s (agents connect to the console's session)\n"
        )
        print(
            "| vehicle | camera frames / s (agent) | panoramas / s at the console | page draws / s |"
        )
        print("|---|---|---|---|")
        for row in fleet_rows(10, rate, 10.0 if a.quick else 20.0):
            print(row, flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
