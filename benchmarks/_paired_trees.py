"""Child processes that import dbbcal from a given code tree, driven in turn: the pattern
of the benchmarks that compare this checkout with a baseline on one shared machine
(benchmarks/diagnostics.py, benchmarks/fold_refits.py,
benchmarks/outcomes_report.py).

Each child runs the benchmark's own script with ``--child ...`` under
``PYTHONPATH=src``, prepares its work, prints ``ready`` and then answers one line per
index it reads from stdin; :func:`run_interleaved` asks every tree for every index in
turn, ``repeat`` times, so that a change in the machine's load touches the trees alike,
and hands each answer to the benchmark's own ``record``.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

THIS_SRC = Path(__file__).resolve().parents[1] / "src"
"""This checkout's ``src``: the tree a benchmark measures."""


def code_trees(baseline: Path | None) -> dict[str, Path]:
    """The code trees a paired benchmark runs, by name: ``"this"`` (this checkout's src)
    and, when given, ``"baseline"`` (another checkout's src, e.g. a worktree at the
    commit to compare with)."""
    trees = {"this": THIS_SRC}
    if baseline is not None:
        trees["baseline"] = Path(baseline).resolve()
    return trees

class ChildTree:
    """A child process of ``script`` importing dbbcal from ``src`` (``child_args`` after
    ``--child``), started in ``folder``; :meth:`ask` sends an index and returns the
    child's answer line."""

    def __init__(self, script: str, src: Path, child_args: list[str], folder: Path) -> None:
        env = dict(os.environ, PYTHONPATH=str(src), OPENBLAS_NUM_THREADS="1")
        self.proc = subprocess.Popen(
            [sys.executable, script, "--child", *child_args], env=env, cwd=folder,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        if self.proc.stdout.readline().strip() != "ready":
            raise SystemExit(f"the child importing {src} failed")

    def ask(self, k: int) -> str:
        self.proc.stdin.write(f"{k}\n")
        self.proc.stdin.flush()
        return self.proc.stdout.readline()

    def close(self) -> None:
        self.proc.stdin.close()
        self.proc.wait()


def run_interleaved(trees: dict[str, ChildTree], n: int, repeat: int,
                    record: Callable[[str, int, str], None]) -> None:
    """``record(tree name, k, answer)`` for every index ``k < n`` and tree, ``repeat``
    rounds, then every tree closed."""
    for _ in range(repeat):
        for k in range(n):
            for name, tree in trees.items():
                record(name, k, tree.ask(k))
    for tree in trees.values():
        tree.close()
