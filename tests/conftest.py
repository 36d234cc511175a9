"""Suite-wide collection order: the long tests first, so that under pytest-xdist none of them lands last.

``make test`` spreads the suite over two processes (pytest-xdist, ``--dist worksteal``): each worker starts on
a contiguous share of the collection and an idle worker takes tests from the end of a busy one's share. A long
test left near the end would run alone while the other worker idles, so the ``realtime`` tests (the long ones,
and those walking in real time) are moved to the front, keeping their order; the rest follow in file order.
The first worker's share then holds them one after another, which also keeps two real-time rigs from running at
once until the other worker, done with its share, takes some over.
"""

from __future__ import annotations

import pytest


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    items.sort(key=lambda item: item.get_closest_marker("realtime") is None)  # stable: order kept within each part
