"""Suite-wide collection order: the long tests first, so that under pytest-xdist none of them lands last.

``make test`` spreads the suite over two processes (pytest-xdist, ``--dist worksteal``): each worker starts on
a contiguous share of the collection and an idle worker takes tests from the end of a busy one's share. A long
test left near the end would run alone while the other worker idles, so the ``realtime`` tests (those walking in
real time, most of them long) are moved to the front, then the ``slow`` ones (CPU-heavy on simulated time),
each part keeping its order; the rest follow in file order.
The first worker's share then holds them one after another, which also keeps two real-time rigs from running at
once until the other worker, done with its share, takes some over.

``HILGAIT_TEST_CPU=FILE`` appends one line per test to FILE (node id, CPU seconds of the test process, CPU seconds
of the subprocesses it waited for, wall seconds; setup and teardown included), to find the suite's CPU costs:
``docs/benchmarks.md`` "Test suite". Unset, nothing is recorded.
"""

from __future__ import annotations

import os
import resource
import signal
import time
from collections.abc import Generator

import pytest


def pytest_configure(config: pytest.Config) -> None:
    """A suite started in the background of a non-interactive shell (``make test &`` in a script) inherits an ignored
    SIGINT, and so would every process a test starts: the tests that Ctrl-C a session or a served rig need it to act."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    items.sort(key=lambda item: (item.get_closest_marker("realtime") is None, item.get_closest_marker("slow") is None))  # stable


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Generator[None, None, None]:
    path = os.environ.get("HILGAIT_TEST_CPU")
    if not path:
        yield
        return
    own, children, wall = time.process_time(), _children_cpu(), time.perf_counter()
    yield
    own, children, wall = time.process_time() - own, _children_cpu() - children, time.perf_counter() - wall
    with open(path, "a", encoding="utf-8") as out:  # one short line per append: workers share the file
        out.write(f"{item.nodeid}\t{own:.2f}\t{children:.2f}\t{wall:.2f}\n")
