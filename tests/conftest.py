"""Fixtures shared by the whole suite; helpers live in named modules (tests/sessions.py,
tests/soak_run.py, tests/browser/console.py, tests/drivers/helpers.py)."""

import pytest

from tests.soak_run import SOAK_TEST, SoakProcess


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
