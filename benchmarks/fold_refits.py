"""CPU time of the default calibration of designed campaigns, whose cross-validation's
nonlinear fold refits (the set-up fit of every fold and candidate) take most of it, this
checkout against another.

Run: ``python3 benchmarks/fold_refits.py [--baseline SRC] [--repeat N] [CAMPAIGN.toml ...]``
(default: examples/epson-30-planes/campaign.toml).

Per code tree (this checkout's ``src``, and ``--baseline``'s, e.g. an export of main at
the commit before a change) one child process imports dbbcal from that tree
(``PYTHONPATH``) and reads every campaign; the parent then has the children time
``dbbcal.calibrate(campaign)`` (default config) in turn, ``--repeat`` times (default 3)
per campaign and tree, interleaved so that a change in a shared machine's load touches
both trees alike. CPU time is ``time.process_time`` of the child (other jobs do not count,
though a loaded machine inflates it). Printed per campaign: the median CPU time of each
tree, its lowest and highest, and whether the results are bit-identical: the identified
values and the nuisance values (their bytes) and the results.json dict (as JSON with
every float written in full, ``repr``, compared as text).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

from _paired_trees import ChildTree, code_trees, run_interleaved

HERE = Path(__file__).resolve().parent
DEFAULT_CAMPAIGN = HERE.parent / "examples" / "epson-30-planes" / "campaign.toml"


def _child(campaigns: list[str]) -> None:
    """Read every campaign, then, for each index read from stdin, time one calibration of
    that campaign; print its CPU time (s) and the fingerprint of its result."""
    import numpy as np

    import dbbcal

    warnings.simplefilter("ignore")
    protocol, sys.stdout = sys.stdout, sys.stderr     # anything else printed goes aside
    loaded = [dbbcal.read_campaign(path) for path in campaigns]
    print("ready", file=protocol, flush=True)
    for line in sys.stdin:
        campaign = loaded[int(line)]
        t0 = time.process_time()
        cal = dbbcal.calibrate(campaign)
        cpu = time.process_time() - t0
        values = hashlib.md5()
        for a in (cal.result.identified_values, cal.result.nuisance_values):
            values.update(np.ascontiguousarray(a).tobytes())
        d = cal.results_json_dict()
        text = "-" if d is None else json.dumps(d, sort_keys=True, default=repr)
        print(cpu, values.hexdigest(), hashlib.md5(text.encode()).hexdigest(),
              file=protocol, flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("campaigns", nargs="*", default=[str(DEFAULT_CAMPAIGN)])
    ap.add_argument("--baseline", type=Path, help="src folder of the code to compare with")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    campaigns = [str(Path(c).resolve()) for c in args.campaigns]
    if args.child:
        _child(campaigns)
        return
    srcs = code_trees(args.baseline)
    cpu: dict[tuple[str, int], list[float]] = {}
    prints: dict[tuple[str, int], set[tuple[str, str]]] = {}

    def record(name: str, k: int, answer: str) -> None:
        t, values, results = answer.split()
        cpu.setdefault((name, k), []).append(float(t))
        prints.setdefault((name, k), set()).add((values, results))

    with tempfile.TemporaryDirectory() as tmp:
        trees = {name: ChildTree(__file__, src, campaigns, Path(tmp))
                 for name, src in srcs.items()}
        run_interleaved(trees, len(campaigns), args.repeat, record)
    for k, path in enumerate(campaigns):
        print(path)
        for name in trees:
            t = cpu[name, k]
            print(f"  {name:9s} calibrate CPU median {statistics.median(t):6.2f} s "
                  f"(min {min(t):.2f}, max {max(t):.2f}, {len(t)} runs)")
            if len(prints[name, k]) != 1:
                print(f"  {name}: the results differ between repeats")
        if "baseline" in trees:
            a, b = min(prints["this", k]), min(prints["baseline", k])
            same = [what for what, x, y in zip(("values", "results.json"), a, b,
                                               strict=True) if x == y]
            print("  identified and nuisance values, results.json: "
                  + ("bit-identical" if len(same) == 2 else
                     f"DIFFER (identical: {same or 'none'})"))


if __name__ == "__main__":
    main()
