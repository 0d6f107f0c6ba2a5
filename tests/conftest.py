"""Shared fixtures and the parallel set-up of the whole suite.

Running the suite
-----------------
``python3 -m pytest -q`` runs the tests in parallel with pytest-xdist (``-n auto`` and
``--dist loadgroup`` in pyproject.toml): one worker process per usable CPU, at most
:data:`MAX_WORKERS`, or ``DBBCAL_TEST_WORKERS`` workers when that environment variable is
set; a run of named tests only (``file.py::test``) stays in this one process, and so does
any run with ``-n 0`` (or ``--pdb``).
``benchmarks/suite.py`` prints the wall time, CPU time and test count of one full run.

Each worker is its own process: module- and session-scoped fixtures are built once per
worker that needs them, not once per run. So that an expensive module fixture is built
only once, the module keeps its tests on one worker with
``pytestmark = pytest.mark.xdist_group("<module name>")`` (a group runs on one worker, its
tests in collection order). Tests marked ``slow`` are scheduled first
(:func:`pytest_collection_modifyitems`), so that no long test starts last and keeps one
worker busy while the other is idle: mark a test ``slow`` when it takes more than a few
seconds of CPU.

Every test runs in its own empty working folder (:func:`_own_working_folder`): nothing a
test writes with a relative path lands in the repository or in another test's folder.
Tests write only below ``tmp_path`` / ``tmp_path_factory`` and open no fixed port.

Shared fixtures (read-only: a test that needs to change one copies it first)
----------------------------------------------------------------------------
``epson``
    The EPSON C4-A901 preset (:class:`dbbcal.RobotModel`), once per worker.
``paper_base``
    The paper's 30-circle campaign (dbb kind, nominal data, ``campaign_helpers.SAMPLES``
    readings per circle) with its nominal joints resolved: the base of
    ``campaign_helpers.campaign_from``, which puts a true robot's readings on its joints.
``kinematics/kin_helpers.py``
    Random joint values within limits and perturbed models of the presets.
``docs_runs.py``
    README.md's and docs/user-guide.md's commands run as written, once per worker, and
    read by the tests that check the same commands' outputs (in the documents' xdist
    groups).

OpenBLAS's threads oversubscribe a busy 2-core machine (small dense SVDs then take
100x longer), and two workers already use both cores; the identification is
single-threaded by design, so the thread count is pinned here before numpy is imported
(it has no effect if numpy already was). The workers inherit it.

Python's bytecode cache is switched back on for the processes this run starts (the
xdist workers and every command a test runs) where the machine turned it off
(``PYTHONDONTWRITEBYTECODE`` is removed from the environment they inherit): the suite
starts a Python process for every documented command and for each test of a real
``dbbcal`` process (well over a hundred), and without the cache each one compiles
dbbcal's modules from source again, about 0.3 s of CPU before it does anything. The cache
is Python's own ``__pycache__`` folders (ignored by git), as on any machine that keeps
the default; no test reads or depends on it.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
sys.path.insert(0, str(Path(__file__).parent))   # campaign_helpers

import pytest

import dbbcal
from campaign_helpers import SAMPLES
from dbbcal.campaign.paper_campaign import paper_campaign

MAX_WORKERS = 4
"""Most worker processes ``-n auto`` starts. Each worker imports and collects the whole
suite and builds its own session fixtures, and the longest single tests (the documents'
walk-throughs, tests/cli/test_docs_commands.py) bound the wall time from about four
workers on, so more workers add CPU and memory without making the run shorter."""


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_auto_num_workers(config) -> int:
    """Workers for ``-n auto``: ``DBBCAL_TEST_WORKERS`` if set; else none (this process)
    when every argument names single tests (``file.py::test``), where starting workers
    costs more than it saves; else the usable CPUs (this process's CPU affinity), at
    most :data:`MAX_WORKERS`."""
    asked = os.environ.get("DBBCAL_TEST_WORKERS", "").strip()
    if asked:
        try:
            n = int(asked)
        except ValueError:
            raise pytest.UsageError(
                f"DBBCAL_TEST_WORKERS={asked!r} is not a whole number; give the number of "
                "test worker processes (0 runs the tests in one process)") from None
        if n < 0:
            raise pytest.UsageError(f"DBBCAL_TEST_WORKERS={n} is negative; give 0 or more")
        return n
    if config.args and all("::" in arg for arg in config.args):
        return 0
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:            # not on Linux
        usable = os.cpu_count() or 1
    return max(1, min(usable, MAX_WORKERS))


def pytest_collection_modifyitems(config, items) -> None:
    """Tests marked ``slow`` first, the others in file order (a stable sort: every worker
    collects the same order, as xdist requires)."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@pytest.fixture(autouse=True)
def _own_working_folder(tmp_path, monkeypatch):
    """Each test starts in its own empty folder (its ``tmp_path``), never in a folder
    another test or worker shares."""
    monkeypatch.chdir(tmp_path)


@pytest.fixture(scope="session")
def epson():
    return dbbcal.load_robot("epson-c4-a901")


@pytest.fixture(scope="session")
def paper_base(epson):
    """The 30-circle campaign (dbb kind, nominal data) with its nominal joints."""
    return paper_campaign(robot=epson, samples=SAMPLES, kind="dbb").resolved()
