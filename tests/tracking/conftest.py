import pytest

from tests.soak_run import SOAK_TEST


@pytest.fixture(scope="package", autouse=True)
def _soak_beside_the_tracking_tests(request):
    """When the soak is in the run, its process starts with these tests (see SoakProcess)."""
    if any(i.nodeid.startswith(SOAK_TEST) for i in request.session.items):
        request.getfixturevalue("soak_process")
