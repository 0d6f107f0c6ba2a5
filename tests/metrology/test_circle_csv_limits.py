"""Circle CSV sizes and number syntax (issue 11 items 5 and 7): numpy parsing of large
files within time and memory bounds, the configurable row limit, strict numbers."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dbbcal.errors import InputError
from dbbcal.metrology.circle_io import DEFAULT_MAX_ROWS, MAX_ROWS_ENV, read_circle_csv

SRC = str(Path(__file__).resolve().parents[2] / "src")
HEAD = "# nominal_length_mm: 150\ntime_s,angle_deg,deviation_mm\n"


def _write(path: Path, n: int) -> Path:
    a = np.linspace(0.0, 360.0, n, endpoint=False)
    rows = np.c_[np.arange(n) * 1e-3, a, 1e-3 * np.sin(np.radians(3 * a))]
    with open(path, "w") as fh:
        fh.write(HEAD)
        np.savetxt(fh, rows, delimiter=",", fmt=["%.3f", "%.6f", "%.7f"])
    return path


# VmHWM (this process image's peak RSS), not ru_maxrss: the latter survives exec and so
# can report the RSS of the forking parent (a big pytest process)
_MEASURE = r"""
import json, sys, time
from dbbcal.metrology.circle_io import read_circle_csv
def status(key):
    with open("/proc/self/status") as f:
        return next(int(l.split()[1]) * 1024 for l in f if l.startswith(key))
r0 = status("VmRSS"); c0 = time.process_time()
d = read_circle_csv(sys.argv[1])
cpu = time.process_time() - c0
peak = status("VmHWM")
print(json.dumps({"rows": d.n_samples, "cpu_s": cpu, "peak_increase_bytes": peak - r0}))
"""


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs /proc (Linux)")
def test_one_million_rows_within_3x_the_file(tmp_path):
    """Peak memory of reading 1 M rows at most 3x the file. The 2 s CPU target is measured
    by benchmarks/csv_read.py (a benchmark, not a timed test: CI machines are shared)."""
    f = _write(tmp_path / "big.csv", 1_000_000)
    env = {**os.environ, "PYTHONPATH": SRC, "OPENBLAS_NUM_THREADS": "1"}
    out = subprocess.run([sys.executable, "-c", _MEASURE, str(f)], env=env,
                         capture_output=True, text=True, check=True)
    m = json.loads(out.stdout)
    assert m["rows"] == 1_000_000
    assert m["peak_increase_bytes"] <= 3 * f.stat().st_size, m


def test_row_limit_is_configurable_and_refuses_beyond(tmp_path, monkeypatch):
    f = _write(tmp_path / "c.csv", 50)
    monkeypatch.setenv(MAX_ROWS_ENV, "50")
    assert read_circle_csv(f).n_samples == 50
    monkeypatch.setenv(MAX_ROWS_ENV, "49")
    with pytest.raises(InputError, match=f"more than 49 data rows.*{MAX_ROWS_ENV}"):
        read_circle_csv(f)
    assert read_circle_csv(f, max_rows=50).n_samples == 50
    monkeypatch.setenv(MAX_ROWS_ENV, "lots")
    with pytest.raises(InputError, match=MAX_ROWS_ENV):
        read_circle_csv(f)
    # a raw 1 kHz record of ten minutes is admitted by default
    assert DEFAULT_MAX_ROWS >= 600_000


def test_row_limit_exit_2_on_the_command_line(tmp_path):
    f = _write(tmp_path / "c.csv", 50)
    env = {**os.environ, "PYTHONPATH": SRC, MAX_ROWS_ENV: "20"}
    r = subprocess.run([sys.executable, "-m", "dbbcal", "circle", "evaluate", str(f),
                        "--length", "150"], env=env, capture_output=True, text=True)
    assert r.returncode == 2 and MAX_ROWS_ENV in r.stderr and "Traceback" not in r.stderr


@pytest.mark.parametrize("cell, match", [
    ("0_1", "digit separators"),
    ("9_0", "digit separators"),
    ("١٢", "not a finite number"),
    ("nan", "not a finite number"),
    ("1e999", "not a finite number"),
    ("0x10", "not a finite number"),
    ("", "not a finite number"),
])
def test_numbers_are_plain_ascii_decimals(tmp_path, cell, match):
    f = tmp_path / "c.csv"
    f.write_text(HEAD + "0,0,0\n0.1,120,0\n" + f"0.2,240,{cell}\n", encoding="utf-8")
    with pytest.raises(InputError, match=rf"line 5, column 'deviation_mm'.*{match}"):
        read_circle_csv(f)


def test_decimal_comma_and_semicolon_hints(tmp_path):
    f = tmp_path / "c.csv"
    f.write_text(HEAD + "0,0,0\n0,1,120,0,002\n", encoding="utf-8")
    with pytest.raises(InputError, match=r"line 4.*decimal comma"):
        read_circle_csv(f)
    f.write_text("time_s;angle_deg;deviation_mm\n0;0;0,001\n", encoding="utf-8")
    with pytest.raises(InputError, match="found ';'"):
        read_circle_csv(f)


def test_error_line_numbers_after_comments_and_blank_lines(tmp_path):
    f = tmp_path / "c.csv"
    f.write_text(HEAD + "0,0,0\n\n# pause\n0.1,120,0\n0.1,240,0\n", encoding="utf-8")
    with pytest.raises(InputError, match="line 7, column 'time_s'"):
        read_circle_csv(f)
