"""Where the CPU of ``dbbcal calibrate`` goes, phase by phase (issue 27, item 5): the
calibration runs in this process with the functions of each phase wrapped, and a phase's
CPU time is that of its functions less that of the wrapped phases they call.

The phases: reading the CSVs, the observation model and the families' bases, the
identifiability analysis, the identification's Levenberg-Marquardt fits, the selection
(the families' trials, the geometry's cross-validation folds, the rest), the validity
domain of the readings, the uncertainty, the rest of the calibration (the per-circle
outcomes and predictions among it), the ranked set-up diagnostics, the report's pages and
figures and the written results. Use it beside ``benchmarks/full_rate.py`` (the figure
against the target) on a campaign written once:

    OPENBLAS_NUM_THREADS=1 python3 benchmarks/full_rate_phases.py CAMPAIGN.toml [--out DIR]
"""

from __future__ import annotations

import argparse
import functools
import importlib
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

PHASES = [
    ("reading the CSVs", "dbbcal.workflow.calibration_run", "prepare_campaign"),
    ("observation model", "dbbcal.identification.observations", "ObservationModel.__init__"),
    ("families' bases", "dbbcal.identification.identify", "family_extensions_for"),
    ("identifiability", "dbbcal.identification.identify", "identifiability"),
    ("LM fits", "dbbcal.identification.default_fit", "solve_lm"),
    ("selection: families' trials", "dbbcal.identification.selection", "_family_trials"),
    ("selection: geometry's CV folds", "dbbcal.identification.selection",
     "_geometry_given_families"),
    ("selection (rest)", "dbbcal.identification.default_fit", "_select"),
    ("validity domain of the readings", "dbbcal.identification.default_fit",
     "validity_domain_of_readings"),
    ("uncertainty", "dbbcal.identification.identify", "solution_uncertainty"),
    ("calibration (rest: outcomes, predictions, ...)", "dbbcal.workflow.api", "calibrate"),
    ("set-up diagnostics", "dbbcal.workflow.setup_diagnostics", "setup_diagnostics"),
    ("report pages and figures", "dbbcal.report.calibration_report",
     "write_calibration_report"),
    ("writing results", "dbbcal.workflow.calibration_files", "write_calibration_data"),
    ("report folder (rest)", "dbbcal.report.folders", "render_report_folder"),
]


def _wrap(label: str, fn, spent: dict, stack: list):
    @functools.wraps(fn)
    def timed(*args, **kwargs):
        t0 = time.process_time()
        stack.append(0.0)
        try:
            return fn(*args, **kwargs)
        finally:
            dt = time.process_time() - t0
            spent[label] = spent.get(label, 0.0) + dt - stack.pop()
            if stack:
                stack[-1] += dt
    return timed


def _instrument(spent: dict) -> None:
    """Wrap every phase's function where it is defined and where it was imported."""
    stack: list[float] = []
    originals = {}
    for label, module, name in PHASES:
        mod = importlib.import_module(module)
        owner, attr = (mod, name) if "." not in name else (
            getattr(mod, name.split(".")[0]), name.split(".")[1])
        fn = getattr(owner, attr)
        wrapped = _wrap(label, fn, spent, stack)
        setattr(owner, attr, wrapped)
        if "." not in name:
            originals[id(fn)] = wrapped
    for mod in list(sys.modules.values()):
        for key, value in list(vars(mod).items()) if mod is not None else ():
            if callable(value) and id(value) in originals:
                setattr(mod, key, originals[id(value)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("campaign", type=Path)
    ap.add_argument("--out", type=Path, default=None,
                    help="the calibration folder (default: a temporary one)")
    args = ap.parse_args()
    spent: dict[str, float] = {}
    _instrument(spent)
    from dbbcal.cli import main as dbbcal_main

    with tempfile.TemporaryDirectory() as tmp:
        out = args.out if args.out is not None else Path(tmp) / "cal"
        t0 = time.process_time()
        try:
            dbbcal_main(["calibrate", str(args.campaign), "--out", str(out), "--quiet"])
        except SystemExit as stop:
            code = stop.code
        total = time.process_time() - t0
    for label, *_ in PHASES:
        print(f"{spent.get(label, 0.0):7.1f} s  {label}")
    print(f"{total - sum(spent.values()):7.1f} s  everything else")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3      # KiB on Linux
    print(f"{total:7.1f} s  CPU in all (exit {code}, after imports); peak {peak:.0f} MB")


if __name__ == "__main__":
    main()
