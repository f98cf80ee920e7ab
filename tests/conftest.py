"""Every test run keeps its caches to itself: ``SCTEST_CACHE`` points into the run's temporary directory."""

import pytest


@pytest.fixture(scope="session", autouse=True)
def private_cache(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SCTEST_CACHE", str(tmp_path_factory.mktemp("sctest-cache")))
        yield
