"""The end of a room's worker threads (a page's drawing loop, an agent's publisher).

A daemon thread still running when the interpreter exits is stopped wherever it is. One
inside OpenCV then aborts the whole process: OpenCV's bindings catch the thread's forced
unwind ("FATAL: exception not rethrown", exit -6), and a page's loop is in OpenCV for
every JPEG it draws. Under load one cycle can take seconds, so the wait is long. A worker
still running after it is reported; it is not waited for forever.
"""

from __future__ import annotations

import sys
import threading
import time

WORKER_STOP_TIMEOUT_S = 10.0


def join_workers(*threads: threading.Thread, timeout_s: float = WORKER_STOP_TIMEOUT_S) -> list[str]:
    """Wait, up to timeout_s in all, for threads already asked to stop to end their
    cycle; the names of any still running (also printed on stderr)."""
    deadline = time.monotonic() + timeout_s
    late: list[str] = []
    for t in threads:
        if t.is_alive():
            t.join(max(0.0, deadline - time.monotonic()))
        if t.is_alive():
            late.append(t.name)
    if late:
        print(
            f"omniteleop: still running {timeout_s:g} s after their stop: {', '.join(late)}",
            file=sys.stderr,
            flush=True,
        )
    return late
