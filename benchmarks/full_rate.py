"""A full-rate campaign at real scale (issue 27, item 5): CPU time and peak memory of
``dbbcal calibrate``, report included, against the size of the campaign's CSVs.

The campaign is the virtual cell's 30 Table-4 planes at 1 kHz, every reading kept
(``dbbcal simulate campaign --samples 0``: about 565,000 readings, 117 MB of CSV), written
into a temporary folder unless ``--campaign`` names one already written. ``dbbcal
calibrate`` then runs once as a child process; its CPU time is the user + system time of
that child (``resource.getrusage(RUSAGE_CHILDREN)`` before and after it, so other processes
on a shared machine do not count) and its peak memory the child's ``ru_maxrss`` (from
``os.wait4`` of that child alone, so the simulation's own peak cannot be mistaken for it).

Targets (met when both figures are at or below them): at most 8 s of CPU, and a peak
resident set of at most 3x the bytes of the campaign's CSV files.

    OPENBLAS_NUM_THREADS=1 python3 benchmarks/full_rate.py [--campaign DIR] [--seed 1]
        [--keep DIR] [--planes 1-30]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SRC = str(Path(__file__).resolve().parents[1] / "src")
TARGET_CPU_S = 8.0
TARGET_PEAK_OVER_CSV = 3.0


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": SRC, "OPENBLAS_NUM_THREADS": "1"}


def _dbbcal(*args: str) -> list[str]:
    return [sys.executable, "-m", "dbbcal", *args]


def _simulate(out: Path, seed: int, planes: str) -> None:
    subprocess.run(_dbbcal("simulate", "campaign", "--samples", "0", "--seed", str(seed),
                           "--planes", planes, "--out", str(out), "--quiet"),
                   env=_env(), check=True, stdout=subprocess.DEVNULL)


def _calibrate(campaign: Path, out: Path) -> tuple[float, float, int, float, int]:
    """user s, system s, peak RSS bytes, wall s and exit code of one ``dbbcal calibrate``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall = time.perf_counter()
    child = subprocess.Popen(_dbbcal("calibrate", str(campaign / "campaign.toml"),
                                     "--out", str(out), "--quiet"),
                             env=_env(), stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - wall
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    # ru_maxrss is in KiB on Linux
    return (after.ru_utime - before.ru_utime, after.ru_stime - before.ru_stime,
            usage.ru_maxrss * 1024, wall, child.returncode)


def _csv_bytes(campaign: Path) -> tuple[int, int]:
    files = sorted(campaign.glob("*.csv"))
    return sum(f.stat().st_size for f in files), len(files)


def _readings(campaign: Path) -> int:
    n = 0
    for f in campaign.glob("*.csv"):
        with open(f, "rb") as fh:
            n += sum(1 for line in fh if line[:1] not in (b"#", b"t", b"a", b"x", b"q"))
    return n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--campaign", type=Path, default=None,
                    help="a campaign folder already written (default: simulate one)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--planes", default="1-30")
    ap.add_argument("--keep", type=Path, default=None,
                    help="keep the calibration folder here (default: a temporary one)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        campaign = args.campaign
        if campaign is None:
            campaign = Path(tmp) / "campaign"
            _simulate(campaign, args.seed, args.planes)
        out = args.keep if args.keep is not None else Path(tmp) / "cal"
        user, system, peak, wall, code = _calibrate(campaign, out)
        size, n_files = _csv_bytes(campaign)
        readings = _readings(campaign)
    cpu = user + system
    print(f"campaign: {n_files} CSV files, {readings:,} readings, {size / 1e6:.1f} MB")
    print(f"dbbcal calibrate (exit {code}): {cpu:.1f} s CPU (user {user:.1f} s, system "
          f"{system:.1f} s; wall {wall:.1f} s), target {TARGET_CPU_S:.0f} s: "
          f"{'met' if cpu <= TARGET_CPU_S else 'not met'}")
    print(f"peak memory: {peak / 1e6:.0f} MB = {peak / size:.2f}x the CSV size, target "
          f"{TARGET_PEAK_OVER_CSV:.0f}x ({TARGET_PEAK_OVER_CSV * size / 1e6:.0f} MB): "
          f"{'met' if peak <= TARGET_PEAK_OVER_CSV * size else 'not met'}")


if __name__ == "__main__":
    main()
