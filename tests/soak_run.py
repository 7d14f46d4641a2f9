"""The two-minute soak (tests/bench/soak.py) in a process of its own, beside the tracking
tests: started by tests/tracking/conftest.py when the soak's test is in the run, read by
tests/app/test_soak.py (marked `soak`: `pytest -m "not soak"` leaves it out)."""

import json
import subprocess
import sys
import tempfile
from pathlib import Path

SOAK_TEST = "tests/app/test_soak.py"
SOAK_MINUTES = 2.0


class SoakProcess:
    """The two-minute soak (tests/bench/soak.py) in a process of its own: it needs one core
    for two minutes of wall clock, and the tracking tests (CPU work no clock judges) use
    the other core meanwhile. Started once; its test reads the figures."""

    def __init__(self) -> None:
        self._dir = tempfile.TemporaryDirectory()
        self._json = Path(self._dir.name) / "soak.json"
        self._log = open(Path(self._dir.name) / "soak.log", "w+")  # noqa: SIM115 (held open)
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "tests.bench.soak",
                "--minutes",
                str(SOAK_MINUTES),
                "--json",
                str(self._json),
            ],
            cwd=Path(__file__).resolve().parent.parent,
            stdout=self._log,
            stderr=subprocess.STDOUT,
        )

    def result(self) -> dict:
        """Wait for the soak to end; its figures (raises with its output if it crashed)."""
        self.proc.wait(timeout=SOAK_MINUTES * 60 + 120)
        if not self._json.exists():
            self._log.seek(0)
            raise RuntimeError(f"the soak wrote no figures:\n{self._log.read()[-3000:]}")
        return json.loads(self._json.read_text())

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._log.close()
        self._dir.cleanup()
