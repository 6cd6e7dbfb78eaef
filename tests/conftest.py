"""Suite-wide lanes: what the core-only pass runs, the full exactness counts, and unmarked slow tests.

- ``core``: the tests whose outcome can differ without an optional extra (a missing extra's one-line
  error, a newcomer's commands on a core install, imports that stay light). ``.ci/run``'s core-only
  venv runs ``-m core``; every other test would only be skipped or give the same result there.
- ``full``: the brute-force exactness checks at their full counts (:func:`lanes.lane`). The push-size
  case of the same test always runs; ``python -m pytest -m full`` is the slow lane.
- ``slow``: a test over :data:`SLOW_S` seconds of wall time must carry the mark. An unmarked one is
  listed at the end of the run and, with ``POSTGRASP_STRICT_SLOW=1`` (set by ``.ci/run``), fails the
  run; on a loaded machine wall time is not the test's own, so the check is strict only there.
"""

from __future__ import annotations

import os

import pytest

#: Test modules whose result can differ without an extra (``-m core``).
CORE_MODULES = {"test_newcomer_extras.py", "test_newcomer.py", "test_cli.py", "test_layers.py"}
#: Seconds of wall time above which a test must be marked ``slow``.
SLOW_S = 5.0

_unmarked_slow: list[tuple[str, float]] = []


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.path.name in CORE_MODULES:
            item.add_marker(pytest.mark.core)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if call.when == "call" and report.passed and call.duration > SLOW_S and item.get_closest_marker("slow") is None:
        _unmarked_slow.append((item.nodeid, call.duration))


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    if not _unmarked_slow:
        return
    terminalreporter.section(f"tests over {SLOW_S:g} s without @pytest.mark.slow")
    for nodeid, seconds in sorted(_unmarked_slow, key=lambda x: -x[1]):
        terminalreporter.write_line(f"{seconds:7.2f}s {nodeid}")


def pytest_sessionfinish(session, exitstatus):
    if _unmarked_slow and os.environ.get("POSTGRASP_STRICT_SLOW") == "1" and exitstatus == 0:
        session.exitstatus = 1

