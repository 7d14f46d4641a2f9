"""The console's front door: the public address, with viser on a private 127.0.0.1 port
behind it. Every connection's first request is read and checked before a byte goes
through; accepted connections are then piped both ways unchanged.

- Watching behind the token (--watch-token): viser sends its scene to every page that
  connects, so a page that may not watch must not connect at all. The token comes once
  in the URL (/?token=..., answered with a redirect that sets an HttpOnly,
  SameSite=Strict cookie, Secure over TLS, and takes the token out of the address bar),
  then in that cookie, which the browser also sends with the page's WebSocket upgrade.
  Without it a page gets a form asking for the token and an upgrade gets 403.
- WebSocket upgrades must come from the console's own origin (a page elsewhere in the
  operator's browser may not drive the console): another Origin gets 403.
- Wrong tokens are compared in constant time, logged (never the token itself) and
  rate-limited per address: after MAX_WRONG within WRONG_WINDOW_S, 429 for COOL_OFF_S.
- Malformed or oversized request heads get 400; a head that does not arrive within
  HEAD_TIMEOUT_S is dropped; connections are capped overall and per address, so slow or
  many clients cannot starve the operator's page.
- TLS (--tls-cert, --tls-key): the door speaks HTTPS and WSS; viser behind it stays on
  loopback.
"""

from __future__ import annotations

import asyncio
import hmac
import html
import logging
import ssl
import threading
import time
from collections import defaultdict, deque
from dataclasses import dataclass
from urllib.parse import parse_qsl, urlencode, urlsplit

COOKIE = "omniteleop_token"
MAX_HEAD_BYTES = 16 * 1024
HEAD_TIMEOUT_S = 10.0
MAX_WRONG = 5  # wrong tokens from one address within WRONG_WINDOW_S, then a cool-off
WRONG_WINDOW_S = 60.0
COOL_OFF_S = 30.0
MAX_CONNECTIONS = 256
MAX_PER_ADDRESS = 64
STOP_TIMEOUT_S = 2.0  # stop() waits this long for live connections to close
log = logging.getLogger("omniteleop.door")

FORM = """<!doctype html><html><head><meta charset="utf-8"><title>omniteleop</title></head>
<body style="font-family: sans-serif; margin: 3em">
<h2>omniteleop: this console needs its session token</h2>
<p>{message}</p>
<form method="get" action="/"><input name="token" type="password" autofocus size="30">
<button type="submit">Open the console</button></form></body></html>"""


@dataclass(frozen=True)
class Request:
    """The first request of a connection: what the door decides on."""

    method: str
    target: str  # the path and query as sent
    headers: dict[str, str]  # lower-case names

    @property
    def websocket(self) -> bool:
        return self.headers.get("upgrade", "").lower() == "websocket"

    def query_token(self) -> str | None:
        return dict(parse_qsl(urlsplit(self.target).query)).get("token")

    def cookie_token(self) -> str | None:
        for part in self.headers.get("cookie", "").split(";"):
            name, _, value = part.strip().partition("=")
            if name == COOKIE:
                return value
        return None

    def same_origin(self) -> bool:
        """No Origin (not a browser page), or one whose host:port is this Host."""
        origin = self.headers.get("origin")
        if origin is None:
            return True
        host = self.headers.get("host", "")
        return urlsplit(origin).netloc.lower() == host.lower() and bool(host)


def parse_head(head: bytes) -> Request:
    """An HTTP/1.1 request head (through the blank line) -> Request; ValueError if malformed."""
    lines = head.decode("latin-1").split("\r\n")
    parts = lines[0].split(" ")
    if len(parts) != 3 or not parts[2].startswith("HTTP/1.") or not parts[0].isalpha():
        raise ValueError(f"not an HTTP/1.x request line: {lines[0][:80]!r}")
    headers = {}
    for line in lines[1:]:
        if not line:
            continue
        name, sep, value = line.partition(":")
        if not sep or not name.strip():
            raise ValueError(f"malformed header line: {line[:80]!r}")
        headers[name.strip().lower()] = value.strip()
    return Request(parts[0], parts[1], headers)


