"""The page's defences, each tested: tokens compared in constant time, wrong ones
rate-limited and logged (never the token); the cookie's flags; the WebSocket's origin;
TLS on the front door; viser's private port on 127.0.0.1 only; slow and many clients;
malformed heads (hypothesis); no token in recordings."""

from __future__ import annotations

import asyncio
import http.client
import logging
import socket
import ssl
import subprocess
import time

import pytest
import viser
import websockets.asyncio.client
import websockets.exceptions
import websockets.sync.client
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import app.session.control as control_mod
import app.web.token_door as door_mod
from app.session.control import ControlGate
from app.web.token_door import COOKIE, MAX_PER_ADDRESS, MAX_WRONG, TokenDoor, tls_context
from tests.drivers.helpers import wait_for

TOKEN = "right-token-1234567"


@pytest.fixture
def inner():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


@pytest.fixture
def door(inner):
    d = TokenDoor(TOKEN, "127.0.0.1", 0, inner.get_port())
    yield d
    d.stop()


def _get(port, target, headers=None, context=None):
    cls = http.client.HTTPSConnection if context else http.client.HTTPConnection
    kw = {"context": context} if context else {}
    c = cls("127.0.0.1", port, timeout=5, **kw)
    c.request("GET", target, headers=headers or {})
    r = c.getresponse()
    body = r.read()
    c.close()
    return r, body


def test_tokens_are_compared_in_constant_time(door, monkeypatch):
    calls = []
    real = door_mod.hmac.compare_digest

    def spy(a, b):
        calls.append((type(a), type(b)))
        return real(a, b)

    monkeypatch.setattr(door_mod.hmac, "compare_digest", spy)
    monkeypatch.setattr(control_mod.hmac, "compare_digest", spy)
    _get(door.port, "/?token=guess")
    ControlGate(token=TOKEN).authorise("page-1", "guess")
    assert len(calls) == 2 and all(a is bytes and b is bytes for a, b in calls), calls


def test_wrong_tokens_are_rate_limited_and_logged_without_the_token(door, caplog):
    caplog.set_level(logging.WARNING, logger="omniteleop.door")
    for i in range(MAX_WRONG):
        r, _ = _get(door.port, f"/?token=guess-{i}")
        assert r.status == 401
    # cooling off: refused even with the right token, for a while
    r, _ = _get(door.port, f"/?token={TOKEN}")
    assert r.status == 429 and r.getheader("Retry-After")
    assert door.limited >= 1
    logged = " ".join(rec.getMessage() for rec in caplog.records)
    assert "wrong session token from 127.0.0.1" in logged
    assert "guess" not in logged and TOKEN not in logged


def test_wrong_control_tokens_cool_off_the_operator_then_everyone(caplog):
    caplog.set_level(logging.WARNING, logger="omniteleop.control")

    class Clock:
        t = 0.0

        def __call__(self):
            return self.t

    clock = Clock()
    gate = ControlGate(token=TOKEN, clock=clock)
    for _ in range(control_mod.MAX_WRONG):
        assert not gate.authorise("page-1", "guess")
    assert not gate.authorise("page-1", TOKEN)  # cooling off
    assert gate.authorise("page-2", TOKEN)  # another operator is not
    clock.t += control_mod.COOL_OFF_S + 1
    assert gate.authorise("page-1", TOKEN)
    # many operators' wrong tokens: everyone cools off
    for i in range(control_mod.MAX_WRONG_ALL):
        gate.authorise(f"bot-{i}", "guess")
    assert not gate.authorise("page-3", TOKEN)
    logged = " ".join(rec.getMessage() for rec in caplog.records)
    assert "wrong control token from page-1" in logged and "guess" not in logged


def test_the_cookie_is_http_only_same_site_strict_and_secure_over_tls(door, inner, tmp_path):
    r, _ = _get(door.port, f"/?token={TOKEN}")
    cookie = r.getheader("Set-Cookie")
    assert "HttpOnly" in cookie and "SameSite=Strict" in cookie and "Path=/" in cookie
    assert "Secure" not in cookie  # plain HTTP: a Secure cookie would never come back
    cert, key = _certificate(tmp_path)
    tls_door = TokenDoor(TOKEN, "127.0.0.1", 0, inner.get_port(), tls_context(cert, key))
    try:
        r, _ = _get(tls_door.port, f"/?token={TOKEN}", context=_client_context(cert))
        assert r.status == 303 and "Secure" in r.getheader("Set-Cookie")
    finally:
        tls_door.stop()


