import pytest

from deltaservo.sim.cosim.build import default_cache_dir


@pytest.fixture(scope="session")
def cosim_cache():
    """Builds are cached per parameter set and serialised by a file lock (shared by processes)."""
    return default_cache_dir()
