"""Settings and fixtures every test shares.

The environment is set here, at import, before any test module imports rerun or
matplotlib, and it is inherited by every command a test starts as a subprocess.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.support.paths import ROOT, SHARED_FIXTURES

#: Test files by their time, longest first (the rest follow in collection order). xdist hands the
#: files out in this order (``--dist loadgroup --no-loadscope-reorder`` in pyproject.toml): with the
#: longest started first, neither worker is left alone with a long file at the end of the run.
LONGEST_FIRST = (
    "tests/test_batch.py",
    "tests/test_detect_accuracy.py",
    "tests/test_fatigue_accuracy.py",
    "tests/test_nonlinear.py",
    "tests/test_fuzz.py",
    "tests/test_faults.py",
    "tests/test_installed_wheel.py",
    "tests/test_report.py",
    "tests/test_service_replay.py",
    "tests/test_identity.py",
    "tests/test_risk.py",
    "tests/test_recording_format.py",
    "tests/test_rerun_sink.py",
    "tests/test_unknowns.py",
    "tests/test_ingest_hardening.py",
    "tests/test_ingest_conformance.py",
    "tests/test_service_live.py",
    "tests/test_service_faults.py",
    "tests/test_report_browser.py",
    "tests/test_dask_cluster.py",
)
#: Files that share a computation cached per process run on one worker, so it is done once per run:
#: both accuracy files score the same simulated drives (``accuracy.scored_test_drives``).
SHARED_WORKER = {
    "tests/test_detect_accuracy.py": "accuracy",
    "tests/test_fatigue_accuracy.py": "accuracy",
}

# No usage reports from the Rerun SDK during tests; plots without a display.
os.environ["RERUN_TELEMETRY_ENABLED"] = "false"
os.environ.setdefault("MPLBACKEND", "Agg")
# The default event store lives in the user's data directory: tests never touch the real one.
os.environ["XDG_DATA_HOME"] = tempfile.mkdtemp(prefix="squealguard-test-data-")
atexit.register(shutil.rmtree, os.environ["XDG_DATA_HOME"], ignore_errors=True)
os.environ.pop("SQUEALGUARD_STORE", None)


def _test_file(item: pytest.Item) -> str:
    try:
        return item.path.relative_to(ROOT).as_posix()
    except ValueError:
        return str(item.path)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Longest files first, and one xdist group per file (``SHARED_WORKER`` files share one).

    A group keeps a file on one worker, as ``--dist loadfile`` did, so module fixtures are set up once.
    """
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    order = {id(item): k for k, item in enumerate(items)}
    items.sort(key=lambda item: (rank.get(_test_file(item), len(rank)), order[id(item)]))
    for item in items:
        name = _test_file(item)
        item.add_marker(pytest.mark.xdist_group(SHARED_WORKER.get(name, name)))


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The root of the checkout (the folder holding ``pyproject.toml``)."""
    return ROOT


@pytest.fixture(scope="session")
def shared_fixtures() -> Path:
    """The third-party test data in ``../shared/fixtures``; the test is skipped when it is absent.

    A fresh clone has no ``../shared``: tests that read real third-party files
    then skip instead of failing.
    """
    if not SHARED_FIXTURES.is_dir():
        pytest.skip(f"third-party fixtures not found at {SHARED_FIXTURES}")
    return SHARED_FIXTURES


@pytest.fixture
def closing() -> Iterator[Callable[[Any], Any]]:
    """Register sessions and sinks to close at the end of the test, in reverse order (even on failure).

    Zenoh 1.10 sessions left open can hang the interpreter at exit, so everything is closed.
    """
    things: list[Any] = []

    def register(thing: Any) -> Any:
        things.append(thing)
        return thing

    yield register
    for thing in reversed(things):
        try:
            thing.close()
        except Exception:
            pass
