"""The result of an identification: :class:`CalibrationResult` and its
:class:`IterationRecord` history (the ``results.json`` keys of docs/formats.md).

An identified value is the estimate of the identifiable *combination* its parameter
stands for (``identifiability.relations``): the errors of related parameters are absorbed
into it. Standard errors come from :mod:`dbbcal.identification.covariance` (the
``rule="columns"`` fits) or :mod:`dbbcal.identification.uncertainty` (the default rule).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from dbbcal.fileio import check_writable
from dbbcal.kinematics.model import RobotModel
from dbbcal.reprs import MAX_REPR

if TYPE_CHECKING:
    from dbbcal.identification.default_fit import CombinationFit
    from dbbcal.identification.identifiability import IdentifiabilityResult
    from dbbcal.identification.thermal import ThermalReport

__all__ = ["CalibrationResult", "IterationRecord", "rms"]


def rms(r: np.ndarray) -> float:
    """Root mean square of ``r`` (0 for an empty array)."""
    return float(np.sqrt(np.mean(r * r))) if r.size else 0.0


def _num(v):
    v = float(v)
    return v if np.isfinite(v) else None


@dataclass
class IterationRecord:
    """One iteration: whether it was accepted and why, ||S|| before/after, max|eta|."""

    iteration: int
    accepted: bool
    reason: str
    residual_norm: float
    residual_norm_after: float
    max_abs_eta: float
    rank: int
    step_scale: float = 1.0
    rms_mm: float = float("nan")

    def to_json_dict(self) -> dict:
        return {
            "iteration": self.iteration,
            "accepted": bool(self.accepted),
            "reason": self.reason,
            "residual_norm": _num(self.residual_norm),
            "residual_norm_after": _num(self.residual_norm_after),
            "max_abs_eta": _num(self.max_abs_eta),
            "rank": int(self.rank),
            "step_scale": _num(self.step_scale),
            "rms_mm": _num(self.rms_mm),
        }


@dataclass
class CalibrationResult:
    """The outcome of an identification.

    Attributes
    ----------
    method:
        ``"paper"`` or ``"lm"``.
    nominal, calibrated:
        The nominal and the identified :class:`~dbbcal.RobotModel`.
    param_names:
        Parameters considered (see ``identifiability.considered``).
    nominal_values, identified_values:
        (P,) values (mm, rad) of those parameters.
    std:
        (P,) standard errors (NaN where not fitted).
    fitted:
        (P,) True where the parameter was a fitted variable (identifiable).
    correlation_names, correlation:
        Names and correlation matrix of the fitted kinematic parameters.
    nuisance_names, nuisance_values, nuisance_std, nuisance_fitted:
        The same for the nuisance parameters.
    residual_rms_before_mm, residual_rms_after_mm:
        RMS of the unweighted residuals (mm) at the start and at the solution.
    residuals_after:
        (m,) unweighted residuals at the solution, mm (row order of the observation model).
    iterations:
        :class:`IterationRecord` list.
    identifiability:
        The :class:`~dbbcal.identification.identifiability.IdentifiabilityResult` at nominal.
    converged, message:
        Whether the solver reports convergence, and its message.
    """

    def __repr__(self) -> str:
        fit = self.combination_fit
        k = f", {fit.k} fitted combination(s)" if fit is not None else ""
        return (f"CalibrationResult({self.method}, "
                f"{'converged' if self.converged else 'NOT converged'}{k}, "
                f"{int(np.sum(self.fitted))} of {len(self.param_names)} parameters free, "
                f"residual RMS {self.residual_rms_before_mm:.6g} -> "
                f"{self.residual_rms_after_mm:.6g} mm, {len(self.block_names)} blocks)"
                )[:MAX_REPR]

    method: str
    nominal: RobotModel
    calibrated: RobotModel
    param_names: list[str]
    nominal_values: np.ndarray
    identified_values: np.ndarray
    std: np.ndarray
    fitted: np.ndarray
    correlation_names: list[str]
    correlation: np.ndarray
    nuisance_names: list[str]
    nuisance_values: np.ndarray
    nuisance_std: np.ndarray
    nuisance_fitted: np.ndarray
    residual_rms_before_mm: float
    residual_rms_after_mm: float
    residuals_after: np.ndarray
    iterations: list[IterationRecord]
    identifiability: IdentifiabilityResult
    converged: bool
    message: str
    block_names: list[str] = field(default_factory=list)
    block_rms_after_mm: dict[str, float] = field(default_factory=dict)
    block_rms_before_mm: dict[str, float] = field(default_factory=dict)
    block_setups: dict[str, str] = field(default_factory=dict)
    combination_fit: CombinationFit | None = None
    """The :class:`~dbbcal.identification.default_fit.CombinationFit` of the default rule
    (what it fitted and why: results.json ``trust``), or None for the other rules."""
    jumps: list = field(default_factory=list)
    thermal: ThermalReport | None = None
    """The :class:`~dbbcal.identification.thermal.ThermalReport` of the campaign's repeated
    circles (``repeat_of``), or None without any."""
    families: list = field(default_factory=list)
    """The :class:`~dbbcal.identification.families.spec.FittedFamily` of every family the
    default fit accepted (empty: a geometric model); the trials are
    ``combination_fit.cv["families"]``."""
    extension_values: dict = field(default_factory=dict)
    """``{extension name: (k,) values}`` of the model's extensions at the solution
    (:mod:`dbbcal.identification.extensions`); their names and standard errors are the
    last entries of ``param_names`` and ``std``."""
    kind_weights: dict | None = None
    """A mixed campaign's weights: ``{noise group: sigma mm}`` of the second fit
    (:mod:`dbbcal.identification.kind_weights`); None for a campaign of one kind."""
    param_units: dict = field(default_factory=dict)
    """``{parameter name: unit}``: ``"mm"`` or ``"rad"`` for the robot's, what each
    extension says (``units``) for its own ("" when it says nothing)."""

    family_param_names: tuple[str, ...] = ()
    """The names among ``param_names`` of the parameter families' parameters (group
    ``"family"`` extensions: reported in their own table, not the parameter table)."""

    def unit(self, name: str) -> str:
        """The unit of a considered parameter: ``"mm"``, ``"rad"`` or an extension's."""
        if name in self.param_units:
            return self.param_units[name]
        k = self.nominal.param_index.get(name)
        return "" if k is None else ("mm" if self.nominal.is_length[k] else "rad")

    def is_length(self, name: str) -> bool:
        """True for a parameter in mm (robot lengths, tool-point offsets)."""
        return self.unit(name) == "mm"

    @property
    def trust(self):
        """Deprecated name of :attr:`combination_fit`."""
        warnings.warn("CalibrationResult.trust is deprecated; use combination_fit",
                      DeprecationWarning, stacklevel=2)
        return self.combination_fit

    @property
    def applied(self) -> bool:
        """False when the default rule found no change worth applying (cross-validation
        not lower than nominal, or nothing determined): the model is then the nominal."""
        return True if self.combination_fit is None else bool(self.combination_fit.applied)

    @property
    def held_out(self) -> dict[str, np.ndarray]:
        """``{circle name: (rows,) residual mm}`` under the cross-validation fold
        that held its set-up out, for an applied default fit; {} otherwise (then the
        report's 'after' is the in-sample prediction, and says so)."""
        if self.combination_fit is None or not self.combination_fit.applied:
            return {}
        return dict(self.combination_fit.held_out)

    @property
    def robot_params(self) -> list[int]:
        """Indices into ``param_names`` of the parameters of the parameter table: the
        robot's own and the geometric extensions' (e.g. fitted tool points); the parameter
        families' (``family_param_names``) have their own table."""
        fam = set(self.family_param_names)
        return [i for i, n in enumerate(self.param_names) if n not in fam]

    @property
    def held(self) -> list[str]:
        """Parameters held at their nominal values (not fitted)."""
        return [n for n, f in zip(self.param_names, self.fitted, strict=True) if not f]

    def centres_mm(self, by: str = "circle") -> dict[str, np.ndarray]:
        """Identified centre-ball positions ``{name: (3,) mm}`` of the dbb set-ups, keyed
        by circle (``by="circle"``, default; circles of one set-up get its centre) or by
        set-up (``by="setup"``)."""
        out: dict[str, np.ndarray] = {}
        for i, n in enumerate(self.nuisance_names):
            if ":c" in n:
                name, comp = n.rsplit(":c", 1)
                out.setdefault(name, np.zeros(3))["xyz".index(comp)] = self.nuisance_values[i]
        if by == "setup" or not self.block_setups:
            return out
        return {b: out[s].copy() for b, s in self.block_setups.items() if s in out}

    def to_json_dict(self) -> dict:
        """The ``results.json`` keys of docs/formats.md plus details."""
        params, extension_params = {}, {}
        for i, n in enumerate(self.param_names):
            entry = {
                "nominal": float(self.nominal_values[i]),
                "identified": float(self.identified_values[i]),
                "std": _num(self.std[i]),
                "fitted": bool(self.fitted[i]),
            }
            k = self.nominal.param_index.get(n)
            if k is None:                       # an extension's parameter
                extension_params[n] = dict(entry, unit=self.unit(n)) if self.unit(n) \
                    else entry
            else:
                params[n] = dict(entry, unit="mm" if self.nominal.is_length[k] else "rad")
        nuis = {n: {"value": float(v), "std": _num(s), "fitted": bool(f)}
                for n, v, s, f in zip(self.nuisance_names, self.nuisance_values,
                                      self.nuisance_std, self.nuisance_fitted, strict=True)}
        return {
            "identifiability": self.identifiability.to_json_dict(),
            "params": params,
            **({"extension_params": extension_params} if extension_params else {}),
            "residual_rms_mm": {"before": float(self.residual_rms_before_mm),
                                "after": float(self.residual_rms_after_mm)},
            "iterations": [r.to_json_dict() for r in self.iterations],
            "method": self.method,
            "converged": bool(self.converged),
            "message": self.message,
            "held_at_nominal": self.held,
            "nuisance": nuis,
            "correlation": {"names": list(self.correlation_names),
                            "matrix": [[_num(v) for v in row] for row in self.correlation]},
            "residual_rms_by_setup_mm": {
                n: {"before": float(self.block_rms_before_mm[n]),
                    "after": float(self.block_rms_after_mm[n])} for n in self.block_names},
            "applied": self.applied,
            **({"weights_by_kind_mm": dict(self.kind_weights)} if self.kind_weights else {}),
            "trust": (None if self.combination_fit is None
                      else self.combination_fit.to_json_dict()),
            "jumps": [j.to_json_dict() for j in self.jumps],
            **({} if self.thermal is None else {"thermal": self.thermal.to_json_dict()}),
            **({} if not self.families else {"families": {
                f.name: dict(f.to_toml(), in_model=bool(f.spec.in_model))
                for f in self.families}}),
        }

    def write_robot(self, path, force: bool = False) -> None:
        """Write the calibrated robot TOML (atomic; refuses an existing file unless force)."""
        check_writable(path, force)
        self.calibrated.to_toml(path, force=True)
