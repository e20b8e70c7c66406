"""Unit-test collection.

``test_architecture.py`` reads the repository's layout (each package's package.xml
and its sources under src/<pkg>/<pkg>/). mutmut runs the unit tests in a staging
copy with the packages flattened to src/<pkg>/ and no manifests (tools/mutation.py),
where that file has nothing to read and tests no function mutmut mutates: it is
collected only where the layout it checks exists.
"""

from __future__ import annotations

from pathlib import Path

REPOSITORY_LAYOUT = Path(__file__).resolve().parents[2] / "src" / "ballplate_common" / "package.xml"


def pytest_ignore_collect(collection_path, config):
    if collection_path.name == "test_architecture.py":
        return not REPOSITORY_LAYOUT.exists() or None
    return None
