"""Suite-wide pytest configuration.

pytest-xdist (``tests/run`` runs the host suite with ``-n N --dist loadgroup``): every test that
names no ``xdist_group`` of its own is put in the group of its file, so a file runs on one worker
- its module and session fixtures (a finished tuning run, a built C bench, a ray cluster) are
built once, and the tests of a file that share a bus, a port or a timing budget never run beside
each other. A test may name a group to share a worker with tests of other files.
"""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::", 1)[0]))
