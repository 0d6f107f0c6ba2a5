"""Time ``dbbcal demo`` and ``dbbcal reproduce`` against their budgets (issue 5).

There is no peer program that runs this experiment, so the reference figure is the
budget the issue sets on this 2-core machine: the whole demo under 60 s, reproduce under
180 s. Prints our wall time, the budget and their ratio, from one run each.

    python3 benchmarks/demo.py
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from click.testing import CliRunner

import dbbcal.cli

BUDGETS_S = {"demo": 60.0, "reproduce": 180.0}


def main() -> None:
    runner = CliRunner()
    print(f"{'verb':10s} {'ours (s)':>9s} {'budget (s)':>11s} {'budget / ours':>14s}")
    with tempfile.TemporaryDirectory() as tmp:
        for verb in ("demo", "reproduce"):
            out = Path(tmp) / verb
            t0 = time.perf_counter()
            res = runner.invoke(dbbcal.cli.main, [verb, "--out", str(out), "--quiet"])
            dt = time.perf_counter() - t0
            if res.exit_code != 0:
                raise SystemExit(f"{verb} failed: {res.output}")
            b = BUDGETS_S[verb]
            print(f"{verb:10s} {dt:9.1f} {b:11.0f} {b / dt:14.2f}")


if __name__ == "__main__":
    main()
