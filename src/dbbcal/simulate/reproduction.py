"""The computations of ``dbbcal reproduce``: the paper's Fig. 5 simulation, the
30-plane experiment with the interferometer (Tables 5 and 6) and Table 5 over several
virtual robots, so that the gain is not read off one draw of the errors.

Units: mm (roundness, error moduli); the experiment as :mod:`dbbcal.simulate.experiment`.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from dbbcal.simulate.experiment import ExperimentResult

from dbbcal.simulate.experiment import DEMO_OFFPLANE, ExperimentConfig, run_experiment
from dbbcal.simulate.paper_simulation import fig5_convergence

__all__ = ["Reproduction", "fig5_label", "reproduce_paper"]

Phase = Callable[[str], contextlib.AbstractContextManager]
"""``phase(label)`` -> a context manager yielding a :data:`dbbcal.progress.Progress`
callback for the steps of that phase (the command line's is
:func:`dbbcal.cli.common.progress_reporter`)."""


def _silent(label: str) -> contextlib.AbstractContextManager:
    return contextlib.nullcontext(lambda *_: None)


def fig5_label(run) -> str:
    """The level of a Fig. 5 run, marked when it ran without the step bound."""
    return run.level if run.eps is not None else f"{run.level} (no step bound)"


@dataclass(frozen=True)
class Reproduction:
    """``fig5``: the convergence runs (:func:`dbbcal.simulate.paper_simulation.fig5_convergence`,
    angles read in rad and deg, plus A2-3 without the step bound); ``experiment``: the
    :class:`~dbbcal.simulate.experiment.ExperimentResult` of seed ``seed``;
    ``table5_draws``: ``[{"seed", **summary}]`` of every virtual robot (the first is
    ``experiment``); ``draws_average``: the mean RE before / after over them and the
    signed change of the means, % (``change_pct``; ``improvement_pct`` the deprecated
    positive form)."""

    fig5: list
    experiment: ExperimentResult
    table5_draws: list[dict]
    draws_average: dict


def reproduce_paper(*, seed: int = 0, samples: int = 120, draws: int = 8,
                    phase: Phase = _silent) -> Reproduction:
    """Run the paper's simulation and experiment on the virtual cell: ``samples`` points
    per circle of Fig. 5, the experiment of seed ``seed`` (with the off-plane held-out
    circles of the demo) and ``draws`` virtual robots (seeds ``seed``, ``seed + 1``, ...)
    for Table 5."""
    with phase("Fig. 5 simulation") as cb:
        runs = fig5_convergence(samples=samples, progress=cb)
        # the step bound eps = 0.01 (dimensionless) slows the largest level down; without
        # it the paper's 3-4 iterations are reached (docs/virtual-cell.md)
        runs += fig5_convergence(samples=samples, eps=None, units=("rad",), levels=("A2-3",))
    with phase("virtual experiment") as cb:
        result = run_experiment(ExperimentConfig(seed=seed, **DEMO_OFFPLANE), progress=cb)
    # the gain depends on the drawn errors: Table 5 also over several virtual robots
    table5_draws = [{"seed": seed, **result.summary}]
    with phase("other draws") as cb:
        for k in range(1, draws):
            r = run_experiment(ExperimentConfig(seed=seed + k, interferometer=False))
            table5_draws.append({"seed": seed + k, **r.summary})
            cb(f"seed {seed + k}", k, draws - 1)
    mean_b = sum(d["re_mean_before_mm"] for d in table5_draws) / len(table5_draws)
    mean_a = sum(d["re_mean_after_mm"] for d in table5_draws) / len(table5_draws)
    draws_avg = {"draws": len(table5_draws), "re_mean_before_mm": mean_b,
                 "re_mean_after_mm": mean_a, "change_pct": 100.0 * (mean_a / mean_b - 1.0),
                 "improvement_pct": 100.0 * (1.0 - mean_a / mean_b)}     # deprecated
    return Reproduction(runs, result, table5_draws, draws_avg)
