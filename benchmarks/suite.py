"""Wall time, CPU time and test count of one run of the test suite (issue 27).

Runs the README's test command, ``python3 -m pytest -q``, in a child process from the
repository's root (the pyproject.toml configuration: pytest-xdist workers, see
tests/conftest.py) and prints

* the tests passed, failed, skipped and errored, from pytest's closing line;
* the wall time of the run (seconds, ``time.perf_counter``);
* the CPU time of the run (seconds, user + system of the pytest process and every process
  it waited for: the xdist workers and the commands the tests run), which does not grow
  when other work shares the machine, unlike the wall time;
* the CPU time of each process that ran tests (the xdist workers, or pytest itself with
  ``-n 0``): the busiest one's is about the wall time the run takes on a machine with a
  core per worker and nothing else to do (less only the tests' own waits: the interrupted
  runs of tests/cli/test_run_folder.py sleep a few seconds);
* the usable CPUs and the 1-minute load average before and after, so that a wall time
  can be read against how busy the machine was;
* with ``--top N``, the N tests and the N test modules that took the most CPU (seconds,
  the test's set-up, call and tear-down, with the commands it waited for), each with the
  worker that ran it: the modules whose fixtures and tests bound the busiest worker.

The per-process figures come from this module loaded as a pytest plugin in each process
(``-p benchmarks.suite``): at the end of its session it writes its own CPU time, and that
of the commands it waited for, to the folder named by ``DBBCAL_SUITE_CPU_DIR``.

Usage: ``python3 benchmarks/suite.py [--json FILE] [--top N] [PYTEST ARGS...]``; extra arguments go
to pytest, e.g. ``-n 0`` for the one-process baseline or ``-m "not slow"``. The exit code
is pytest's.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
COUNT = re.compile(r"(\d+) (passed|failed|skipped|errors?|deselected|xfailed|xpassed)")


def _cpu_s(who: int) -> float:
    ru = resource.getrusage(who)
    return ru.ru_utime + ru.ru_stime


_TEST_CPU: dict[str, float] = {}
"""(As a pytest plugin.) CPU seconds of each test this process ran, by node id."""


def _own_and_children_cpu_s() -> float:
    return _cpu_s(resource.RUSAGE_SELF) + _cpu_s(resource.RUSAGE_CHILDREN)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """(As a pytest plugin, a hook wrapper.) The CPU seconds of one test's set-up, call and
    tear-down, with the commands it waited for: module and session fixtures count
    towards the test that first needed them."""
    start = _own_and_children_cpu_s()
    try:
        return (yield)
    finally:
        _TEST_CPU[item.nodeid] = (_TEST_CPU.get(item.nodeid, 0.0)
                                  + _own_and_children_cpu_s() - start)


def pytest_sessionfinish(session) -> None:
    """(As a pytest plugin.) This process's CPU seconds, with the processes it waited
    for, and each test's, into ``$DBBCAL_SUITE_CPU_DIR/<worker>.json``."""
    folder = os.environ.get("DBBCAL_SUITE_CPU_DIR")
    if not folder:
        return
    worker = os.environ.get("PYTEST_XDIST_WORKER", "controller")
    Path(folder, f"{worker}.json").write_text(json.dumps(
        {"worker": worker, "cpu_s": _own_and_children_cpu_s(), "tests": _TEST_CPU}))


