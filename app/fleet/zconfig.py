"""Zenoh configurations for the fleet: an agent listens (or connects to a router), a
console connects; multicast scouting off (explicit endpoints only), a short lease so that
a vanished peer is noticed in about a second, quick reconnection, no shared memory (the
robot and the console are different machines: loopback tests must go through the link).
Facts behind each setting: shared/notes/zenoh-fleet.md and docs/fleet.md."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import zenoh

from tracking.errors import ConfigError

LEASE_MS = 1000  # a dead link is declared after about this (both sides must set it)


def fleet_config(
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    config_file: str | Path | None = None,
) -> zenoh.Config:
    """A peer that listens on `listen`, or a client of `connect` (tcp/HOST:PORT, tls/...).
    `config_file`: a Zenoh configuration (JSON5) whose TLS certificates, access control
    and authentication are kept; the fleet's own settings below are laid over it."""
    if bool(listen) == bool(connect):
        raise ValueError("give Zenoh endpoints to listen on, or to connect to (one of the two)")
    c = zenoh.Config() if config_file is None else _read_config(Path(config_file))
    c.insert_json5("scouting/multicast/enabled", "false")
    c.insert_json5("transport/link/tx/lease", str(LEASE_MS))
    c.insert_json5("transport/shared_memory/enabled", "false")
    if listen:
        c.insert_json5("mode", '"peer"')
        c.insert_json5("listen/endpoints", json.dumps(listen))
    else:
        c.insert_json5("mode", '"client"')
        c.insert_json5("connect/endpoints", json.dumps(connect))
        c.insert_json5("connect/timeout_ms", "-1")  # open() waits for the agent
        c.insert_json5(
            "connect/retry", "{period_init_ms: 100, period_max_ms: 500, period_increase_factor: 2}"
        )
    return c


def _read_config(path: Path) -> zenoh.Config:
    if not path.is_file():
        raise ValueError(f"--zenoh-config {path}: no such file")
    try:
        return zenoh.Config.from_file(str(path))
    except Exception as exc:  # zenoh raises its own ZError for a file it cannot read
        raise ValueError(f"--zenoh-config {path}: not a Zenoh configuration: {exc}") from exc


def endpoint(text: str) -> str:
    """An endpoint as Zenoh spells it: tcp/127.0.0.1:7447 (HOST:PORT alone means tcp)."""
    t = text.strip()
    if "/" not in t:
        t = "tcp/" + t
    proto, _, rest = t.partition("/")
    if proto not in ("tcp", "udp", "tls", "quic", "ws") or ":" not in rest:
        raise ValueError(f"Zenoh endpoint {text!r}: expected e.g. tcp/127.0.0.1:7447")
    return t


def open_session(
    conf: zenoh.Config, connect: str | None = None, who: str = "omniteleop"
) -> zenoh.Session:
    """zenoh.open, its errors (a certificate that does not load, a port taken) as a
    ConfigError that says what failed. A client waits for its endpoint: it says so first,
    or it would look hung."""
    if connect:
        print(f"{who}: connecting to {shown(connect)} (waiting)", flush=True)
    try:
        return zenoh.open(conf)
    except Exception as exc:  # zenoh's ZError
        raise ConfigError(f"cannot open the Zenoh session: {exc}") from exc


def shown(ep: str) -> str:
    """An endpoint as it may be printed: without its #-options (certificate paths)."""
    return ep.split("#", 1)[0]


def add_arguments(p: argparse.ArgumentParser, listen_help: str, connect_help: str) -> None:
    """--zenoh-listen | --zenoh-connect (one of them), and --zenoh-config."""
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--zenoh-listen", metavar="ENDPOINT", help=listen_help)
    g.add_argument("--zenoh-connect", metavar="ENDPOINT", help=connect_help)
    p.add_argument(
        "--zenoh-config",
        metavar="FILE",
        help="a Zenoh configuration (JSON5): TLS certificates, access control (docs/fleet.md)",
    )


def config_from_args(args: argparse.Namespace) -> tuple[zenoh.Config, str | None]:
    """The configuration those options ask for, and the endpoint connected to (None when
    listening); ValueError for a bad endpoint or file."""
    listen = [endpoint(args.zenoh_listen)] if args.zenoh_listen else None
    connect = [endpoint(args.zenoh_connect)] if args.zenoh_connect else None
    return fleet_config(listen, connect, args.zenoh_config), (connect[0] if connect else None)
