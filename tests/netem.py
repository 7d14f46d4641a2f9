"""A TCP proxy that makes a bad network between two processes on 127.0.0.1 (the kernel's
netem is not available here): a one-way delay, losses, and partitions.

TCP never shows a lost packet to the application; it shows the retransmission's delay,
in order (head-of-line blocking). So a "lost" chunk here is held for `rto_s` more, and
everything after it waits behind it. A partition holds every byte both ways and lets
nothing through, not even a close; a connection that either end closes during it is
dropped with what it held, as a dead TCP connection would be; new connections wait for
the partition's end.
"""

from __future__ import annotations

import random
import socket
import threading
import time
from collections import deque


class TcpProxy:
    """127.0.0.1:`port` -> 127.0.0.1:`target_port`, with `delay_s` each way and a share
    `loss` of chunks held `rto_s` longer."""

    def __init__(
        self,
        target_port: int,
        delay_s: float = 0.0,
        loss: float = 0.0,
        rto_s: float = 0.2,
        seed: int = 0,
    ) -> None:
        self.target_port = target_port
        self.delay_s, self.loss, self.rto_s = delay_s, loss, rto_s
        self._rng = random.Random(seed)
        self._rng_lock = threading.Lock()
        self._partition_until = 0.0
        self._stop = threading.Event()
        self.bytes = {"up": 0, "down": 0}
        self.connections = 0
        self._lsock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._lsock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._lsock.bind(("127.0.0.1", 0))
        self._lsock.listen(16)
        self._lsock.settimeout(0.2)
        self.port = self._lsock.getsockname()[1]
        self._socks: list[socket.socket] = []
        threading.Thread(target=self._accept, name="netem-accept", daemon=True).start()

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def partition(self, seconds: float) -> None:
        """From now, for `seconds`: nothing passes either way."""
        self._partition_until = time.monotonic() + seconds

    def partitioned(self) -> bool:
        return time.monotonic() < self._partition_until

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                client, _ = self._lsock.accept()
            except (TimeoutError, OSError):
                continue
            threading.Thread(target=self._serve, args=(client,), daemon=True).start()

    def _serve(self, client: socket.socket) -> None:
        while self.partitioned() and not self._stop.is_set():
            time.sleep(0.05)  # a partition: the connection does not get through yet
        try:
            server = socket.create_connection(("127.0.0.1", self.target_port), timeout=5)
        except OSError:
            client.close()
            return
        self.connections += 1
        self._socks += [client, server]
        dead = threading.Event()
        for src, dst, name in ((client, server, "up"), (server, client, "down")):
            q: deque = deque()
            cv = threading.Condition()
            threading.Thread(target=self._read, args=(src, q, cv, dead, name), daemon=True).start()
            threading.Thread(target=self._write, args=(dst, q, cv, dead, name), daemon=True).start()

    def _due(self, now: float, last_due: float) -> float:
        with self._rng_lock:
            lost = self._rng.random() < self.loss
        due = now + self.delay_s + (self.rto_s if lost else 0.0)
        return max(due, last_due)  # in order: nothing overtakes a held chunk

    def _read(self, src, q, cv, dead, name) -> None:
        last_due = 0.0
        while not dead.is_set():
            try:
                data = src.recv(65536)
            except OSError:
                data = b""
            now = time.monotonic()
            if not data:
                if self.partitioned():
                    dead.set()  # closed during a partition: the connection is lost
                with cv:
                    q.append((max(now + self.delay_s, last_due), None))
                    cv.notify()
                return
            last_due = self._due(now, last_due)
            with cv:
                q.append((last_due, data))
                cv.notify()

    def _write(self, dst, q, cv, dead, name) -> None:
        while not dead.is_set():
            with cv:
                while not q and not dead.is_set():
                    cv.wait(0.1)
                if dead.is_set():
                    break
                due, data = q[0]
            wait = max(due, self._partition_until) - time.monotonic()
            if wait > 0:
                time.sleep(min(wait, 0.05))
                continue
            with cv:
                q.popleft()
            if data is None:
                break
            try:
                dst.sendall(data)
                self.bytes[name] += len(data)
            except OSError:
                break
        dead.set()
        for s in (dst,):
            try:
                s.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            s.close()

    def close(self) -> None:
        self._stop.set()
        self._lsock.close()
        for s in self._socks:
            try:
                s.close()
            except OSError:
                pass
