"""The page every room serves: a viser server bound where the room allows it, the theme,
notifications, the URL to print; optionally behind the token's front door.

Rooms that move nothing beyond a bounded nudge (the pose and monitor rooms) bind the
loopback interface only; the console may listen elsewhere when control needs the
session token (app/session/control.py). Behind the front door (app/web/token_door.py:
the console's always), viser listens on a private 127.0.0.1 port and the door on the
public address: it checks the WebSocket's origin, caps connections, speaks TLS when
given a certificate, and with a door token lets only pages that have it watch.
"""

from __future__ import annotations

import ssl

import viser

from app.session.control import is_loopback_only
from app.web.token_door import TokenDoor
from tracking.errors import ConfigError


class Page:
    """A room's viser server: `server`, `url`, `door` (or None), `tell`, `stop`."""

    def __init__(
        self,
        title: str,
        host: str = "127.0.0.1",
        port: int = 8080,
        loopback_only: bool = True,
        door: bool = False,
        door_token: str | None = None,
        tls: ssl.SSLContext | None = None,
        control_width: str | None = None,
    ) -> None:
        if loopback_only and not is_loopback_only(host):
            raise ConfigError(f"the {title} binds the loopback interface only, not {host}")
        self.title = title
        self.door: TokenDoor | None = None
        if door or door_token is not None or tls is not None:
            # viser on a private loopback port, behind the door
            self.server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
            try:
                self.door = TokenDoor(door_token, host, port, self.server.get_port(), tls)
            except OSError as exc:
                self.server.stop()
                raise ConfigError(f"cannot listen on {host}:{port}: {exc}") from exc
            self.url = f"{self.door.scheme}://{host}:{self.door.port}/"
        else:
            self.server = viser.ViserServer(host=host, port=port, verbose=False)
            self.url = f"http://{host}:{self.server.get_port()}/"
        theme = {"show_logo": False, "show_share_button": False}
        if control_width is not None:
            theme["control_width"] = control_width
        self.server.gui.configure_theme(**theme)

    def tell(self, text: str, client=None, seconds: float = 4.0) -> str:
        """A notification on one page (client) or on every page; returns the text."""
        clients = [client] if client is not None else self.server.get_clients().values()
        for c in clients:
            c.add_notification(self.title, text, auto_close_seconds=seconds)
        return text

    def stop(self) -> None:
        if self.door is not None:
            self.door.stop()
        self.server.stop()
