"""Which simulator runs which co-simulation test, and how `make test` spreads them over its workers.

Two tiers: a test marked ``cosim_long`` (a long closed-loop window, seconds of Icarus time per
simulated millisecond) runs on Verilator, every other test that takes ``cosim_sim`` (short
closed loops, faults) on Icarus, so both simulators run the same loop against the model backend.
``$DELTASERVO_COSIM_SIM`` (``icarus`` or ``verilator``) puts every tier on that simulator (the
open-loop harness tests build Icarus themselves).

xdist (``make test``: ``-n 2 --dist loadgroup``): every Verilator test is in one group, so one
worker pays the one build (under a file lock; ccache keeps the object files) while the other runs
Icarus tests; Icarus tests are not grouped, each goes to the next free worker (groups need the
shim in tests/conftest.py with pytest 9.2).
"""

import os

import pytest

from deltaservo.sim.cosim.build import SIMULATORS, default_cache_dir

#: forces one simulator for every co-simulation test
SIM_ENV = "DELTASERVO_COSIM_SIM"
#: the simulator of each tier when ``$DELTASERVO_COSIM_SIM`` is unset
TIER_SIMULATOR = {"long": "verilator", "short": "icarus"}
#: the xdist group of the tests run on Verilator (one build, then a few seconds per test)
VERILATOR_GROUP = "cosim-verilator"


def pytest_configure(config):
    config.addinivalue_line(
        "markers",
        "cosim_long: a long co-simulation window, run on Verilator unless "
        f"${SIM_ENV} names another simulator (tests/cosim/conftest.py)",
    )


def forced_simulator():
    """``$DELTASERVO_COSIM_SIM`` if set and not empty (checked), else None."""
    sim = os.environ.get(SIM_ENV) or None  # set but empty: unset
    if sim is not None and sim not in SIMULATORS:
        raise pytest.UsageError(f"{SIM_ENV} must be one of {', '.join(SIMULATORS)}, not {sim!r}")
    return sim


def simulator_of(item):
    """The simulator ``item`` runs on: the forced one, else its tier's (a ``cosim_long`` mark on
    the function or on one of its parameters makes it long)."""
    tier = "long" if item.get_closest_marker("cosim_long") else "short"
    return forced_simulator() or TIER_SIMULATOR[tier]


@pytest.hookimpl(tryfirst=True)  # before xdist reads the groups into the node ids
def pytest_collection_modifyitems(config, items):
    for item in items:
        if "cosim_sim" in getattr(item, "fixturenames", ()) and simulator_of(item) == "verilator":
            item.add_marker(pytest.mark.xdist_group(VERILATOR_GROUP))


@pytest.fixture
def cosim_sim(request):
    """The simulator of this test (:func:`simulator_of`)."""
    return simulator_of(request.node)


@pytest.fixture(scope="session")
def cosim_cache():
    """Builds are cached per parameter set and serialised by a file lock (shared by processes)."""
    return default_cache_dir()
