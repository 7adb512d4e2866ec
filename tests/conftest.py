"""Suite-wide pytest set-up: make ``--dist loadgroup`` (`make test`) honour ``xdist_group`` marks.

pytest-xdist 3.8 puts a test into its group by appending ``@group`` to ``item._nodeid``; pytest
9.2 builds node ids from the structured ``item._id`` and no longer reads that field, so every
group is silently ignored and grouped tests are spread over the workers like any other
(pytest-xdist issue #1386, open). The hook below, run after xdist's, copies the suffixed id over.
It changes nothing where xdist did not rename a test, or where pytest still reads ``_nodeid``.
"""

import pytest


@pytest.hookimpl(trylast=True)  # after xdist's worker hook has renamed the grouped tests
def pytest_collection_modifyitems(items):
    try:
        from _pytest.nodeid import NodeId  # pytest >= 9.2
    except ImportError:
        return
    for item in items:
        renamed = vars(item).get("_nodeid")
        if isinstance(renamed, str) and renamed != item.nodeid and hasattr(item, "_id"):
            item._id = NodeId.parse(renamed)
