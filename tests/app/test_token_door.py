"""The front door that puts watching behind the session token, with a real viser server
behind it: plain HTTP and a real WebSocket handshake through it, with and without."""

import http.client
import socket
import time

import pytest
import viser
import websockets.exceptions
import websockets.sync.client

from app.web.token_door import COOKIE, TokenDoor, parse_head

TOKEN = "s3cret-token-xyz"


@pytest.fixture(scope="module")
def door():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    d = TokenDoor(TOKEN, "127.0.0.1", 0, server.get_port())
    yield d
    d.stop()
    server.stop()


def _get(door, target, cookie=None):
    c = http.client.HTTPConnection("127.0.0.1", door.port, timeout=5)
    c.request("GET", target, headers={"Cookie": f"{COOKIE}={cookie}"} if cookie else {})
    r = c.getresponse()
    body = r.read()
    c.close()
    return r, body


def test_a_page_without_the_token_gets_the_form_and_nothing_else(door):
    before = door.refused
    r, body = _get(door, "/")
    assert r.status == 401 and b"session token" in body and b"viser" not in body.lower()
    r, body = _get(door, "/?token=wrong")
    assert r.status == 401 and b"Wrong token" in body
    r, _ = _get(door, "/", cookie="wrong")
    assert r.status == 401
    assert door.refused == before + 3


def test_the_token_in_the_url_becomes_a_cookie_and_leaves_the_address_bar(door):
    r, _ = _get(door, f"/?token={TOKEN}&fixedDpr=1")
    assert r.status == 303
    assert r.getheader("Location") == "/?fixedDpr=1"
    cookie = r.getheader("Set-Cookie")
    assert cookie.startswith(f"{COOKIE}={TOKEN};") and "HttpOnly" in cookie
    r, body = _get(door, "/?fixedDpr=1", cookie=TOKEN)
    assert r.status == 200 and body.lstrip().lower().startswith(b"<!doctype html>")


def _ws(door, cookie=None):
    headers = {"Cookie": f"{COOKIE}={cookie}"} if cookie else None
    return websockets.sync.client.connect(
        f"ws://127.0.0.1:{door.port}/",
        subprotocols=[f"viser-v{viser.__version__}"],
        additional_headers=headers,
        open_timeout=5,
    )


def test_the_websocket_needs_the_cookie(door):
    with pytest.raises(websockets.exceptions.InvalidStatus) as e:
        _ws(door)
    assert e.value.response.status_code == 403
    with pytest.raises(websockets.exceptions.InvalidStatus):
        _ws(door, cookie="wrong")
    with _ws(door, cookie=TOKEN) as ws:  # viser itself answers, through the door
        assert ws.subprotocol == f"viser-v{viser.__version__}"
        assert ws.recv(timeout=5)  # the scene's first messages


def test_garbage_is_answered_400_and_counted(door):
    before = door.malformed
    with socket.create_connection(("127.0.0.1", door.port), timeout=5) as s:
        s.sendall(b"\x00\xff garbage \r\n\r\n")
        assert s.recv(100).startswith(b"HTTP/1.1 400")
    assert door.malformed == before + 1


def test_request_heads_parse_or_are_refused():
    r = parse_head(
        b"GET /a?token=x HTTP/1.1\r\nUpgrade: WebSocket\r\nCookie: a=1; omniteleop_token=t\r\n\r\n"
    )
    assert r.websocket and r.query_token() == "x" and r.cookie_token() == "t"
    for bad in (b"GET /\r\n\r\n", b"GET / HTTP/1.1\r\nno colon here\r\n\r\n", b"\r\n\r\n"):
        with pytest.raises(ValueError):
            parse_head(bad)


def test_stopping_the_door_closes_every_live_connection():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    d = TokenDoor(None, "127.0.0.1", 0, server.get_port())
    try:
        ws = websockets.sync.client.connect(
            f"ws://127.0.0.1:{d.port}/",
            subprotocols=[f"viser-v{viser.__version__}"],
            open_timeout=5,
        )
        assert ws.recv(timeout=5)  # piped through to viser
        half = socket.create_connection(("127.0.0.1", d.port), timeout=5)
        half.sendall(b"GET / HTTP/1.1\r\n")  # a head still on its way
        time.sleep(0.2)
        d.stop()
        with pytest.raises(websockets.exceptions.ConnectionClosed):
            while True:
                ws.recv(timeout=3)  # viser's messages up to the stop, then closed
        assert half.recv(100) == b""  # closed, not left hanging
        half.close()
        assert not d._live
    finally:
        d.stop()
        server.stop()