def _ws(port, origin=None, cookie=TOKEN):
    headers = {"Cookie": f"{COOKIE}={cookie}"} if cookie else {}
    return websockets.sync.client.connect(
        f"ws://127.0.0.1:{port}/",
        subprotocols=[f"viser-v{viser.__version__}"],
        additional_headers=headers,
        origin=origin,
        open_timeout=5,
    )


def test_websocket_upgrades_from_another_origin_are_refused(door):
    with pytest.raises(websockets.exceptions.InvalidStatus) as e:
        _ws(door.port, origin="http://evil.example")
    assert e.value.response.status_code == 403 and door.cross_origin == 1
    with _ws(door.port, origin=f"http://127.0.0.1:{door.port}") as ws:  # the page's own
        assert ws.recv(timeout=5)
    with _ws(door.port) as ws:  # no Origin: not a browser page
        assert ws.recv(timeout=5)


def _certificate(tmp_path):
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1",
         "-subj", "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1",
         "-keyout", str(key), "-out", str(cert)],
        check=True, capture_output=True,
    )  # fmt: skip
    return str(cert), str(key)


def _client_context(cert: str) -> ssl.SSLContext:
    ctx = ssl.create_default_context(cafile=cert)
    return ctx


async def _wss_first_message(port: int, context: ssl.SSLContext) -> tuple[str, bytes]:
    """One WSS upgrade through the door and viser's first message. The asyncio client,
    not the sync one: the sync client reads its TLS socket in a thread while the caller
    writes, and Python's SSL sockets are not safe for that (under load about one upgrade
    in twelve was lost, never reaching the door)."""
    async with websockets.asyncio.client.connect(
        f"wss://127.0.0.1:{port}/",
        subprotocols=[f"viser-v{viser.__version__}"],
        open_timeout=5,
        ssl=context,
    ) as ws:
        return ws.subprotocol, await asyncio.wait_for(ws.recv(), 5)


def test_tls_on_the_front_door_https_and_wss_and_no_plain_http(inner, tmp_path):
    cert, key = _certificate(tmp_path)
    d = TokenDoor(None, "127.0.0.1", 0, inner.get_port(), tls_context(cert, key))
    try:
        assert d.scheme == "https"
        r, body = _get(d.port, "/", context=_client_context(cert))
        assert r.status == 200 and body.lstrip().lower().startswith(b"<!doctype html>")
        subprotocol, first = asyncio.run(_wss_first_message(d.port, _client_context(cert)))
        assert subprotocol == f"viser-v{viser.__version__}" and first
        with socket.create_connection(("127.0.0.1", d.port), timeout=5) as s:
            s.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n")  # plain HTTP on the TLS port
            s.settimeout(5)
            assert not s.recv(100).startswith(b"HTTP/1.1 200")
    finally:
        d.stop()


def _listening_address(port: int) -> str:
    """The local address a TCP port listens on, from /proc/net/tcp (hex, little-endian)."""
    for line in open("/proc/net/tcp").read().splitlines()[1:]:
        local, state = line.split()[1], line.split()[3]
        addr, p = local.split(":")
        if int(p, 16) == port and state == "0A":
            return socket.inet_ntoa(bytes.fromhex(addr)[::-1])
    raise AssertionError(f"nothing listens on {port}")


def test_vipers_private_port_is_on_loopback_only_behind_the_console_door():
    from app.web.page import Page

    page = Page("omniteleop", "127.0.0.2", 0, loopback_only=False, door=True, door_token=TOKEN)
    try:
        assert _listening_address(page.server.get_port()) == "127.0.0.1"
        assert _listening_address(page.door.port) == "127.0.0.2"
    finally:
        page.stop()


def test_slow_and_many_clients_do_not_starve_the_operator(door):
    idle = []
    try:
        for _ in range(MAX_PER_ADDRESS):  # slow clients: connected, saying nothing
            idle.append(socket.create_connection(("127.0.0.1", door.port), timeout=5))
        time.sleep(0.3)
        with socket.create_connection(("127.0.0.1", door.port), timeout=5) as s:
            assert s.recv(100).startswith(b"HTTP/1.1 503")  # that address's share is used
        assert door.limited >= 1
        # the operator on another address still gets in
        c = socket.create_connection(
            ("127.0.0.1", door.port), timeout=5, source_address=("127.0.0.2", 0)
        )
        c.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n\r\n")
        assert c.recv(100).startswith(b"HTTP/1.1 401")
        c.close()
    finally:
        for s in idle:
            s.close()


