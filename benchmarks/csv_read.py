"""Reading a large circle CSV: dbbcal's numpy reader against the standard library's csv
module on the same file, CPU time and peak memory, each in a fresh process.

Target (issue 11): 1,000,000 rows in at most 2 s of CPU with a peak memory increase of at
most 3x the file size.

    OPENBLAS_NUM_THREADS=1 python3 benchmarks/csv_read.py [--rows 1000000]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

SRC = str(Path(__file__).resolve().parents[1] / "src")

_COMMON = r"""
import json, sys, time
def status(key):
    with open("/proc/self/status") as f:
        return next(int(l.split()[1]) * 1024 for l in f if l.startswith(key))
"""
_DBBCAL = _COMMON + r"""
from dbbcal.metrology.circle_io import read_circle_csv
r0 = status("VmRSS"); c0 = time.process_time()
d = read_circle_csv(sys.argv[1])
print(json.dumps({"rows": d.n_samples, "cpu_s": time.process_time() - c0,
                  "peak_increase_bytes": status("VmHWM") - r0}))
"""
_STDLIB = _COMMON + r"""
import csv
import numpy as np
r0 = status("VmRSS"); c0 = time.process_time()
with open(sys.argv[1], newline="") as f:
    rows = [r for r in csv.reader(line for line in f if not line.startswith("#"))]
data = np.array([[float(v) for v in r] for r in rows[1:]])
print(json.dumps({"rows": int(data.shape[0]), "cpu_s": time.process_time() - c0,
                  "peak_increase_bytes": status("VmHWM") - r0}))
"""


def _run(code: str, path: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": SRC, "OPENBLAS_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", code, str(path)], env=env,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=1_000_000)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "big.csv"
        a = np.linspace(0.0, 360.0, args.rows, endpoint=False)
        rows = np.c_[np.arange(args.rows) * 1e-3, a, 1e-3 * np.sin(np.radians(3 * a))]
        with open(path, "w") as fh:
            fh.write("# nominal_length_mm: 150\ntime_s,angle_deg,deviation_mm\n")
            np.savetxt(fh, rows, delimiter=",", fmt=["%.3f", "%.6f", "%.7f"])
        size = path.stat().st_size
        print(f"{args.rows} rows, {size / 1e6:.1f} MB file (CPU time, peak RSS increase)")
        for name, code in (("dbbcal read_circle_csv", _DBBCAL), ("stdlib csv + float", _STDLIB)):
            m = _run(code, path)
            peak = m["peak_increase_bytes"]
            print(f"  {name:24s} {m['cpu_s']:6.2f} s CPU   peak +{peak / 1e6:7.1f} MB "
                  f"({peak / size:.2f}x the file)")
        print("  target: <= 2 s CPU, <= 3x the file")


if __name__ == "__main__":
    main()
