"""The parameters as fitted: the fitted combinations, and the parameter changes they imply.

A ball-bar campaign determines combinations of parameters, not parameters
(:mod:`dbbcal.identification.combinations`). The default fit adjusts the leading k of
them; every parameter change it reports is the minimum-norm split of those k values over
the parameters that load on them, i.e. an **effective** change: another split with the
same combinations fits the data as well (``a3`` and ``a4`` loading equally on every
combination both move by the same amount).

What this module states, for the report, results.json and the API:

* per fitted combination (:class:`FittedCombination`): its value and standard error
  (mm of tool displacement at the arm's reach ``L_c``, the set-up-clustered standard
  error where the fit has one), its loadings, and what it does physically: the tool
  displacement it makes over the campaign's own poses (per mm of the combination, at the
  nominal model), split into radial (the reach, from joint 1's axis), tangential (about
  joint 1's axis) and vertical parts;
* per parameter (:class:`ParameterChange`): its status, one of

  ``effective``
      moved by the fitted combinations by more than 2 standard errors and more than
      numerical noise (:data:`NUMERICAL_NOISE_MM`);
  ``fitted``
      the same for a fit of individual parameters (``rule="columns"``, the paper's
      method): the parameter itself was a column of the fit;
  ``not determined``
      in a fitted combination (or a fitted column), but its change is within 2
      standard errors, below numerical noise, or has no standard error: shown without a
      change;
  ``held``
      not fitted (no loading on any fitted combination, or held at nominal): shown
      without a change, whatever rounding left in its value; ``placement`` when such a
      parameter was moved by the model's rigid placement (the gauge), above numerical
      noise.

Nothing held is shown as moved: a change is shown only with ``effective`` or ``fitted``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "NUMERICAL_NOISE_MM",
    "FittedCombination",
    "FittedParameters",
    "ParameterChange",
    "ParameterEstimate",
    "centre_fitted",
    "fitted_parameters",
]

NUMERICAL_NOISE_MM = 1e-9
"""Changes below this (mm for lengths; rad times ``L_c`` for angles; an extension's
parameter in its own unit) are numerical noise:
a parameter of about 1000 mm is represented to 1e-13 mm, the solver and the gauge leave
changes of up to 1e-11 mm on parameters nothing moves (measured: d1 and d6 of the example
campaign, 2e-12 mm); the floor is 100 times that and 1e5 times below the 0.1 um a ball bar
resolves."""
LOADING_TOL = 1e-3
"""A parameter loads on a combination when its scaled loading exceeds this fraction of the
combination's largest (as :meth:`~dbbcal.identification.combinations.CombinationBasis.
loadings`)."""
POSE_STRIDE = 10
"""Every 10th reading's pose of each circle describes a combination's tool displacement
(hundreds of poses per campaign; the displacement is smooth along a circle)."""


class ParameterEstimate(tuple):
    """``(value, std)`` of one parameter (mm or rad; std None when it has none)."""

    __slots__ = ()

    def __new__(cls, value: float, std: float | None):
        return super().__new__(cls, (float(value), None if std is None else float(std)))

    @property
    def value(self) -> float:
        return self[0]

    @property
    def std(self) -> float | None:
        return self[1]

    def __repr__(self) -> str:
        sd = "-" if self.std is None else f"{self.std:.3g}"
        return f"ParameterEstimate({self.value:.9g}, std {sd})"


@dataclass(frozen=True)
class FittedCombination:
    """One fitted combination (lengths mm, angles rad).

    ``index`` (1-based, the fit's order), ``value_mm`` and ``std_mm`` (mm of tool
    displacement at ``L_c``; std None when the fit has none), ``loadings`` ``{parameter:
    physical change per mm of the combination}`` (signed as the fit's basis, whose largest
    scaled loading is positive: results.json ``trust.combinations``), ``displacement``
    ``{"radial", "tangential", "vertical", "rms"}``: the RMS tool displacement over the
    campaign's poses per mm of the combination (mm/mm) and its three parts, ``meaning`` a
    sentence of both."""

    index: int
    value_mm: float
    std_mm: float | None
    loadings: dict[str, float] = field(repr=False)
    displacement: dict[str, float] = field(repr=False)
    meaning: str = field(repr=False, default="")

    @property
    def determined(self) -> bool:
        """The value exceeds 2 standard errors."""
        return self.std_mm is not None and abs(self.value_mm) > 2.0 * self.std_mm

    def __repr__(self) -> str:
        sd = "-" if self.std_mm is None else f"{1e3 * self.std_mm:.2f}"
        return (f"FittedCombination({self.index}: {1e3 * self.value_mm:+.2f} +- {sd} um, "
                f"{len(self.loadings)} parameters)")

    def to_json_dict(self) -> dict:
        return {"index": self.index, "value_mm": self.value_mm, "std_mm": self.std_mm,
                "determined": self.determined, "loadings": dict(self.loadings),
                "displacement_per_mm": dict(self.displacement), "meaning": self.meaning}


@dataclass(frozen=True)
class ParameterChange:
    """One parameter's status and the change shown for it (module docstring): ``change``
    and ``std`` in mm or rad, ``change`` None unless the status is ``effective`` or
    ``fitted``; ``combinations`` the fitted combinations it loads on; ``why`` the reason
    of a status other than ``effective``/``fitted``."""

    name: str
    unit: str
    nominal: float
    value: float
    change: float | None
    std: float | None
    status: str
    combinations: tuple[int, ...] = ()
    why: str = ""

    def __repr__(self) -> str:
        if self.change is None:
            return f"ParameterChange({self.name}: {self.status})"
        return f"ParameterChange({self.name}: {self.change:+.4g} {self.unit}, {self.status})"

    def to_json_dict(self) -> dict:
        return {"unit": self.unit, "nominal": self.nominal, "value": self.value,
                "change": self.change, "std": self.std, "status": self.status,
                "combinations": list(self.combinations), "why": self.why}


@dataclass(frozen=True)
class FittedParameters:
    """The fitted combinations and the parameter changes they imply (module docstring).

    ``params`` maps each parameter's name to its (value, std)
    (:class:`ParameterEstimate`)."""

    rule: str
    length_scale_mm: float
    combinations: tuple[FittedCombination, ...]
    changes: tuple[ParameterChange, ...]
    centres_fitted: dict = field(default_factory=dict, repr=False)
    """:func:`centre_fitted` of the result: which centre coordinates the fit moved."""

    @property
    def params(self) -> dict[str, ParameterEstimate]:
        """``{name: (value, std)}``: the value in the calibrated model (mm, rad) and its
        standard error (None without one, and for a held parameter)."""
        return {c.name: ParameterEstimate(c.nominal if c.status == "held" else c.value,
                                          None if c.status in ("held", "placement")
                                          else c.std) for c in self.changes}

    def by_status(self, status: str) -> list[str]:
        return [c.name for c in self.changes if c.status == status]

    def change(self, name: str) -> ParameterChange:
        for c in self.changes:
            if c.name == name:
                return c
        raise KeyError(f"no parameter {name!r}")

    def __repr__(self) -> str:
        moved = len(self.by_status("effective")) + len(self.by_status("fitted"))
        return (f"FittedParameters({len(self.combinations)} fitted combination(s), {moved} "
                f"parameter change(s) shown, {len(self.by_status('not determined'))} not "
                f"determined, {len(self.by_status('held'))} held)")

    def to_json_dict(self) -> dict:
        return {"rule": self.rule, "length_scale_mm": self.length_scale_mm,
                "combinations": [c.to_json_dict() for c in self.combinations],
                "parameters": {c.name: c.to_json_dict() for c in self.changes},
                "statuses": ("effective: moved by the fitted combinations (the minimum-norm "
                             "split; another split fits as well); fitted: a column of the "
                             "fit; not determined: within 2 standard errors or below "
                             "numerical noise; held: not fitted")}


def _poses(campaign) -> np.ndarray:
    """(N, n) joints (rad) of every POSE_STRIDE-th reading of the campaign's circles and
    of every pose of its pose sets."""
    qs = [np.asarray(c.joints_rad, float)[::POSE_STRIDE] for c in campaign.circles
          if getattr(c, "joints_rad", None) is not None]
    model = campaign.robot
    for s in getattr(campaign, "poses", ()):
        deg = np.asarray(s.joints_deg, float)
        qs.append(np.where(model.prismatic, deg, np.radians(deg)))
    return np.vstack(qs) if qs else np.zeros((0, campaign.robot.n_joints))


def _displacement(model, q: np.ndarray, dx: np.ndarray) -> dict[str, float]:
    """RMS tool displacement (mm per unit of ``dx``) over the poses ``q``, split into
    radial, tangential (about the base z axis) and vertical parts."""
    if q.shape[0] == 0:
        return {}
    d = model.param_jacobian(q) @ dx                      # (N, 3)
    p = model.fk_positions(q)
    rho = np.hypot(p[:, 0], p[:, 1])
    ok = rho > 1e-9
    r_hat = np.zeros((q.shape[0], 3))
    r_hat[ok, 0], r_hat[ok, 1] = p[ok, 0] / rho[ok], p[ok, 1] / rho[ok]
    t_hat = np.stack([-r_hat[:, 1], r_hat[:, 0], np.zeros(q.shape[0])], axis=1)
    parts = {"radial": np.sum(d * r_hat, axis=1), "tangential": np.sum(d * t_hat, axis=1),
             "vertical": d[:, 2]}
    out = {k: float(np.sqrt(np.mean(v ** 2))) for k, v in parts.items()}
    out["rms"] = float(np.sqrt(np.mean(np.sum(d ** 2, axis=1))))
    return out


def _term(name: str, w: float, unit: str) -> str:
    if unit == "rad":
        return f"{math.degrees(w):+.3g} deg {name}"
    return f"{w:+.3g} {unit or 'mm'} {name}"


def _meaning(loadings: dict[str, float], disp: dict[str, float], units: dict[str, str]
             ) -> str:
    lead = sorted(loadings.items(), key=lambda kv: -abs(kv[1]))[:4]
    terms = " ".join(_term(n, w, units[n]) for n, w in lead)
    more = len(loadings) - len(lead)
    text = f"moves {terms}" + (f" and {more} more" if more > 0 else "") + " per mm"
    if disp:
        total = sum(disp[k] ** 2 for k in ("radial", "tangential", "vertical")) or 1.0
        shares = sorted(((disp[k] ** 2 / total, k) for k in ("radial", "tangential",
                                                              "vertical")), reverse=True)
        words = {"radial": "radially (the reach)", "tangential": "tangentially (about "
                 "joint 1's axis)", "vertical": "vertically (the height)"}
        text += (f"; over the campaign's poses it moves the tool {disp['rms']:.2f} mm RMS "
                 f"per mm, {100 * shares[0][0]:.0f} % {words[shares[0][1]]}")
        if shares[1][0] >= 0.1:
            text += f", {100 * shares[1][0]:.0f} % {words[shares[1][1]]}"
    return text


def _combinations(result, campaign) -> list[FittedCombination]:
    tr = result.combination_fit
    basis, names = tr.basis, list(tr.names)
    z = np.zeros(0) if tr.z is None else np.asarray(tr.z, float)
    model = result.nominal
    q = _poses(campaign)
    units = {n: result.unit(n) for n in names}
    out = []
    for i in range(min(tr.k, z.size)):
        # the fit's own sign (its basis has the largest scaled loading positive), so that
        # value and loadings read as results.json trust.combinations
        v = np.asarray(basis.v[:, i], float) * np.asarray(basis.scale, float)
        value = float(z[i])
        vs = np.abs(basis.v[:, i])
        big = vs > LOADING_TOL * vs.max()
        loadings = {n: float(v[j]) for j, n in enumerate(names) if big[j]}
        dx = np.zeros(len(model.params))
        for j, n in enumerate(names):
            if n in model.param_index:
                dx[model.param_index[n]] = v[j]
        disp = _displacement(model, q, dx)
        std = None
        if tr.covariance is not None and tr.covariance.shape[0] > i:
            std = float(np.sqrt(max(tr.covariance[i, i], 0.0)))
        elif tr.std_random is not None:
            std = float(tr.std_random[i])
        out.append(FittedCombination(i + 1, value, std if std is None or math.isfinite(std)
                                     else None, loadings, disp,
                                     _meaning(loadings, disp, units)))
    return out


def _status(fitted: bool, loaded: bool, change: float, std: float | None, scale: float
            ) -> tuple[str, str]:
    noise = abs(change) * scale < NUMERICAL_NOISE_MM
    if not fitted or not loaded:
        if not noise:
            return "placement", ("not fitted; moved with the model's rigid placement "
                                 "(the gauge), which ball-bar data do not determine")
        return "held", "not fitted: at its nominal value"
    if noise:
        return "not determined", "its change is numerical noise"
    if std is None:
        return "not determined", "no standard error"
    if abs(change) <= 2.0 * std:
        return "not determined", "its change is within 2 standard errors"
    return "", ""


def fitted_parameters(result, campaign) -> FittedParameters:
    """The :class:`FittedParameters` of a calibration ``result`` (a
    :class:`~dbbcal.identification.identify.CalibrationResult`) on its (resolved)
    ``campaign``."""
    tr = result.combination_fit
    combos = _combinations(result, campaign) if tr is not None and result.applied else []
    loaded = {n: tuple(c.index for c in combos if n in c.loadings) for n in result.param_names}
    lc = float(tr.basis.length_scale_mm) if tr is not None else 1000.0
    moved_status = "effective" if tr is not None else "fitted"
    changes = []
    for i, n in enumerate(result.param_names):
        unit = result.unit(n) or "mm"
        nom, val = float(result.nominal_values[i]), float(result.identified_values[i])
        sd = float(result.std[i]) if np.isfinite(result.std[i]) else None
        in_fit = bool(result.fitted[i]) and (bool(loaded[n]) if tr is not None else True)
        status, why = _status(bool(result.fitted[i]), in_fit, val - nom, sd,
                              lc if unit == "rad" else 1.0)
        status = status or moved_status
        shown = val - nom if status in ("effective", "fitted") else None
        changes.append(ParameterChange(n, unit, nom, val, shown, sd, status, loaded[n], why))
    rule = "combinations" if tr is not None else "columns"
    return FittedParameters(rule, lc, tuple(combos), tuple(changes), centre_fitted(result))


def centre_fitted(result) -> dict[str, tuple[bool, bool, bool]]:
    """``{circle: (x, y, z) fitted}`` of each circle's centre ball (its set-up's
    ``cx``, ``cy``, ``cz``): a coordinate not fitted is held, and is shown as held even
    where the model's rigid placement (the gauge) moved it with the model."""
    by_setup: dict[str, list[bool]] = {}
    for n, f in zip(result.nuisance_names, result.nuisance_fitted, strict=True):
        if ":c" in n:
            name, comp = n.rsplit(":c", 1)
            if comp in ("x", "y", "z"):
                by_setup.setdefault(name, [False, False, False])["xyz".index(comp)] = bool(f)
    setups = dict(result.block_setups or {})
    out = {}
    for block in result.block_names:
        flags = by_setup.get(setups.get(block, block))
        if flags is not None:
            out[block] = tuple(flags)
    return out
