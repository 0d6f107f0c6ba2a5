"""CPU time of the set-up diagnostics of a calibration (the ranked per-circle and per-set-up
effect lists every ``dbbcal calibrate`` report computes), this checkout against another.

Run: ``python3 benchmarks/diagnostics.py [--baseline SRC] [--repeat N] [CAMPAIGN.toml ...]``
(default: examples/epson-30-planes/campaign.toml).

Per code tree (this checkout's ``src``, and ``--baseline``'s, e.g. a worktree of main at
the commit before a change) one child process imports dbbcal from that tree
(``PYTHONPATH``), calibrates each campaign once (``dbbcal.calibrate`` with the default
config) and then times
``dbbcal.workflow.setup_diagnostics.setup_diagnostics(campaign, cal.setups)`` ``--repeat``
times (default 3) with ``time.process_time`` (this process's CPU only, so other jobs on a
shared machine do not count, though a loaded machine inflates it). Printed per campaign:
the median CPU time of each tree, its lowest and highest, and whether the diagnoses are
identical: every set-up's runs and pairs rankings, skipped circles and notes, as JSON
with every float written in full (``repr``, which round-trips), compared as text. When
they differ the first differing set-up and the first differing line are printed.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEFAULT_CAMPAIGN = HERE.parent / "examples" / "epson-30-planes" / "campaign.toml"


def _child(out: str, repeat: int, campaigns: list[str]) -> None:
    import dbbcal
    from dbbcal.workflow.setup_diagnostics import setup_diagnostics

    result = {}
    for path in campaigns:
        campaign = dbbcal.read_campaign(path)
        cal = dbbcal.calibrate(campaign)
        times, prints = [], []
        for _ in range(repeat):
            t0 = time.process_time()
            diags = setup_diagnostics(campaign, cal.setups)
            times.append(time.process_time() - t0)
            prints.append(json.dumps([d.to_json_dict() for d in diags], indent=1))
        if len(set(prints)) != 1:
            raise SystemExit(f"{path}: the diagnoses of one tree differ between repeats")
        result[path] = {"cpu_s": times, "fingerprint": prints[0]}
    Path(out).write_text(json.dumps(result))


def _run_tree(src: Path, repeat: int, campaigns: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out.json"
        env = dict(os.environ, PYTHONPATH=str(src), OPENBLAS_NUM_THREADS="1")
        subprocess.run([sys.executable, __file__, "--child", str(out), "--repeat",
                        str(repeat), *campaigns], check=True, env=env, cwd=tmp)
        return json.loads(out.read_text())


def _first_difference(a: str, b: str) -> str:
    la, lb = a.splitlines(), b.splitlines()
    for i, (x, y) in enumerate(zip(la, lb, strict=False)):
        if x != y:
            return f"line {i + 1}:\n  this:     {x.strip()}\n  baseline: {y.strip()}"
    return f"lengths differ ({len(la)} vs {len(lb)} lines)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("campaigns", nargs="*", default=[str(DEFAULT_CAMPAIGN)])
    ap.add_argument("--baseline", type=Path, help="src folder of the code to compare with")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    campaigns = [str(Path(c).resolve()) for c in args.campaigns]
    if args.child:
        _child(args.child, args.repeat, campaigns)
        return
    trees = {"this": HERE.parent / "src"}
    if args.baseline:
        trees["baseline"] = args.baseline.resolve()
    results = {name: _run_tree(src, args.repeat, campaigns) for name, src in trees.items()}
    for path in campaigns:
        print(path)
        for name, res in results.items():
            t = res[path]["cpu_s"]
            print(f"  {name:9s} setup_diagnostics CPU median {statistics.median(t):6.2f} s "
                  f"(min {min(t):.2f}, max {max(t):.2f}, {len(t)} runs)")
        if "baseline" in results:
            a = results["this"][path]["fingerprint"]
            b = results["baseline"][path]["fingerprint"]
            print("  diagnoses: " + ("bit-identical" if a == b else
                                     "DIFFER at " + _first_difference(a, b)))


if __name__ == "__main__":
    main()
