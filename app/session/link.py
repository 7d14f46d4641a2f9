"""The one door between a session and its UI: the UI reads snapshots, posts intents, and
gets the images to show through a SessionLink, never the session's live objects.

`LocalLink` is the session in the same process (`omniteleop run`): snapshots as the
loop publishes them, intents straight to `Session.post`, the panorama and the tracker's
view rendered from the snapshot's frame by lookup tables built here. The fleet's link
(app/fleet/) serves the same interface over Eclipse Zenoh, with the agent's JPEGs.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Protocol

import numpy as np

from app.session.snapshot import SessionInfo, Snapshot
from tracking.views import Panorama, ViewLUT, VirtualView

DEFAULT_VIEW = VirtualView(0.0, 0.0)  # the view shown before anything is tracked
VIEW_CACHE = 16  # lookup tables of views kept (the bank has 48; a drive visits a few)


class SessionLink(Protocol):
    """What a UI may use of a session."""

    info: SessionInfo
    panorama: Panorama  # the panorama's geometry: pixel <-> direction
    gated: bool  # the session has a control gate (a console needs one)
    control_token_required: bool  # taking control needs the session token

    def snapshot(self) -> Snapshot | None:
        """The latest snapshot (None before the first cycle)."""
        ...

    def post(self, intent) -> None:
        """An operator's intent (app/session/intents.py); the E-stop first of all."""
        ...

    def pictures(self, snap: Snapshot) -> tuple[np.ndarray, np.ndarray, VirtualView]:
        """(panorama, view, the view's VirtualView) of a snapshot, grey or BGR uint8."""
        ...

    def raw(self, snap: Snapshot) -> np.ndarray | None:
        """The raw camera image of a snapshot, when the link has it."""
        ...

    def status_line(self) -> str | None:
        """The link's own health for the operator (None in one process)."""
        ...


class LocalLink:
    """A session in this process."""

    def __init__(self, session, panorama_width: int = 1024) -> None:
        self._session = session
        self.info: SessionInfo = session.info
        self.panorama = Panorama(self.info.camera, panorama_width)
        self._luts: OrderedDict[VirtualView, ViewLUT] = OrderedDict()
        self._pano_buf: np.ndarray | None = None

    @property
    def control_token_required(self) -> bool:
        gate = self._session.control
        return gate is not None and gate.token is not None

    @property
    def gated(self) -> bool:
        return self._session.control is not None

    def snapshot(self) -> Snapshot | None:
        return self._session.snapshot

    def post(self, intent) -> None:
        self._session.post(intent)

    def lut(self, view: VirtualView) -> ViewLUT:
        """The lookup table of a view (built once, a few kept)."""
        lut = self._luts.get(view)
        if lut is None:
            lut = ViewLUT.build(self.info.camera, view)
            self._luts[view] = lut
            if len(self._luts) > VIEW_CACHE:
                self._luts.popitem(last=False)
        else:
            self._luts.move_to_end(view)
        return lut

    def pictures(self, snap: Snapshot) -> tuple[np.ndarray, np.ndarray, VirtualView]:
        view = snap.view or DEFAULT_VIEW
        image = snap.frame.picture
        return self.panorama.render(image), self.lut(view).render(image), view

    def raw(self, snap: Snapshot) -> np.ndarray | None:
        return snap.frame.picture

    def status_line(self) -> str | None:
        return None
