import os

import pytest

from deltaservo.sim.cosim.build import SIMULATORS, default_cache_dir

#: the simulator of the co-simulation tests: Icarus unless DELTASERVO_COSIM_SIM says otherwise
SIM_ENV = "DELTASERVO_COSIM_SIM"


@pytest.fixture(scope="session")
def cosim_cache():
    """Builds are cached per parameter set and serialised by a file lock (shared by processes)."""
    return default_cache_dir()


@pytest.fixture(scope="session")
def cosim_sim():
    """``$DELTASERVO_COSIM_SIM`` (``icarus`` or ``verilator``), default ``icarus``."""
    sim = os.environ.get(SIM_ENV, "icarus")
    if sim not in SIMULATORS:
        raise pytest.UsageError(f"{SIM_ENV} must be one of {', '.join(SIMULATORS)}, not {sim!r}")
    return sim
