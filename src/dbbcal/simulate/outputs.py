"""Writing an experiment's data: ``results.json`` (with where its seed lies among the
documented draws) and the interferometer CSVs. The figures and ``report.html`` are the
report's (:func:`dbbcal.report.experiment_report.write_experiment_report`): the CLI writes
the data here, then renders the report from the same result.
"""

from __future__ import annotations

import os
from pathlib import Path

from dbbcal.fileio import atomic_write_text, json_text
from dbbcal.metrology.interferometer import write_positioning_csv
from dbbcal.simulate.draws import seed_among_draws
from dbbcal.simulate.experiment import ExperimentResult
from dbbcal.simulate.experiment_verdict import experiment_verdict
from dbbcal.workflow.verdict import change_pct

__all__ = ["write_experiment_data"]


def write_experiment_data(result: ExperimentResult, out_dir: str | os.PathLike, *,
                          extra_json: dict | None = None) -> tuple[dict[str, Path], dict]:
    """Write ``results.json`` (the keys of docs/formats.md, plus ``seed_among_draws``, the
    signed changes of the interferometer figures, the verdict's ``judged`` classes and
    ``warnings`` (:mod:`dbbcal.simulate.experiment_verdict`), and the entries of
    ``extra_json``) and the interferometer CSVs into ``out_dir`` (which must
    exist; see :func:`dbbcal.fileio.prepare_output_dir`).

    Returns ``(paths by key, the results.json payload)``; the payload's
    ``seed_among_draws`` is what the report states about the seed.
    """
    out = Path(out_dir)
    payload = result.to_json_dict()
    payload["seed_among_draws"] = seed_among_draws(result.config.seed,
                                                   result.summary["improvement_pct"])
    for d in payload["interferometer"].values():
        d["range_change_pct"] = change_pct(d["range_before_mm"], d["range_after_mm"])
        d["std_change_pct"] = change_pct(d["std_before_mm"], d["std_after_mm"])
    verdict = experiment_verdict(result)
    payload["judged"] = [c.to_json_dict() for c in verdict.classes]
    payload["warnings"] = list(verdict.warnings)
    if extra_json:
        payload.update(extra_json)
    paths = {"results": atomic_write_text(out / "results.json",
                                          json_text(payload, indent=2) + "\n", force=True)}
    for ax, data in result.lines_before.items():
        paths[f"line_{ax}_before"] = write_positioning_csv(
            out / f"interferometer_{ax}_before.csv", data, force=True)
        paths[f"line_{ax}_after"] = write_positioning_csv(
            out / f"interferometer_{ax}_after.csv", result.lines_after[ax], force=True)
    return paths, payload
