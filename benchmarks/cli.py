"""CPU time of the user-facing commands (issue 12's speed targets).

Run: ``python3 benchmarks/cli.py [--only calibrate,demo,reproduce] [--repeat N]
[--bytecode cached|none] [--keep DIR]``.

Each command runs as a child process (``python -m dbbcal ...``) into a fresh temporary
folder, ``--repeat`` times (default 3; the runs of the commands are interleaved, so a
change in the machine's load touches all of them alike); its CPU time is the user +
system time of the child from ``resource.getrusage(RUSAGE_CHILDREN)``, so other
processes on a shared machine do not count (wall time is printed beside it). Printed
per command: the median CPU time, the lowest and highest, and the size of the
report.html written. Targets (met when the median is at or below them): calibrate of
examples/epson-30-planes at most 8 s CPU (report at most 2 MB), demo at most 10 s,
reproduce at most 60 s.

The children import dbbcal from a copy of this checkout's ``src`` in the temporary
folder. ``--bytecode cached`` (the default) compiles that copy's modules first, as
``pip install`` does for an installed package (and as Python itself does on the first
import of a checkout): the figure a user sees. ``--bytecode none`` sets
``PYTHONDONTWRITEBYTECODE`` and leaves the copy uncompiled, so every run compiles
dbbcal's modules again (about 0.25-0.3 s of each figure): the figure of an environment
that forbids bytecode files, as this sandbox does. The installed libraries (numpy,
scipy, matplotlib) keep their own compiled bytecode either way.

The figures these commands gave, and what changed them, are in CHANGELOG.md (dated
entries); the script prints today's.
"""

from __future__ import annotations

import argparse
import compileall
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

COMMANDS = {
    "calibrate": (["calibrate", str(ROOT / "examples" / "epson-30-planes" / "campaign.toml"),
                   "--out", "{out}", "--quiet"], 8.0),
    "demo": (["demo", "--out", "{out}", "--quiet"], 10.0),
    "reproduce": (["reproduce", "--out", "{out}", "--quiet"], 60.0),
}
"""name -> (arguments of ``dbbcal``, CPU-second target)."""


def _children_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def prepare_source(work: Path, bytecode: str) -> Path:
    """A copy of this checkout's ``src`` in ``work`` (no __pycache__), compiled when
    ``bytecode`` is ``"cached"``; returns the folder to put on PYTHONPATH."""
    src = work / "src"
    shutil.copytree(ROOT / "src", src, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    if bytecode == "cached" and not compileall.compile_dir(str(src), quiet=1):
        raise SystemExit(f"compileall failed on {src}")
    return src


def run(name: str, work: Path, src: Path, bytecode: str, label: str) -> dict:
    """Run one command into ``work/label``; CPU and wall seconds, exit code, report size."""
    args, target = COMMANDS[name]
    out = work / label
    cmd = [sys.executable, "-m", "dbbcal", *(a.format(out=out) for a in args)]
    env = dict(os.environ, PYTHONPATH=str(src) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("PYTHONPYCACHEPREFIX", None)
    if bytecode == "none":
        env["PYTHONDONTWRITEBYTECODE"] = "1"
    cpu0, t0 = _children_cpu(), time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
    cpu, wall = _children_cpu() - cpu0, time.perf_counter() - t0
    report = out / "report.html"
    return {"name": name, "cpu_s": cpu, "wall_s": wall, "exit": proc.returncode,
            "target_s": target, "stderr": proc.stderr.strip().splitlines()[-3:],
            "report_mb": report.stat().st_size / 1e6 if report.exists() else None}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", default=",".join(COMMANDS),
                    help="comma-separated commands to run (default: all)")
    ap.add_argument("--repeat", type=int, default=3, help="runs of each command (default 3)")
    ap.add_argument("--bytecode", choices=("cached", "none"), default="cached",
                    help="compile dbbcal's modules before the runs (cached, as installed) "
                         "or make every run compile them (none)")
    ap.add_argument("--keep", default=None, help="write the outputs here instead of a "
                    "temporary folder (it must not exist)")
    args = ap.parse_args()
    names = [n.strip() for n in args.only.split(",") if n.strip()]
    bad = [n for n in names if n not in COMMANDS]
    if bad:
        ap.error(f"unknown command(s) {bad}; choose from {', '.join(COMMANDS)}")
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    with tempfile.TemporaryDirectory(prefix="dbbcal-bench-") as tmp:
        work = Path(args.keep) if args.keep else Path(tmp)
        work.mkdir(parents=True, exist_ok=args.keep is None)
        src = prepare_source(work, args.bytecode)
        runs: dict[str, list[dict]] = {n: [] for n in names}
        for k in range(args.repeat):
            for n in names:
                r = run(n, work, src, args.bytecode, f"{n}-{k + 1}")
                runs[n].append(r)
                print(f"{n} (run {k + 1}): {r['cpu_s']:.1f} s CPU, {r['wall_s']:.1f} s wall, "
                      f"exit {r['exit']}", file=sys.stderr)
                if r["exit"] != 0:
                    print("\n".join(r["stderr"]), file=sys.stderr)
    print(f"\nCPU time per command (children's rusage; {args.repeat} run(s) each, bytecode "
          f"{args.bytecode}; {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f})")
    print(f"{'command':12s} {'median s':>9s} {'low':>6s} {'high':>6s} {'target':>7s} "
          f"{'wall s':>7s} {'exit':>5s} {'report.html':>12s}")
    for n in names:
        rs = runs[n]
        cpu = [r["cpu_s"] for r in rs]
        med = statistics.median(cpu)
        exits = max(abs(r["exit"]) for r in rs)
        size = "-" if rs[-1]["report_mb"] is None else f"{rs[-1]['report_mb']:.2f} MB"
        mark = "ok" if med <= rs[0]["target_s"] and exits == 0 else "MISSED"
        print(f"{n:12s} {med:9.1f} {min(cpu):6.1f} {max(cpu):6.1f} {rs[0]['target_s']:7.0f} "
              f"{statistics.median(r['wall_s'] for r in rs):7.1f} {exits:5d} {size:>12s}  "
              f"{mark}")


if __name__ == "__main__":
    main()
