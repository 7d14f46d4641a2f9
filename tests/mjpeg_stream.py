"""A motion-JPEG camera over HTTP (multipart/x-mixed-replace, as IP cameras serve it) that
goes silent after a number of frames, its connection held open as a hung camera's is."""

from __future__ import annotations

import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import cv2
import numpy as np


class SilentMjpegStream:
    """Serves `frames` (grey or BGR images) at fps_hz, then nothing after `cut_after`
    frames until closed. A context manager; `url` is the stream's address."""

    def __init__(self, frames: list[np.ndarray], cut_after: int, fps_hz: float = 15.0) -> None:
        jpgs = [cv2.imencode(".jpg", f)[1].tobytes() for f in frames]
        hang = self._hang = threading.Event()

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802 - the http.server API
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.end_headers()
                for k, jpg in enumerate(jpgs):
                    if k == cut_after:
                        hang.wait(30)  # silent, not closed
                        return
                    head = b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n"
                    try:
                        self.wfile.write(head % len(jpg) + jpg + b"\r\n")
                    except OSError:
                        return
                    time.sleep(1 / fps_hz)

            def log_message(self, *args):
                pass

        self._server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        threading.Thread(target=self._server.serve_forever, daemon=True).start()
        self.url = f"http://127.0.0.1:{self._server.server_port}/camera.mjpg"

    def close(self) -> None:
        self._hang.set()
        self._server.shutdown()
        self._server.server_close()

    def __enter__(self) -> SilentMjpegStream:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
