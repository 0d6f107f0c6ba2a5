"""Golden results: ``dbbcal calibrate`` on a checked-in campaign gives the checked-in
``results.json`` numbers (identified parameters, standard errors, residual figures, ranks,
per-circle and per-set-up outcomes), so that a restructuring that should change no result
is shown to change none.

Input: ``tests/data/golden-campaign/`` (six virtual-cell planes, both directions, 36
readings per circle, and two interferometer lines; see its README). Golden output:
``tests/data/golden-results.json``, the run's ``results.json`` without the keys that name
files or carry solver message text (:data:`VOLATILE`).

Tolerance: the run is deterministic (the calibration draws no random numbers), so on one
machine it reproduces bit for bit. :data:`RTOL` / :data:`ATOL` absorb only rounding-level
differences between BLAS/LAPACK builds (summation order in the Jacobian products and
SVDs), amplified by the conditioning of the fit: a genuine change of a result (another
default, another rank, a different solution) moves the numbers by far more.

**Regenerating** (when a change of the results is deliberate, e.g. new defaults)::

    DBBCAL_REGEN_GOLDEN=1 python -m pytest -q tests/test_golden_results.py

rewrites ``tests/data/golden-results.json`` from the current code and skips the comparison;
commit the new file together with the change and say in the commit why the results moved.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest
from click.testing import CliRunner

from dbbcal.cli import main

DATA = Path(__file__).parent / "data"
CAMPAIGN = DATA / "golden-campaign" / "campaign.toml"
GOLDEN = DATA / "golden-results.json"
REGEN = os.environ.get("DBBCAL_REGEN_GOLDEN") == "1"

RTOL = 1e-7
"""Relative tolerance on every number: rounding differences (~1e-16) times the condition
number of the scaled fit (~1e3 here) times the solver's iterations leave well under 1e-9;
1e-7 keeps the check robust across BLAS builds and still catches any real change (a
changed default moves the identified values by 1e-4 relative or more)."""
ATOL = 1e-12
"""Absolute floor (mm, rad or dimensionless) for numbers that are zero up to rounding
(e.g. correlations of decoupled parameters, the zero residual of a nominal set-up)."""

VOLATILE = {"files", "campaign", "message"}
"""Keys left out of the comparison: file names and paths (where the run was written) and
solver message text (scipy's wording); ``converged`` and ``status.ok`` are compared."""


def _strip(o):
    if isinstance(o, dict):
        return {k: _strip(v) for k, v in o.items() if k not in VOLATILE}
    if isinstance(o, list):
        return [_strip(v) for v in o]
    return o


def _diff(golden, got, where: str, out: list[str]) -> None:
    """Append to ``out`` one line per difference of ``got`` from ``golden``."""
    if isinstance(golden, dict):
        if not isinstance(got, dict):
            out.append(f"{where}: expected an object, got {type(got).__name__}")
            return
        for k, v in golden.items():
            if k not in got:
                out.append(f"{where}.{k}: missing")
            else:
                _diff(v, got[k], f"{where}.{k}", out)
    elif isinstance(golden, list):
        if not isinstance(got, list) or len(got) != len(golden):
            n = len(got) if isinstance(got, list) else type(got).__name__
            out.append(f"{where}: expected a list of {len(golden)}, got {n}")
            return
        for i, (a, b) in enumerate(zip(golden, got, strict=True)):
            _diff(a, b, f"{where}[{i}]", out)
    elif isinstance(golden, bool) or golden is None or isinstance(golden, str):
        if got != golden:
            out.append(f"{where}: expected {golden!r}, got {got!r}")
    elif isinstance(golden, int | float):
        if (isinstance(got, bool) or not isinstance(got, int | float)
                or not math.isclose(got, golden, rel_tol=RTOL, abs_tol=ATOL)):
            out.append(f"{where}: expected {golden!r}, got {got!r}")
    else:  # pragma: no cover - JSON has no other types
        out.append(f"{where}: unexpected golden value {golden!r}")


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("golden") / "cal"
    r = CliRunner().invoke(main, ["calibrate", str(CAMPAIGN), "--out", str(out), "--quiet"])
    assert r.exit_code == 0, r.output
    return json.loads((out / "results.json").read_text(encoding="utf-8"))


def test_golden_results_json(results):
    got = _strip(results)
    if REGEN:
        GOLDEN.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n", encoding="utf-8")
        pytest.skip(f"DBBCAL_REGEN_GOLDEN=1: rewrote {GOLDEN.name}; commit it with the reason")
    golden = json.loads(GOLDEN.read_text(encoding="utf-8"))
    out: list[str] = []
    _diff(golden, got, "results", out)
    assert not out, (f"{len(out)} difference(s) from {GOLDEN.name} (if the change is "
                     "deliberate, regenerate with DBBCAL_REGEN_GOLDEN=1):\n"
                     + "\n".join(out[:40]))


def test_golden_covers_the_headline_figures():
    """The golden file holds what a calibration is judged by (so the comparison above
    cannot pass on an empty or truncated file)."""
    golden = json.loads(GOLDEN.read_text(encoding="utf-8"))
    ident = golden["identifiability"]
    assert ident["rank"] == len(ident["identifiable"]) > 0
    assert len(golden["params"]) == len(ident["identifiable"]) + len(ident["unidentifiable"])
    fitted = [p for p in golden["params"].values() if p["fitted"]]
    assert len(fitted) == ident["rank"] and all(p["std"] > 0 for p in fitted)
    assert golden["residual_rms_mm"]["after"] < golden["residual_rms_mm"]["before"]
    assert len(golden["circles"]) == 12 and golden["converged"] is True
    assert set(golden["residual_rms_by_setup_mm"]) >= {"X", "Y"}


def test_diff_reports_a_changed_number():
    """The comparison itself fails on a change beyond the tolerance, on a missing key and
    on a changed rank."""
    golden = {"a": {"x": 1.0, "rank": 3}, "b": [0.0, 2.0]}
    out: list[str] = []
    _diff(golden, {"a": {"x": 1.0 + 1e-9, "rank": 3}, "b": [1e-13, 2.0]}, "r", out)
    assert out == []
    _diff(golden, {"a": {"x": 1.0 + 1e-6, "rank": 4}, "b": [0.0]}, "r", out)
    assert out == ["r.a.x: expected 1.0, got 1.000001", "r.a.rank: expected 3, got 4",
                   "r.b: expected a list of 2, got 1"]
    out = []
    _diff(golden, {"a": {"rank": 3}, "b": [0.0, 2.0]}, "r", out)
    assert out == ["r.a.x: missing"]
