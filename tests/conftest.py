import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from drivers.sim.simulation import Simulation


def poster_designation(sim: Simulation, name: str) -> np.ndarray:
    """Corner directions (TL, TR, BR, BL) of a poster as the vehicle sees it now (rad)."""
    c = sim.world.surface(name).corners()  # LL, LR, UR, UL seen from the front
    tl_tr_br_bl = np.array([c[3], c[2], c[1], c[0]])
    az, el, _ = sim.direction_of(tl_tr_br_bl)
    return np.stack([az, el], axis=-1)


def driving_session(poster: str = "poster-astronaut", steps: int = 20):
    """A loopback vehicle and session already servoing to a poster."""
    from app.session.intents import Designate
    from app.session.session import Session
    from drivers import open_vehicle

    vehicle = open_vehicle("sim://skid-steer")
    session = Session(vehicle, vehicle.camera)
    session.step()
    session.inbox.put(Designate(poster_designation(vehicle.sim, poster)))
    for _ in range(steps):
        session.step()
    assert session.sent[-1][1].forward_m_s > 0
    return vehicle, session


# ------------------------------------------------------------------ the soak, beside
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


@pytest.fixture(scope="session")
def soak_process():
    p = SoakProcess()
    yield p
    p.close()


def pytest_collection_modifyitems(config, items):
    """The soak's test runs last: its process starts with the tracking tests
    (tests/tracking/conftest.py) and is done, or nearly, by then."""
    soak = [i for i in items if i.nodeid.startswith(SOAK_TEST)]
    items[:] = [i for i in items if not i.nodeid.startswith(SOAK_TEST)] + soak
