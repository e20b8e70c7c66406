"""Unit-test collection.

``test_architecture.py`` reads the repository's layout (each package's package.xml
and its sources under src/<pkg>/<pkg>/). mutmut runs the unit tests in a staging
copy with the packages flattened to src/<pkg>/ and no manifests (tools/mutation.py),
where that file has nothing to read and tests no function mutmut mutates: it is
collected only where the layout it checks exists.

No test may leave its worker at real-time priority (``ballplate_common.realtime``):
CPU-bound tests at SCHED_FIFO would hold cores from everything else on the machine,
and every process the worker starts after would inherit it.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPOSITORY_LAYOUT = Path(__file__).resolve().parents[2] / "src" / "ballplate_common" / "package.xml"


def pytest_ignore_collect(collection_path, config):
    if collection_path.name == "test_architecture.py":
        return not REPOSITORY_LAYOUT.exists() or None
    return None


@pytest.fixture(autouse=True)
def _normal_priority_kept():
    yield
    assert os.sched_getscheduler(0) == os.SCHED_OTHER, (
        "this test left the test process at real-time priority")