def test_huge_heads_and_bad_websocket_keys_are_refused(door):
    with socket.create_connection(("127.0.0.1", door.port), timeout=5) as s:
        s.sendall(b"GET / HTTP/1.1\r\nX-Big: " + b"a" * 40000 + b"\r\n\r\n")
        assert s.recv(100).startswith(b"HTTP/1.1 400")
    bad_key = (
        b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
        b"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Key: not-base64!\r\n"
        + f"Cookie: {COOKIE}={TOKEN}\r\n\r\n".encode()
    )
    with socket.create_connection(("127.0.0.1", door.port), timeout=5) as s:
        s.sendall(bad_key)  # through the door (the right cookie): viser itself refuses it
        answer = s.recv(200)
        assert answer.startswith(b"HTTP/1.1 4"), answer  # refused, not merely not upgraded


@settings(
    max_examples=80,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(
    st.one_of(
        st.binary(max_size=400),
        st.builds(
            lambda m, t, h: f"{m} {t} HTTP/1.1\r\n{h}\r\n\r\n".encode("latin-1", "replace"),
            st.text(max_size=10),
            st.text(max_size=40),
            st.text(max_size=80),
        ),
    )
)
def test_any_request_head_gets_an_answer_and_the_door_stays_up(door, head):
    with socket.create_connection(("127.0.0.1", door.port), timeout=5) as s:
        s.sendall(head + b"\r\n\r\n")
        s.settimeout(12)
        try:
            answer = s.recv(64)
        except (ConnectionResetError, TimeoutError):
            answer = b"reset"
    assert answer.startswith(b"HTTP/1.1 ") or answer in (b"", b"reset"), answer
    r, _ = _get(door.port, "/")  # still serving
    assert r.status == 401


def test_no_token_in_recordings(tmp_path):
    from mcap.reader import make_reader

    from app.recording.recorder import SessionRecorder
    from app.session.intents import TakeControl
    from app.session.session import Session
    from drivers import open_vehicle

    path = tmp_path / "s.mcap"
    with open_vehicle("sim://skid-steer") as v:
        session = Session(v, v.camera, control=ControlGate(token=TOKEN))
        session.recorder = SessionRecorder(path)
        session.step()
        session.post(TakeControl("page-1", TOKEN))
        session.inbox.put(TakeControl("page-2", TOKEN))  # recorded when the loop takes it
        session.step()
        session.recorder.close()
    data = path.read_bytes()
    assert TOKEN.encode() not in data
    with path.open("rb") as f:
        topics = [ch.topic for _, ch, _ in make_reader(f).iter_messages()]
    assert "/intent" in topics


def test_a_head_dribbled_slower_than_the_timeout_is_dropped(door, monkeypatch):
    monkeypatch.setattr(door_mod, "HEAD_TIMEOUT_S", 0.5)
    before = door.malformed
    with socket.create_connection(("127.0.0.1", door.port), timeout=5) as s:
        s.sendall(b"GET / HTTP/1.1\r\n")  # and then nothing: a slowloris
        t0 = time.monotonic()
        assert s.recv(100).startswith(b"HTTP/1.1 400")
        assert s.recv(100) == b""  # closed after the answer
        assert time.monotonic() - t0 < 3.0
    assert door.malformed == before + 1
    r, _ = _get(door.port, "/")
    assert r.status == 401  # the door serves on


def test_connections_are_capped_overall_and_freed_when_they_close(door, monkeypatch):
    monkeypatch.setattr(door_mod, "MAX_CONNECTIONS", 6)
    idle = []
    try:
        for i in range(6):  # six addresses, one idle connection each: under their shares
            idle.append(
                socket.create_connection(
                    ("127.0.0.1", door.port), timeout=5, source_address=(f"127.0.0.{10 + i}", 0)
                )
            )
        assert wait_for(lambda: door.open_connections == 6, 3)
        with socket.create_connection(
            ("127.0.0.1", door.port), timeout=5, source_address=("127.0.0.99", 0)
        ) as s:
            assert s.recv(100).startswith(b"HTTP/1.1 503")  # everyone's share is used
    finally:
        for s in idle:
            s.close()
    assert wait_for(lambda: door.open_connections == 0, 3)
    r, _ = _get(door.port, "/")
    assert r.status == 401