def _response(status: str, headers: dict[str, str], body: bytes = b"") -> bytes:
    lines = [f"HTTP/1.1 {status}"]
    lines += [f"{k}: {v}" for k, v in {**headers, "Content-Length": str(len(body))}.items()]
    lines += ["Connection: close", "", ""]
    return "\r\n".join(lines).encode("latin-1") + body


def tls_context(cert_file: str, key_file: str) -> ssl.SSLContext:
    """A server TLS context from a certificate chain and its key (PEM files)."""
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.minimum_version = ssl.TLSVersion.TLSv1_2
    ctx.load_cert_chain(cert_file, key_file)
    return ctx


class TokenDoor:
    """Lets connections to listen_host:listen_port through to 127.0.0.1:inner_port: all
    of them when `token` is None (watching is open), else only with the token; counts
    what it refuses (`refused`, `malformed`, `limited`, `cross_origin`)."""

    def __init__(
        self,
        token: str | None,
        listen_host: str,
        listen_port: int,
        inner_port: int,
        tls: ssl.SSLContext | None = None,
        clock=time.monotonic,
    ) -> None:
        if token is not None and not token:
            raise ValueError("the door's token must not be empty")
        self.token = token
        self.inner_port = inner_port
        self.tls = tls
        self._clock = clock
        self.accepted = 0
        self.refused = 0
        self.malformed = 0
        self.limited = 0
        self.cross_origin = 0
        self.open_connections = 0
        self._per_address: dict[str, int] = defaultdict(int)
        self._wrong: dict[str, deque[float]] = defaultdict(deque)
        self._cooling: dict[str, float] = {}
        self._live: set[asyncio.Task] = set()  # connections' handlers, closed on stop()
        self._loop = asyncio.new_event_loop()
        self._server = self._loop.run_until_complete(
            asyncio.start_server(
                self._handle, listen_host, listen_port, ssl=tls, limit=MAX_HEAD_BYTES * 2
            )
        )
        self.port = self._server.sockets[0].getsockname()[1]
        self._thread = threading.Thread(target=self._loop.run_forever, name="door", daemon=True)
        self._thread.start()

    @property
    def scheme(self) -> str:
        return "https" if self.tls is not None else "http"

    def _matches(self, given: str | None) -> bool:
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())

    # ------------------------------------------------------------- wrong tokens
    def _cooling_off(self, address: str) -> bool:
        until = self._cooling.get(address)
        if until is None:
            return False
        if self._clock() >= until:
            del self._cooling[address]
            return False
        return True

    def _wrong_token(self, address: str) -> None:
        now = self._clock()
        seen = self._wrong[address]
        seen.append(now)
        while seen and seen[0] < now - WRONG_WINDOW_S:
            seen.popleft()
        log.warning(
            "wrong session token from %s (%d in %.0f s)", address, len(seen), WRONG_WINDOW_S
        )
        if len(seen) >= MAX_WRONG:
            self._cooling[address] = now + COOL_OFF_S
            seen.clear()
            log.warning("%s: too many wrong tokens, refused for %.0f s", address, COOL_OFF_S)

    # ------------------------------------------------------------- connections
    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        peer = writer.get_extra_info("peername")
        address = peer[0] if isinstance(peer, tuple) else str(peer)
        if (
            self.open_connections >= MAX_CONNECTIONS
            or self._per_address[address] >= MAX_PER_ADDRESS
        ):
            self.limited += 1
            writer.write(_response("503 Service Unavailable", {"Retry-After": "5"}))
            await self._close(writer)
            return
        self.open_connections += 1
        self._per_address[address] += 1
        task = asyncio.current_task()
        self._live.add(task)
        try:
            await self._serve(address, reader, writer)
        except asyncio.CancelledError:
            # stop(). A piped connection's ends are closed by the pipes' finally blocks,
            # one still sending its head is closed here. Not re-raised: asyncio's stream
            # callback (3.11) reports a cancelled handler as an error.
            writer.close()
        finally:
            self._live.discard(task)
            self.open_connections -= 1
            self._per_address[address] -= 1
            if not self._per_address[address]:
                del self._per_address[address]

    async def _serve(self, address: str, reader, writer) -> None:
        try:
            head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), HEAD_TIMEOUT_S)
            if len(head) > MAX_HEAD_BYTES:
                raise ValueError("request head too large")
            req = parse_head(head)
        except (
            ValueError,
            asyncio.IncompleteReadError,
            asyncio.LimitOverrunError,
            TimeoutError,
            ConnectionError,
            ssl.SSLError,
        ):
            self.malformed += 1
            writer.write(_response("400 Bad Request", {}))
            await self._close(writer)
            return
        if req.websocket and not req.same_origin():
            self.cross_origin += 1
            log.warning(
                "WebSocket upgrade from another origin refused: %s", req.headers.get("origin")
            )
            writer.write(_response("403 Forbidden", {}))
            await self._close(writer)
            return
        if self.token is None or self._matches(req.cookie_token()):
            await self._pass(head, reader, writer)
            return
        if self._cooling_off(address):
            self.limited += 1
            writer.write(_response("429 Too Many Requests", {"Retry-After": str(int(COOL_OFF_S))}))
            await self._close(writer)
            return
        given = req.query_token()
        if not req.websocket and self._matches(given):
            # once in the URL: into a cookie, and out of the address bar
            url = urlsplit(req.target)
            rest = urlencode([(k, v) for k, v in parse_qsl(url.query) if k != "token"])
            secure = "; Secure" if self.tls is not None else ""
            cookie = f"{COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/{secure}"
            location = (url.path or "/") + (f"?{rest}" if rest else "")
            writer.write(_response("303 See Other", {"Location": location, "Set-Cookie": cookie}))
            await self._close(writer)
            return
        self.refused += 1
        if given is not None:  # an attempt (a stale cookie is not one: it gets the form)
            self._wrong_token(address)
        if req.websocket:
            writer.write(_response("403 Forbidden", {}))
        else:
            message = "Wrong token." if given is not None else "Enter it to watch."
            body = FORM.format(message=html.escape(message)).encode()
            headers = {"Content-Type": "text/html; charset=utf-8", "Cache-Control": "no-store"}
            writer.write(_response("401 Unauthorized", headers, body))
        await self._close(writer)

    async def _pass(self, head: bytes, reader, writer) -> None:
        try:
            up_reader, up_writer = await asyncio.open_connection("127.0.0.1", self.inner_port)
        except OSError:
            writer.write(_response("502 Bad Gateway", {}))
            await self._close(writer)
            return
        self.accepted += 1
        up_writer.write(head)
        await asyncio.gather(self._pipe(reader, up_writer), self._pipe(up_reader, writer))

    @staticmethod
    async def _pipe(src: asyncio.StreamReader, dst: asyncio.StreamWriter) -> None:
        try:
            while data := await src.read(1 << 16):
                dst.write(data)
                await dst.drain()
        except (ConnectionError, OSError, ssl.SSLError):
            pass
        finally:
            await TokenDoor._close(dst)

    @staticmethod
    async def _close(writer: asyncio.StreamWriter) -> None:
        try:
            await writer.drain()
            writer.close()
            await writer.wait_closed()
        except (ConnectionError, OSError, ssl.SSLError):
            pass

    def stop(self) -> None:
        """Stops listening and closes every live connection (each pipe's finally closes
        both ends), so no page is left on a socket that nothing serves any more."""

        async def shut() -> None:
            self._server.close()
            live = set(self._live)
            for task in live:
                task.cancel()
            if live:
                await asyncio.wait(live, timeout=STOP_TIMEOUT_S)
            await self._server.wait_closed()

        if self._loop.is_running():
            asyncio.run_coroutine_threadsafe(shut(), self._loop).result(timeout=STOP_TIMEOUT_S + 3)
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=5)
