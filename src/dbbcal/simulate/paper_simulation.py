"""The paper's simulation (Fig. 5) recomputed, and its published numbers for comparison.

Fig. 5 of the paper: the six error levels of Tables 2-3 (A1-1..3, A2-1..3) added to every
joint parameter of the EPSON model, noise-free ``xy`` data on the 30 circles of Table 4,
the paper's iterative least squares; the mean error modulus ``|(dx, dy)|`` of the
end-effector per iteration. Tables 2-3 print the angle errors in degrees, but only the
reading in radians gives the published starting values (2.18 / 21.87 mm); both readings
are computed (docs/paper.md section 3).

Per iteration the solver reports ``||S||`` (the norm of the stacked dx, dy residuals), so
the curves show the RMS error modulus ``||S|| / sqrt(points)``; the starting mean modulus
(the paper's statistic) is computed exactly from the data.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

import dbbcal
from dbbcal.campaign.paper_campaign import PAPER_ROBOT, paper_campaign, paper_error_deltas
from dbbcal.identification.config import CalibrationConfig
from dbbcal.workflow.api import calibrate

__all__ = ["PAPER_FIG5_START_MM", "ConvergenceRun", "fig5_convergence"]

PAPER_FIG5_START_MM = {"A1-1": 2.1814, "A1-2": 2.1865, "A1-3": 2.2995,
                       "A2-1": 0.2293, "A2-2": 2.1865, "A2-3": 21.8701}
"""Fig. 5's initial mean error modulus per level, mm (text of section 3)."""

LEVELS = ("A1-1", "A1-2", "A1-3", "A2-1", "A2-2", "A2-3")


@dataclass
class ConvergenceRun:
    """One level and one angle reading: the start (mean modulus, mm), the RMS modulus per
    iteration (mm, iteration 0 = start), accepted flags, and the final RMS modulus."""

    level: str
    angle_unit: str
    mean_modulus_start_mm: float
    rms_modulus_mm: list[float]
    accepted: list[bool]
    iterations_to_nm: int | None
    eps: float | None = 0.01

    def to_json_dict(self) -> dict:
        return {"level": self.level, "angle_unit": self.angle_unit, "eps": self.eps,
                "mean_modulus_start_mm": float(self.mean_modulus_start_mm),
                "paper_start_mm": PAPER_FIG5_START_MM[self.level],
                "rms_modulus_mm": [float(v) for v in self.rms_modulus_mm],
                "accepted": [bool(a) for a in self.accepted],
                "iterations_to_nm": self.iterations_to_nm}


@lru_cache(maxsize=4)
def _paper_base(samples: int):
    """The nominal EPSON model and the paper's 30-circle ``xy`` campaign of ``samples``
    points per circle (its joints by inverse kinematics), built once per process: the
    runs only replace its readings."""
    nominal = dbbcal.load_robot(PAPER_ROBOT)
    return nominal, paper_campaign(nominal, samples=samples, kind="xy")


def fig5_convergence(samples: int = 120, n_iter: int = 8, eps: float | None = 0.01,
                     units=("rad", "deg"), levels=LEVELS,
                     progress: Callable[[str, int, int], None] | None = None
                     ) -> list[ConvergenceRun]:
    """Recompute Fig. 5 (see the module docstring).

    ``samples`` points per circle (the paper does not say how many), ``n_iter`` iterations
    of the paper's method with its step bound ``eps`` (0.01, dimensionless).
    ``iterations_to_nm`` is the first iteration whose RMS modulus is below 1e-6 mm.
    """
    nominal, base = _paper_base(int(samples))
    q = np.concatenate([c.joints_rad for c in base.circles])
    p_nom = nominal.fk_positions(q)
    out = []
    total = len(units) * len(levels)
    for unit in units:
        for lv in levels:
            true = nominal.perturbed(paper_error_deltas(nominal, lv, unit))
            p_true = true.fk_positions(q)
            circles = []
            k = 0

            for c in base.circles:
                n = c.n_samples
                circles.append(replace(c, data=replace(c.data, xyz_mm=p_true[k:k + n, :2].copy())))
                k += n
            camp = replace(base, circles=circles)
            start = float(np.linalg.norm((p_true - p_nom)[:, :2], axis=1).mean())
            res = calibrate(camp, CalibrationConfig(method="paper", iterations=n_iter,
                                                    eps=eps)).result
            npts = q.shape[0]
            rms = [res.iterations[0].residual_norm / np.sqrt(npts)] if res.iterations else []
            acc = [True] if res.iterations else []
            for it in res.iterations:
                rms.append(it.residual_norm_after / np.sqrt(npts) if it.accepted
                           else it.residual_norm / np.sqrt(npts))
                acc.append(bool(it.accepted))
            nm = next((i for i, v in enumerate(rms) if v < 1e-6), None)
            out.append(ConvergenceRun(lv, unit, start, rms, acc, nm, eps))
            if progress is not None:
                progress(f"Fig. 5 {lv} ({unit})", len(out), total)
    return out