def _usable_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def run_suite(pytest_args: list[str]) -> dict:
    """One run of ``python3 -m pytest -q -p no:cacheprovider *pytest_args`` in ROOT:
    its counts, wall and CPU seconds, load averages and exit code."""
    env = dict(os.environ)
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
           "-p", "benchmarks.suite", *pytest_args]
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="dbbcal-suite-") as folder:
        env["DBBCAL_SUITE_CPU_DIR"] = folder
        cpu0, t0 = _cpu_s(resource.RUSAGE_CHILDREN), time.perf_counter()
        proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                              check=False)
        wall, cpu = time.perf_counter() - t0, _cpu_s(resource.RUSAGE_CHILDREN) - cpu0
        per = [json.loads(f.read_text()) for f in sorted(Path(folder).glob("*.json"))]
    testers = [p for p in per if p["worker"] != "controller"] or per
    lines = [ln for ln in proc.stdout.splitlines() if " in " in ln and COUNT.search(ln)]
    counts = {k: 0 for k in ("passed", "failed", "skipped", "errors", "deselected")}
    for n, what in COUNT.findall(lines[-1] if lines else ""):
        key = "errors" if what.startswith("error") else what
        counts[key] = counts.get(key, 0) + int(n)
    tests = [(cpu_s, node, p["worker"]) for p in testers
             for node, cpu_s in p.get("tests", {}).items()]
    return {"command": " ".join(["python3", "-m", "pytest", "-q", *pytest_args]),
            "counts": counts, "wall_s": wall, "cpu_s": cpu,
            "cpu_s_per_process": {p["worker"]: p["cpu_s"] for p in testers},
            "cpu_s_per_test": [{"test": node, "worker": w, "cpu_s": c}
                               for c, node, w in sorted(tests, reverse=True)],
            "usable_cpus": _usable_cpus(),
            "load_1min_before": load_before, "load_1min_after": os.getloadavg()[0],
            "exit_code": proc.returncode, "closing_line": lines[-1] if lines else None,
            "tail": proc.stdout.splitlines()[-30:] if proc.returncode else []}


def _print_top(per_test: list[dict], n: int) -> None:
    """The n tests and the n test modules (with their workers) that took the most CPU."""
    print(f"{n} tests that took the most CPU (s, worker):")
    for t in per_test[:n]:
        print(f"  {t['cpu_s']:7.1f}  {t['worker']:>10}  {t['test']}")
    modules: dict[tuple[str, str], float] = {}
    for t in per_test:
        key = (t["test"].split("::")[0], t["worker"])
        modules[key] = modules.get(key, 0.0) + t["cpu_s"]
    print(f"{n} test modules that took the most CPU (s, worker):")
    for (module, worker), cpu_s in sorted(modules.items(), key=lambda kv: -kv[1])[:n]:
        print(f"  {cpu_s:7.1f}  {worker:>10}  {module}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    ap.add_argument("--top", type=int, default=0, metavar="N",
                    help="also print the N tests and N test modules that took the most CPU")
    args, pytest_args = ap.parse_known_args(argv)
    r = run_suite(pytest_args)
    c = r["counts"]
    print(f"command: {r['command']}")
    print(f"tests: {c['passed']} passed, {c['failed']} failed, {c['skipped']} skipped, "
          f"{c['errors']} errors" + (f", {c['deselected']} deselected" if c["deselected"]
                                     else ""))
    print(f"wall: {r['wall_s']:.1f} s ({r['wall_s'] / 60:.2f} min)")
    print(f"CPU: {r['cpu_s']:.1f} s (all processes of the run)")
    per = r["cpu_s_per_process"]
    if per:
        print("CPU of the processes that ran tests: " + ", ".join(
            f"{w} {s:.1f} s" for w, s in per.items()) + f"; busiest {max(per.values()):.1f} s "
            f"({max(per.values()) / 60:.2f} min)")
    print(f"machine: {r['usable_cpus']} usable CPUs; load average (1 min) "
          f"{r['load_1min_before']:.2f} before, {r['load_1min_after']:.2f} after")
    if args.top:
        _print_top(r["cpu_s_per_test"], args.top)
    if r["exit_code"]:
        print(f"pytest exited {r['exit_code']}:\n" + "\n".join(r["tail"]))
    if args.json:
        args.json.write_text(json.dumps(r, indent=2) + "\n", encoding="utf-8")
    return r["exit_code"]


if __name__ == "__main__":
    sys.exit(main())
