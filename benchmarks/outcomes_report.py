"""CPU time of what a calibration does after its identification (the outcomes, the
predictions, the report and its figures, the results files) and of ``dbbcal reproduce``,
this checkout against another, with the outputs compared to the bit.

Run: ``python3 benchmarks/outcomes_report.py [--baseline SRC] [--repeat N] [--only NAME ...]``

The jobs: ``dbbcal calibrate`` of the example campaign (examples/epson-30-planes), of a
designed campaign (``dbbcal design ur5e`` and ``dbbcal simulate campaign --design``), of a
pose campaign (``dbbcal simulate campaign --kind poses --poses 24 --seed 1``), each
written once by this checkout's code before the children start, and ``dbbcal reproduce
--draws 2``. Per code tree (this checkout's ``src``, and ``--baseline``'s) one child
process imports dbbcal from that tree (``PYTHONPATH``); the parent has the children run
every job in turn, ``--repeat`` times (default 3), interleaved so that a change in a
shared machine's load touches both trees alike. CPU time is ``time.process_time`` of the
child (other jobs do not count, though a loaded machine inflates it).

A calibration job reads its campaign afresh (new objects: nothing is kept from an
earlier round), calibrates it (``dbbcal.calibrate``; ``calibrate`` below, of which
``outcomes`` is :func:`~dbbcal.workflow.calibration_outcomes.calibration_outcomes`), makes
its set-up diagnostics (``diagnostics``, not this benchmark's subject, timed apart so
that it does not hide the rest) and writes its folder (``dbbcal.write_report``:
``report``). The reproduce job runs the command in the child (its whole CPU time).

Printed per job: the median CPU time of each phase and tree, the ratio this / baseline,
and whether the outputs are identical: every file of the folder (results.json, report.html,
the figures' PNG bytes, calibrated_robot.toml, ...) and the command's output, byte for
byte, with only run times, run ids and the "written on" time masked.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _paired_trees import ChildTree, code_trees, run_interleaved

HERE = Path(__file__).resolve().parent
EXAMPLE = HERE.parent / "examples" / "epson-30-planes" / "campaign.toml"
JOBS = ("example", "designed", "poses", "reproduce")

_MASKS = [
    (rb"20\d\d-\d\d-\d\d[T ]\d\d:\d\d(:\d\d(\.\d+)?)?( UTC|Z|[+-]\d\d:?\d\d)?", b"<time>"),
    (rb'"run_id": "[^"]*"', b'"run_id": <id>'),
    (rb'"timings_s": \{[^}]*\}', b'"timings_s": <s>'),
    (rb"run time \(s\)</dt><dd>[0-9.]+</dd>", b"run time <s>"),
    (rb" \([0-9.]+ s\)", b" (<s>)"),
]


def _masked(data: bytes) -> bytes:
    for pattern, repl in _MASKS:
        data = re.sub(pattern, repl, data)
    return data


def fingerprint(folder: Path, printed: str = "") -> dict[str, str]:
    """``{file: sha256}`` of every file under ``folder`` (the manifest left out: it lists
    the others' hashes, some of files with a time in them), times masked, and of
    ``printed``."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.name != "dbbcal-manifest.json":
            out[str(p.relative_to(folder))] = hashlib.sha256(
                _masked(p.read_bytes())).hexdigest()
    out["<printed>"] = hashlib.sha256(_masked(printed.encode())).hexdigest()
    return out


def _calibration_job(path: str, folder: Path) -> dict[str, float]:
    import dbbcal
    import dbbcal.workflow.calibration_run as run

    spent = {"outcomes": 0.0}
    inner = run.calibration_outcomes

    def timed(*args, **kwargs):
        t = time.process_time()
        try:
            return inner(*args, **kwargs)
        finally:
            spent["outcomes"] += time.process_time() - t

    run.calibration_outcomes = timed
    try:
        campaign = dbbcal.read_campaign(path)
        t0 = time.process_time()
        cal = dbbcal.calibrate(campaign)
        t1 = time.process_time()
        len(cal.outcomes.diagnostics)          # made now, not in the report
        t2 = time.process_time()
        dbbcal.write_report(cal, folder)
        t3 = time.process_time()
    finally:
        run.calibration_outcomes = inner
    return {"calibrate": t1 - t0, "outcomes": spent["outcomes"], "diagnostics": t2 - t1,
            "report": t3 - t2}


def _reproduce_job(folder: Path) -> tuple[dict[str, float], str]:
    import contextlib
    import io

    from dbbcal.cli import main as cli

    buf = io.StringIO()
    t0 = time.process_time()
    with contextlib.redirect_stdout(buf):
        cli(["reproduce", "--out", str(folder), "--draws", "2", "--quiet"],
            standalone_mode=False)
    return {"reproduce": time.process_time() - t0}, buf.getvalue()


def _child(folder: str, jobs: list[str], campaigns: dict[str, str]) -> None:
    """For each index read from stdin, run that job into a fresh folder; print its
    phases' CPU times (s) as JSON and write its fingerprint to ``folder``/<index>.json."""
    import warnings

    import matplotlib.figure  # noqa: F401  (imported before the first round: not timed)

    import dbbcal
    import dbbcal.report.folders  # imported before the first round
    from dbbcal.report import figures

    warnings.simplefilter("ignore")                   # the campaigns' own (slipped balls)
    protocol, sys.stdout = sys.stdout, sys.stderr     # anything else printed goes aside
    if "reproduce" in jobs:
        import dbbcal.cli.reproduce  # noqa: F401
    # the first figure's costs (fonts, caches) before the first round, untimed
    figures.save_figure(figures.convergence_figure({"warm-up": [1.0, 0.5]}),
                        Path(folder, "warm-up.png"))
    print("ready", file=protocol, flush=True)
    for line in sys.stdin:
        k = int(line)
        out = Path(folder, f"run{k}")
        shutil.rmtree(out, ignore_errors=True)
        printed = ""
        if jobs[k] == "reproduce":
            times, printed = _reproduce_job(out)
        else:
            times = _calibration_job(campaigns[jobs[k]], out)
        Path(folder, f"{k}.json").write_text(json.dumps(fingerprint(out, printed), indent=1))
        print(json.dumps(times), file=protocol, flush=True)


def _make_campaigns(work: Path, jobs: list[str]) -> dict[str, str]:
    """The campaign TOML of each calibration job, the generated ones written by this
    checkout's code into ``work``."""
    env = dict(os.environ, PYTHONPATH=str(HERE.parent / "src"), OPENBLAS_NUM_THREADS="1")

    def dbbcal(*args: str) -> None:
        subprocess.run([sys.executable, "-m", "dbbcal", *args], cwd=work, env=env,
                       check=True, stdout=subprocess.DEVNULL)

    out = {"example": str(EXAMPLE)}
    if "designed" in jobs:
        dbbcal("design", "ur5e", "--out", "plan")
        dbbcal("simulate", "campaign", "--design", "plan", "--out", "designed", "--quiet")
        out["designed"] = str(work / "designed" / "campaign.toml")
    if "poses" in jobs:
        dbbcal("simulate", "campaign", "--kind", "poses", "--out", "poses", "--poses", "24",
               "--seed", "1")
        out["poses"] = str(work / "poses" / "campaign.toml")
    return out


def _report(jobs: list[str], trees: list[str], cpu: dict, prints: dict) -> None:
    for k, job in enumerate(jobs):
        print(job)
        phases = list(cpu[trees[0], k][0])
        for phase in phases:
            med = {}
            for name in trees:
                t = [r[phase] for r in cpu[name, k]]
                med[name] = statistics.median(t)
                print(f"  {phase:11s} {name:9s} CPU median {med[name]:7.2f} s "
                      f"(min {min(t):.2f}, max {max(t):.2f}, {len(t)} runs)")
            if "baseline" in med and med["baseline"] > 0:
                print(f"  {phase:11s} this / baseline {med['this'] / med['baseline']:.3f}")
        for name in trees:
            if len(prints[name, k]) != 1:
                print(f"  {name}: the outputs differ between repeats")
        if "baseline" in trees:
            a = json.loads(min(prints["this", k]))
            b = json.loads(min(prints["baseline", k]))
            differ = sorted(f for f in set(a) | set(b) if a.get(f) != b.get(f))
            print(f"  outputs ({len(a)} files and the printed text): "
                  + ("bit-identical" if not differ else "DIFFER: " + ", ".join(differ)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", type=Path, help="src folder of the code to compare with")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--only", nargs="*", choices=JOBS, help="the jobs to run (default all)")
    ap.add_argument("--child", nargs="*", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        folder, spec = args.child[0], json.loads(args.child[1])
        _child(folder, spec["jobs"], spec["campaigns"])
        return
    jobs = list(args.only or JOBS)
    srcs = code_trees(args.baseline)
    cpu: dict[tuple[str, int], list[dict]] = {}
    prints: dict[tuple[str, int], set[str]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        campaigns = _make_campaigns(Path(tmp), jobs)
        spec = json.dumps({"jobs": jobs, "campaigns": campaigns})
        folders = {name: Path(tmp, name) for name in srcs}

        def record(name: str, k: int, answer: str) -> None:
            cpu.setdefault((name, k), []).append(json.loads(answer))
            prints.setdefault((name, k), set()).add((folders[name] / f"{k}.json").read_text())

        for folder in folders.values():
            folder.mkdir()
        trees = {name: ChildTree(__file__, src, [str(folders[name]), spec], folders[name])
                 for name, src in srcs.items()}
        run_interleaved(trees, len(jobs), args.repeat, record)
    _report(jobs, list(trees), cpu, prints)


if __name__ == "__main__":
    main()
