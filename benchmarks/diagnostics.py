"""CPU time of the set-up diagnostics of a calibration (the ranked per-circle and per-set-up
effect lists every ``dbbcal calibrate`` report computes), this checkout against another.

Run: ``python3 benchmarks/diagnostics.py [--baseline SRC] [--repeat N] [CAMPAIGN.toml ...]``
(default: examples/epson-30-planes/campaign.toml).

Per code tree (this checkout's ``src``, and ``--baseline``'s, e.g. a worktree of main at
the commit before a change) one child process imports dbbcal from that tree
(``PYTHONPATH``) and calibrates each campaign once (``dbbcal.calibrate`` with the default
config); the parent then has the children time
``dbbcal.workflow.setup_diagnostics.setup_diagnostics(campaign, cal.setups)`` in turn,
``--repeat`` times (default 3) per campaign and tree, interleaved so that a change in a
shared machine's load touches both trees alike. CPU time is ``time.process_time`` of the
child (other jobs do not count, though a loaded machine inflates it). Printed per
campaign: the median CPU time of each tree, its lowest and highest, their ratios (of the
medians and of the fastest runs, the least disturbed by other jobs), and whether the
diagnoses are identical: every set-up's runs and pairs rankings (items, values, standard
errors, statuses, notes, residual RMS) and skipped circles, as JSON with every float
written in full (``repr``, which round-trips), compared as text; when they differ, the
first differing line.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from _paired_trees import ChildTree, code_trees, run_interleaved

HERE = Path(__file__).resolve().parent
DEFAULT_CAMPAIGN = HERE.parent / "examples" / "epson-30-planes" / "campaign.toml"


def _child(folder: str, campaigns: list[str]) -> None:
    """Calibrate every campaign, then, for each index read from stdin, time one
    set-up diagnostics of that campaign; print its CPU time (s) and write its
    fingerprint to ``folder``/<index>.json."""
    import dbbcal
    from dbbcal.workflow.setup_diagnostics import setup_diagnostics

    protocol, sys.stdout = sys.stdout, sys.stderr     # anything else printed goes aside
    loaded = []
    for path in campaigns:
        campaign = dbbcal.read_campaign(path)
        loaded.append((campaign, dbbcal.calibrate(campaign).setups))
    print("ready", file=protocol, flush=True)
    for line in sys.stdin:
        k = int(line)
        campaign, setups = loaded[k]
        t0 = time.process_time()
        diags = setup_diagnostics(campaign, setups)
        cpu = time.process_time() - t0
        Path(folder, f"{k}.json").write_text(
            json.dumps([d.to_json_dict() for d in diags], indent=1))
        print(cpu, file=protocol, flush=True)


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
        _child(args.child, campaigns)
        return
    srcs = code_trees(args.baseline)
    cpu: dict[tuple[str, int], list[float]] = {}
    prints: dict[tuple[str, int], set[str]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        folders = {name: Path(tmp, name) for name in srcs}

        def record(name: str, k: int, answer: str) -> None:
            cpu.setdefault((name, k), []).append(float(answer))
            prints.setdefault((name, k), set()).add((folders[name] / f"{k}.json").read_text())

        for folder in folders.values():
            folder.mkdir()
        trees = {name: ChildTree(__file__, src, [str(folders[name]), *campaigns],
                                 folders[name]) for name, src in srcs.items()}
        run_interleaved(trees, len(campaigns), args.repeat, record)
    for k, path in enumerate(campaigns):
        print(path)
        for name in trees:
            t = cpu[name, k]
            print(f"  {name:9s} setup_diagnostics CPU median {statistics.median(t):6.2f} s "
                  f"(min {min(t):.2f}, max {max(t):.2f}, {len(t)} runs)")
            if len(prints[name, k]) != 1:
                print(f"  {name}: the diagnoses differ between repeats")
        if "baseline" in trees:
            this, base = cpu["this", k], cpu["baseline", k]
            print(f"  this / baseline: {statistics.median(this) / statistics.median(base):.3f} "
                  f"(medians), {min(this) / min(base):.3f} (fastest runs)")
            a = min(prints["this", k])
            b = min(prints["baseline", k])
            print("  diagnoses: " + ("bit-identical" if a == b else
                                     "DIFFER at " + _first_difference(a, b)))


if __name__ == "__main__":
    main()
