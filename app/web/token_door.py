"""The console's front door when watching also needs the session token (--watch-token).

viser sends its scene to every page that connects, so a page that may not watch must
not connect at all. The door listens on the public address; viser listens on
127.0.0.1 on a private port behind it. Each new connection's first request is read
and checked before a byte goes through: the token comes once in the URL
(/?token=..., answered with a redirect that sets an HttpOnly cookie and takes the
token out of the address bar), then in that cookie, which the browser also sends
with the page's WebSocket upgrade. Without it a page gets a form asking for the token
and a WebSocket upgrade gets 403. Accepted connections are piped both ways unchanged.
"""

from __future__ import annotations

import asyncio
import hmac
import html
import threading
from dataclasses import dataclass
from urllib.parse import parse_qsl, urlencode, urlsplit

COOKIE = "omniteleop_token"
MAX_HEAD_BYTES = 16 * 1024
HEAD_TIMEOUT_S = 10.0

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


def parse_head(head: bytes) -> Request:
    """An HTTP/1.1 request head (through the blank line) -> Request; ValueError if malformed."""
    lines = head.decode("latin-1").split("\r\n")
    parts = lines[0].split(" ")
    if len(parts) != 3 or not parts[2].startswith("HTTP/1."):
        raise ValueError(f"not an HTTP/1.x request line: {lines[0][:80]!r}")
    headers = {}
    for line in lines[1:]:
        if not line:
            continue
        name, sep, value = line.partition(":")
        if not sep:
            raise ValueError(f"malformed header line: {line[:80]!r}")
        headers[name.strip().lower()] = value.strip()
    return Request(parts[0], parts[1], headers)


def _response(status: str, headers: dict[str, str], body: bytes = b"") -> bytes:
    lines = [f"HTTP/1.1 {status}"]
    lines += [f"{k}: {v}" for k, v in {**headers, "Content-Length": str(len(body))}.items()]
    lines += ["Connection: close", "", ""]
    return "\r\n".join(lines).encode("latin-1") + body


class TokenDoor:
    """Lets connections to listen_host:listen_port through to 127.0.0.1:inner_port only
    with the session token; counts what it refuses."""

    def __init__(self, token: str, listen_host: str, listen_port: int, inner_port: int) -> None:
        if not token:
            raise ValueError("the door needs a token")
        self.token = token
        self.inner_port = inner_port
        self.accepted = 0
        self.refused = 0
        self.malformed = 0
        self._loop = asyncio.new_event_loop()
        self._server = self._loop.run_until_complete(
            asyncio.start_server(self._handle, listen_host, listen_port)
        )
        self.port = self._server.sockets[0].getsockname()[1]
        self._thread = threading.Thread(target=self._loop.run_forever, name="door", daemon=True)
        self._thread.start()

    def _matches(self, given: str | None) -> bool:
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        try:
            head = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), HEAD_TIMEOUT_S)
            if len(head) > MAX_HEAD_BYTES:
                raise ValueError("request head too large")
            req = parse_head(head)
        except (ValueError, asyncio.IncompleteReadError, asyncio.LimitOverrunError, TimeoutError):
            self.malformed += 1
            writer.write(_response("400 Bad Request", {}))
            await self._close(writer)
            return
        if self._matches(req.cookie_token()):
            await self._pass(head, reader, writer)
            return
        if not req.websocket and self._matches(req.query_token()):
            # once in the URL: into a cookie, and out of the address bar
            url = urlsplit(req.target)
            rest = urlencode([(k, v) for k, v in parse_qsl(url.query) if k != "token"])
            cookie = f"{COOKIE}={self.token}; HttpOnly; SameSite=Strict; Path=/"
            location = (url.path or "/") + (f"?{rest}" if rest else "")
            writer.write(_response("303 See Other", {"Location": location, "Set-Cookie": cookie}))
            await self._close(writer)
            return
        self.refused += 1
        if req.websocket:
            writer.write(_response("403 Forbidden", {}))
        else:
            message = "Wrong token." if req.query_token() is not None else "Enter it to watch."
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
        except (ConnectionError, OSError):
            pass
        finally:
            await TokenDoor._close(dst)

    @staticmethod
    async def _close(writer: asyncio.StreamWriter) -> None:
        try:
            await writer.drain()
            writer.close()
            await writer.wait_closed()
        except (ConnectionError, OSError):
            pass

    def stop(self) -> None:
        async def shut() -> None:
            self._server.close()
            await self._server.wait_closed()

        if self._loop.is_running():
            asyncio.run_coroutine_threadsafe(shut(), self._loop).result(timeout=5)
            self._loop.call_soon_threadsafe(self._loop.stop)
            self._thread.join(timeout=5)
