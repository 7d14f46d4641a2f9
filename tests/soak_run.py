"""The two-minute soak (tests/bench/soak.py) in a process of its own, beside the tracking
tests: started by tests/tracking/conftest.py when the soak's test is in the run, read by
tests/app/test_soak.py (marked `soak`: `pytest -m "not soak"` leaves it out)."""

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import scipy.linalg  # noqa: F401 (its OpenBLAS loaded, for threadpool_limits to reach it)
from threadpoolctl import threadpool_limits

SOAK_TEST = "tests/app/test_soak.py"
SOAK_MINUTES = 2.0
# the camera at 10 Hz, not the scenario's 15: the simulator renders on the loop's thread,
# and on a slow host its render alone took 22-68 % of a core at 15 Hz (by where the
# vehicle was), so the share of frames cycled measured the host. The console's own CPU
# is printed apart from the simulator's (tests/bench/soak.py); `make soak` runs at 15 Hz
SOAK_RATE_HZ = 10.0


# a process on one core runs its thread pools with one thread: OpenBLAS's threads wait
# for each other spinning, and two of them on one core made an SVD 70 times slower (the
# calibration tests took 138 s rather than 6 s)
ONE_THREAD_ENV = {
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "OPENCV_FOR_THREADS_NUM": "1",
}


def _pin_this_process(cpus: set[int]) -> None:
    """Every thread of this process (OpenCV's and OpenBLAS's pools included) on cpus."""
    for tid in os.listdir("/proc/self/task"):
        try:
            os.sched_setaffinity(int(tid), cpus)
        except OSError:  # (a thread that ended meanwhile)
            pass


class SoakProcess:
    """The two-minute soak (tests/bench/soak.py) in a process of its own: it needs one core
    for two minutes of wall clock, and the tracking tests (CPU work no clock judges) use
    the other core meanwhile. Started once; its test reads the figures."""

    def __init__(self) -> None:
        self._dir = tempfile.TemporaryDirectory()
        self._json = Path(self._dir.name) / "soak.json"
        self._log = open(Path(self._dir.name) / "soak.log", "w+")  # noqa: SIM115 (held open)
        # a core each, as said above: the tests' OpenCV and OpenBLAS pools otherwise spread
        # over both, and the soak (which renders the simulator on its loop's thread) missed
        # 9-12 % of its cycles in a slow spell of the machine
        cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
        self._cpus_before = set(cpus)
        soak_cpu = {cpus[-1]} if len(cpus) >= 2 else None
        env = dict(os.environ, **ONE_THREAD_ENV) if soak_cpu is not None else None
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tests.bench.soak",
                "--minutes",
                str(SOAK_MINUTES),
                "--rate-hz",
                str(SOAK_RATE_HZ),
                "--json",
                str(self._json),
            ],
            cwd=Path(__file__).resolve().parent.parent,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=env,
            preexec_fn=None if soak_cpu is None else (lambda: os.sched_setaffinity(0, soak_cpu)),
        )
        self._pools = None
        self._cv_threads = cv2.getNumThreads()
        if soak_cpu is not None:
            _pin_this_process(set(cpus[:-1]))
            # the pools no larger than the cores left (see ONE_THREAD_ENV)
            self._pools = threadpool_limits(limits=len(cpus) - 1)
            cv2.setNumThreads(len(cpus) - 1)

    def result(self) -> dict:
        """Wait for the soak to end; its figures (raises with its output if it crashed)."""
        self.proc.wait(timeout=SOAK_MINUTES * 60 + 120)
        if not self._json.exists():
            self._log.seek(0)
            raise RuntimeError(f"the soak wrote no figures:\n{self._log.read()[-3000:]}")
        return json.loads(self._json.read_text())

    def close(self) -> None:
        if self._pools is not None:
            self._pools.restore_original_limits()
            cv2.setNumThreads(self._cv_threads)
        if self._cpus_before:
            _pin_this_process(self._cpus_before)
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._log.close()
        self._dir.cleanup()
