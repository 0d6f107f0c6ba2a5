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

Measured on the api branch at 12:46 UTC, 2026-12-16 (main as merged then, before any CLI
speed work; 2-core AMD EPYC shared by several jobs, load average 15, so the wall times
are long; the CPU times are this process's children only): calibrate 25.7 s CPU
(report.html 8.54 MB), demo 18.8 s, reproduce 90.9 s: all three above their targets.

On the speed branch (same machine; CPU time on a loaded machine is itself inflated, by
some 20-40 % at load 8-10 against load 1-3): before its work, 14:52 UTC, load 3:
calibrate 14.2 s (1.82 MB), demo 18.2 s; after it, 15:38-15:46 UTC, load 8-10:
calibrate 8.7 s (1.78 MB), demo 16.3 s, reproduce 95.0 s (demo and reproduce now run
the default pipeline with cross-validation, about 1.5 s more per experiment than the
version-1 noise rule). Interleaved with the code before the speed work (a worktree at
0ef1ffb), 16:05-16:10 UTC, load 4.5-6: calibrate 15.1, 15.0, 15.0 s before against 10.9,
10.9, 9.7 s after (medians 15.0 -> 10.9 s; report.html 1.82 -> 1.78 MB); demo 23.1 s
before, 19.8 s after (one run each). The spread between runs of one code on this
machine is about +-1.5 s. Still above the targets; what is left: text drawing (matplotlib
3.11 renders glyph by glyph, ~0.2 ms a glyph: 5900 glyphs in the calibration report),
the imports (scipy.optimize, matplotlib: about 1.5 s), the calibration itself (about 1.9 s)
and, for demo/reproduce, the simulation at 1 kHz (IK and the servo/compliance chain).

On the figspeed branch (the report's figures), interleaved with the code before it
(63fca35, unpacked with git archive), each a fresh run: 18:01-18:04 UTC, load 0.7-1.4:
calibrate 8.6, 8.7, 8.5 s CPU before against 6.9, 6.9, 6.8 s after; 18:18-18:19 UTC, load
1.9-2.0, after the last commits: 8.6, 8.5, 8.7 s against 6.7, 6.9, 7.1 s; 18:36 UTC, load
0.9-1.6: 8.8, 8.5 s against 6.6, 6.7 s (report.html 1.78 -> 1.71 MB).
write_calibration_report alone, in one process after the calibration (matplotlib's import
included): 4.7 -> 2.8 s (load 3.5); its 8 full figures 1.8 -> 0.85 s,
the 30 set-up figures 1.8 -> 0.84 s. What changed: every figure's Agg canvas draws a plain
text as one FreeType bitmap and keeps it (matplotlib 3.11 laid each string out twice and
drew it glyph by glyph from Python: about 1 s of the report), font heights kept, PNGs from
the RGBA buffer in Pillow at zlib level 5, axes titles at a fixed height (no second layout
of the y tick labels), the residual histogram as two filled outlines, the joint reversals
of the circle diagnostics on Python floats (0.17 -> 0.05 s). The demo's experiment figures
2.0 -> 1.5 s CPU (report.html 0.49 -> 0.22 MB: polar plots as palette PNGs). Not a cost,
measured: the '$'-safe text pass (literal_text) only moves the tick creation ahead of the
drawing. This environment sets PYTHONDONTWRITEBYTECODE=1, so every run compiles dbbcal's
83 modules (about 0.25 s of these figures; an installed dbbcal has them compiled).

On the simspeed branch (the simulation: IK, drive chain, compensation), run back to back
with the code before it (a worktree at 63fca35), 18:23-18:26 UTC, load average 1.9-2.0
(each child had a core: wall = CPU): demo 16.0 -> 11.2 s CPU, reproduce 83.8 -> 55.2 s
(target met; demo still 1.2 s above its 10 s); earlier, run side by side at load 2.2-4.0:
demo 16.4 -> 11.7 s, reproduce 87.7 -> 60.4 s. The demo's run_experiment 12.8 -> 8.3 s
(load 2.0). Per call (ms of CPU, load 2.0, the EPSON on P01): circle_knots (720 knots)
56.6 -> 23.4, the compensated knots (compensate_poses) 56.3 -> 23.7, measure_circle (one
circle, 12,567 samples) 33.5 -> 17.3, gravity_torques (12,567 poses) 18.5 -> 6.6, the
transmission error 5.4 -> 3.1. From: the damped IK step from the damped normal system in
batch (eigvalsh for s_1^2; SVD only above condition 1e8 and for the diagnosis) instead of
a batched SVD; knots and compensated knots started from the spline of every eighth solved
knot (one Newton step instead of 3-5); compliance and kinematics only on the data-arc
samples read; gravity torques on the poses-last frames; compensate_poses' s_min and J^+ e
from the Gram eigenvalues / LU, one set of frames at the seed, vectorised safety checks;
per-joint factors on joints-first rows. Readings: 4 of 1,583,400 demo readings moved by one
0.1 um resolution step (a quantised motor angle one encoder count away after a 1e-12 rad
change), every RE, interferometer and Table 5 figure identical; the demo's identifiable list
names a4 where it named a3 (exactly related here: a tie the column pivoting breaks by
rounding; residual RMS equal to 1e-12 mm); Fig. 5's iterations to 1 nm unchanged, some
accept flags at the 1e-10 mm floor flipped. Left: the identification
(2.2 s a run), the report (2.1 s), imports (scipy.signal for the servo lag 0.65 s), and the
1 kHz chain, bound by transcendental functions (the sin and tan of the transmission error
and of the two kinematics passes: about 6 of its 17 ms a circle).

On the identspeed branch (the identification, calibrate_campaign with the default auto
rule, cross-validation and gauge), against main at 321b7c9 (a worktree), 19:13-19:15 UTC,
load 0.4-0.9: the demo's identification (60 circles, 30 set-ups, 21,600 readings; five
repeats in one process each) 2.14-2.31 s CPU (min 2.14) -> 1.29-1.36 s (min 1.29); demo,
interleaved, 10.8, 10.6, 10.4 s before against 9.8, 9.6, 9.7 s after. Results identical
bit for bit: on that campaign every number of the result's results.json keys, the
residuals and the held-out residuals; on the golden campaign every number of the
results.json of dbbcal calibrate. From: the joints' cos/sin computed once per
observation model and the last positions kept (the set-up fit and the residual of one
point share them); the set-ups of one shape fitted together (stacked SVD, eigh and
products, each set-up's own step halving), as are the QRs that project the set-ups'
centres off in the variable projection and the cross-validation; all dbb blocks predicted
and differentiated in one pass; joint reversals of a circle computed only when a step
candidate needs them. Left: the position Jacobian (0.2 s of the 1.3 s: writing the
(3, P, N) array), the 30 folds' set-up fits and predictions on all poses where one
set-up's are needed (about 0.1 s), validity_domain's per-pose matrix_to_rpy (0.03 s).

On main after all four branches (cf634fa), 19:17-19:20 UTC, load 0.3-0.9: calibrate 6.7 s
(1.71 MB), demo 10.5, 10.6, 10.6, 10.5, 10.3 s, reproduce 50.5 s. The demo's figure
moves with the machine more than with the code here: the identspeed pair above measured
9.6-9.8 s minutes earlier on the same code, and an unchanged part of the simulation
measured 2.52 s and 2.94 s minutes apart; so demo is at its 10 s target within the
machine's spread, not below it. Start of the session (63fca35, load 0.8): calibrate 8.5 s,
demo 15.8 s.

Fifth session (commits 42cd570 to fe787b4): the servo lag by LAPACK's banded triangular
solve instead of scipy.signal.lfilter, which spared importing scipy.signal and with it
scipy.stats, 0.8 s of CPU; the frames of fk_frames_t written in place; the gravity
torques in the links' own frames, 5.5 -> 2.9 ms a circle; rotation_log with scipy's
arithmetic without scipy's per-call overhead, 187 -> 19 us for one matrix and 1.32 ->
0.66 ms for 720; the joint Jacobian's cross products by components, 2.5-3x; the knots
and the compensated knots of all circles of a phase in one batch of the inverse
kinematics (circle_knots_batch, compensated_knots_batch: the experiment 7.1 -> 6.3 s).
All of the demo's 1,583,400 readings and joint logs are identical bit for bit. This
machine's speed drifts by 10-20 % over tens of minutes with no load of ours (the same
unchanged simulation code measured 17.2 ms and 20.8 ms a circle an hour apart), so
the robust figure is the paired one:
  - the demo paired with the code at the start of the session (d42c10f), run in turn
    five times each, no bytecode cache, 21:25 UTC: 9.02 s (8.33-9.49) against 11.30 s
    (10.50-11.90) of CPU, ratio 0.793 (0.752-0.798 over the pairs); before the batching
    (20:53 UTC) the ratio was 0.871;
  - right after, bytecode cached, medians of 3: calibrate 6.0 s (5.7-7.0), demo 8.2 s
    (7.8-9.0), reproduce 39.8 s (39.0-42.4); demo 9.3 s (9.1-9.5) with --bytecode none;
  - the slowest the start-of-session code ran this session was 12.0 s; at the paired
    ratio the demo is then at about 9.5 s.
All three commands meet their targets.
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
