"""Every option of a calibration, validated once: :class:`CalibrationConfig`.

A config holds only configuration (no data, no results), in the manner of a
scikit-learn estimator's constructor: it is frozen, checked when it is made (an
:class:`~dbbcal.errors.InputError` names the field and what to give) and recorded in
``results.json`` (:meth:`CalibrationConfig.to_json_dict`). The same object is what the
front door (:func:`dbbcal.calibrate`), ``dbbcal calibrate``, the virtual cell's
experiment and the design Monte Carlo pass down to the solvers
(:func:`dbbcal.identification.identify.identify`): every solver reads the fields that
concern it, so no caller has to sort options by method.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace

from dbbcal.arguments import path_argument
from dbbcal.errors import InputError, InputTypeError
from dbbcal.identification.families.choose import LOST_MOTION_FLANKS, FamilyOptions
from dbbcal.identification.families.spec import FAMILY_NAMES
from dbbcal.identification.priors import Priors, read_priors

__all__ = ["JOINTS", "LOSSES", "METHODS", "RULES", "CalibrationConfig"]

METHODS = ("lm", "paper")
"""``"lm"``: Levenberg-Marquardt; ``"paper"``: the paper's iterative least squares."""
RULES = ("auto", "columns")
"""What LM fits (:attr:`CalibrationConfig.rule`)."""
LOSSES = ("linear", "soft_l1", "huber", "cauchy", "arctan")
"""Robust losses of the LM solver (``scipy.optimize.least_squares``)."""
JOINTS = ("log", "ik")
"""Which joints a campaign is calibrated at (:attr:`CalibrationConfig.joints`)."""


def _number(name: str, value, unit: str = "", *, optional: bool = False,
            zero: bool = False) -> None:
    """Refuse anything but a finite number > 0 (>= 0 with ``zero``; None with
    ``optional``)."""
    if optional and value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int | float) or not (
            math.isfinite(value) and (value >= 0 if zero else value > 0)):
        raise InputError(f"CalibrationConfig.{name} = {value!r}: give a "
                         f"{'non-negative' if zero else 'positive'} number"
                         f"{' of ' + unit if unit else ''}{' or None' if optional else ''}.")


def _whole(name: str, value, least: int, *, optional: bool = False) -> None:
    if optional and value is None:
        return
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise InputError(f"CalibrationConfig.{name} = {value!r}: give a whole number of at "
                         f"least {least}{' or None' if optional else ''}.")


def _columns(columns) -> tuple[str, ...]:
    """``columns`` checked: any iterable of parameter names, as a tuple."""
    try:
        names = None if isinstance(columns, str) else tuple(columns)
    except TypeError:  # not iterable (a number, a 0-d array)
        names = None
    if names is None or not all(isinstance(c, str) for c in names):
        raise InputError(f"CalibrationConfig.columns = {columns!r:.60}: give a tuple of "
                         "parameter names (e.g. ('a2', 'theta3')) or None.")
    return names


def _families(families) -> tuple[str, ...]:
    """``families`` checked: any iterable of family names, as a tuple in the order of
    trial (:data:`~dbbcal.identification.families.spec.FAMILY_NAMES`)."""
    try:
        names = None if isinstance(families, str) else tuple(families)
    except TypeError:  # not iterable
        names = None
    if names is None or not all(isinstance(f, str) for f in names):
        raise InputError(f"CalibrationConfig.families = {families!r:.60}: give a tuple of "
                         f"family names ({', '.join(FAMILY_NAMES)}), () for none.")
    return FamilyOptions(families=names).families


def _bounds(bounds) -> dict[str, tuple[float, float]]:
    """``bounds`` checked: a mapping of parameter name to a finite (low, high) pair with
    low < high (mm for lengths, rad for angles)."""
    if not isinstance(bounds, Mapping):
        raise InputError(f"CalibrationConfig.bounds = {bounds!r:.60}: give a mapping "
                         "{parameter name: (low, high)} or None.")
    checked = {}
    for name, pair in bounds.items():
        try:
            low, high = (float(v) for v in pair)
        except (TypeError, ValueError):
            raise InputError(f"CalibrationConfig.bounds[{name!r:.30}] = {pair!r:.60}: give "
                             "a pair of numbers (low, high).") from None
        if not isinstance(name, str) or not (math.isfinite(low) and math.isfinite(high)
                                             and low < high):
            raise InputError(f"CalibrationConfig.bounds[{name!r:.30}] = {pair!r:.60}: give "
                             "a parameter name and finite numbers with low < high.")
        checked[name] = (low, high)
    return checked


def _choice(name: str, value, allowed: tuple[str, ...]) -> None:
    """InputTypeError for a value that is not a string (an array would make ``in``
    ambiguous), InputError for one not in ``allowed``."""
    if not isinstance(value, str):
        raise InputTypeError(f"CalibrationConfig.{name} = {value!r:.40}: give one of "
                             f"{', '.join(repr(a) for a in allowed)}.")
    if value not in allowed:
        raise InputError(f"CalibrationConfig.{name} = {value!r}: give one of "
                         f"{', '.join(repr(a) for a in allowed)}.")


@dataclass(frozen=True)
class CalibrationConfig:
    """Every option of a calibration (mm, rad); the defaults are ``dbbcal calibrate``'s.

    What is fitted
    --------------
    method:
        ``"lm"`` (Levenberg-Marquardt) or ``"paper"`` (the paper's iterative least
        squares, :mod:`dbbcal.identification.paper_least_squares`).
    rule:
        LM: ``"auto"`` fits the leading combinations of the scaled, set-up-projected
        Jacobian that the data determine (noise estimated from the data), chosen by
        cross-validation, rigid gauge fixed (:mod:`dbbcal.identification.default_fit`);
        ``"columns"`` fits every parameter the rank analysis calls identifiable. The
        paper's method, a fixed ``noise_mm`` and ``bounds`` always use ``"columns"``
        (:attr:`effective_rule`).
    include_base_tool, columns:
        Also consider the base and tool parameters (default: the joint parameters), or an
        explicit tuple of parameter names to consider (overrides ``include_base_tool``).
    bar_offset:
        Fit one bar-length offset shared by the DBB set-ups (then a common scale of all
        lengths is not observable).
    joints:
        ``"log"``: the CSVs' q1..qN when present, else the nominal inverse kinematics of
        the commanded points; ``"ik"``: always the nominal inverse kinematics.
    sigma_dbb_mm, sigma_xy_mm, sigma_axis_mm:
        Reading standard deviations weighting the kinds against each other (mm).

    The default rule
    ----------------
    max_std_mm:
        The largest acceptable standard error of a fitted combination at the noise of the
        data (default :data:`~dbbcal.identification.combinations.DEFAULT_MAX_STD_MM`); with
        ``noise_mm``, the version-1 noise rule below.
    cross_validate, gauge, n_combinations:
        Leave-set-ups-out cross-validation, the rigid gauge fix, and a forced number of
        leading combinations (no rule, no cross-validation: the oracle of
        ``benchmarks/trust.py``).
    priors:
        Manufacturing-tolerance priors for a MAP fit (docs/formats.md "Priors"): the path
        of a priors TOML (read and checked by :meth:`resolved_priors`) or a
        :class:`~dbbcal.identification.priors.Priors`; default rule only.
    families:
        The parameter families beyond geometry the default rule tries on top of the
        chosen geometry (:mod:`dbbcal.identification.families`): names of
        :data:`~dbbcal.identification.families.spec.FAMILY_NAMES`, tried in that order;
        () for the geometry only. Default: every family (the other rules, a forced
        ``n_combinations``, ``cross_validate=False`` and priors fit none: a MAP fit has no
        prior for a family). Each is one block candidate of the selection's
        cross-validation (:mod:`dbbcal.identification.selection`).
    thermal:
        Remove the thermal growth repeated circles show from the readings before the fit
        (:mod:`dbbcal.identification.thermal`; it is reported either way).
    lost_motion_flank:
        The lost-motion family's law of a gravity-loaded joint's flank
        (:data:`~dbbcal.identification.families.choose.LOST_MOTION_FLANKS`):
        ``"superposed"`` (the default: a motion and a torque-sign term on each joint that
        holds a link's mass point) or ``"net"`` (one net-torque term, backlash with
        Coulomb friction, on each joint with a compliance pair, its friction level chosen
        from a grid; :mod:`dbbcal.identification.families.choose`).

    Identifiability
    ---------------
    noise_mm:
        The version-1 noise rule (needs ``max_std_mm``): combinations whose standard
        error at reading noise ``noise_mm`` (1 sigma) exceeds ``max_std_mm`` (at the
        arm's reach) are held at nominal.
    rtol, pose_precision_mm, length_scale_mm:
        The rank tolerance (default from the size and the pose precision), the precision
        of the poses, the characteristic length L_c (default: the campaign's reach)
        (:func:`~dbbcal.identification.identifiability.analyse_jacobian`).

    The solvers
    -----------
    loss, f_scale, bounds, max_nfev:
        LM: robust loss of ``scipy.optimize.least_squares`` and its scale (in units of the
        weighted residuals), ``{param name: (low, high)}`` bounds (mm, rad) on fitted
        parameters (rule ``"columns"`` only), the largest number of evaluations.
    eps, iterations, max_halvings, reselect:
        The paper's method: step bound max|eta| (dimensionless; None disables that
        check), number of iterations, step halvings, and whether the independent columns
        are re-determined every iteration (default: fixed on data with DBB readings,
        re-selected otherwise).

    The run
    -------
    range_mm:
        DBB measuring range, +-mm (readings beyond it are refused when a campaign is read).
    strict:
        :func:`dbbcal.calibrate` raises on an implausible result (parameter changes beyond
        5 mm or 1 deg, centre balls beyond 5 mm) instead of only warning.
    """

    method: str = "lm"
    include_base_tool: bool = False
    bar_offset: bool = False
    loss: str = "linear"
    eps: float | None = 0.01
    iterations: int = 10
    joints: str = "log"
    rule: str = "auto"
    noise_mm: float | None = None
    max_std_mm: float | None = None
    pose_precision_mm: float = 1e-6
    range_mm: float = 1.0
    strict: bool = False
    priors: str | Priors | None = None
    columns: tuple[str, ...] | None = None
    sigma_dbb_mm: float = 1.0
    sigma_xy_mm: float = 1.0
    sigma_axis_mm: float = 1.0
    cross_validate: bool = True
    gauge: bool = True
    n_combinations: int | None = None
    rtol: float | None = None
    length_scale_mm: float | None = None
    f_scale: float = 1.0
    bounds: Mapping[str, tuple[float, float]] | None = None
    max_nfev: int | None = None
    max_halvings: int = 10
    reselect: bool | None = None
    families: tuple[str, ...] = FAMILY_NAMES
    thermal: bool = False
    lost_motion_flank: str = "superposed"

    def __post_init__(self) -> None:
        _choice("method", self.method, METHODS)
        _choice("rule", self.rule, RULES)
        _choice("loss", self.loss, LOSSES)
        _choice("joints", self.joints, JOINTS)
        _choice("lost_motion_flank", self.lost_motion_flank, LOST_MOTION_FLANKS)
        if self.loss != "linear" and self.method == "paper":
            raise InputError(f"CalibrationConfig.loss = {self.loss!r} applies to method "
                             "'lm' only; the paper's method has no robust loss.")
        object.__setattr__(self, "families", _families(self.families))
        for name in ("include_base_tool", "bar_offset", "strict", "cross_validate", "gauge",
                     "thermal"):
            if not isinstance(getattr(self, name), bool):
                raise InputTypeError(f"CalibrationConfig.{name} = {getattr(self, name)!r:.40}: "
                                     "give True or False.")
        if self.reselect is not None and not isinstance(self.reselect, bool):
            raise InputError(f"CalibrationConfig.reselect = {self.reselect!r}: give True, "
                             "False or None.")
        _whole("iterations", self.iterations, 1)
        _whole("max_halvings", self.max_halvings, 0)
        _whole("n_combinations", self.n_combinations, 0, optional=True)
        _whole("max_nfev", self.max_nfev, 1, optional=True)
        _number("eps", self.eps, optional=True)
        _number("pose_precision_mm", self.pose_precision_mm, "mm")
        _number("range_mm", self.range_mm, "mm")
        _number("noise_mm", self.noise_mm, "mm", optional=True)
        _number("max_std_mm", self.max_std_mm, "mm", optional=True)
        _number("rtol", self.rtol, optional=True, zero=True)
        _number("length_scale_mm", self.length_scale_mm, "mm", optional=True)
        _number("f_scale", self.f_scale)
        for name in ("sigma_dbb_mm", "sigma_xy_mm", "sigma_axis_mm"):
            _number(name, getattr(self, name), "mm")
        if self.noise_mm is not None and self.max_std_mm is None:
            raise InputError("CalibrationConfig: noise_mm needs max_std_mm: the noise rule "
                             "holds the combinations whose standard error at that noise "
                             "exceeds max_std_mm; give both, or neither.")
        if self.columns is not None:
            object.__setattr__(self, "columns", _columns(self.columns))
        if self.bounds is not None:
            object.__setattr__(self, "bounds", _bounds(self.bounds))
        if isinstance(self.priors, os.PathLike):  # recorded as text in results.json
            object.__setattr__(self, "priors", str(path_argument(self.priors, "priors")))
        if self.priors is not None:
            if not isinstance(self.priors, str | Priors):
                raise InputError(f"CalibrationConfig.priors = {self.priors!r}: give the path "
                                 "of a priors TOML, a Priors object or None.")
            if self.effective_rule != "auto":
                raise InputError(f"CalibrationConfig.priors = {self.priors!r}: priors are "
                                 "used by the default rule only (method 'lm', rule 'auto', "
                                 "without noise_mm or bounds).")

    @property
    def effective_rule(self) -> str:
        """The rule the identification uses: ``rule`` for LM without ``noise_mm`` and
        ``bounds``, else ``"columns"``."""
        if self.method == "lm" and self.noise_mm is None and not self.bounds:
            return self.rule
        return "columns"

    def family_options(self):
        """The :class:`~dbbcal.identification.families.choose.FamilyOptions` the
        identification tries, or None for none: the default rule with its
        cross-validation only (a family is accepted only if cross-validation accepts it;
        a forced ``n_combinations``, ``cross_validate=False`` or priors try none)."""
        judged = (self.effective_rule == "auto" and self.cross_validate
                  and self.n_combinations is None and self.priors is None)
        fams = self.families if judged else ()
        if not fams and not self.thermal:
            return None
        return FamilyOptions(families=fams, thermal=self.thermal,
                             lost_motion_flank=self.lost_motion_flank)

    def resolved_priors(self) -> Priors | None:
        """The priors as an object (a path is read and checked here: a bad file is an
        :class:`~dbbcal.errors.InputError` naming it)."""
        if isinstance(self.priors, str):
            return read_priors(self.priors)
        return self.priors

    def replace(self, **changes) -> CalibrationConfig:
        """A copy with ``changes`` (validated again); an unknown name is refused."""
        known = [f.name for f in fields(self)]
        unknown = sorted(set(changes) - set(known))
        if unknown:
            raise InputError(f"CalibrationConfig has no option {unknown[0]!r}; options: "
                             f"{', '.join(known)}.")
        return replace(self, **changes)

    @classmethod
    def build(cls, config: CalibrationConfig | None = None, **changes) -> CalibrationConfig:
        """``config`` (default the defaults) with ``changes``; a ``method`` of None is
        ignored (the caller did not choose one)."""
        base = cls() if config is None else config
        if not isinstance(base, CalibrationConfig):
            raise InputError(f"config: expected a dbbcal.CalibrationConfig, got "
                             f"{type(base).__name__}.")
        if "method" in changes and changes["method"] is None:
            changes.pop("method")
        return base.replace(**changes) if changes else base

    def to_json_dict(self) -> dict:
        """Every option, as recorded in ``results.json`` (``config``): strict JSON (the
        priors as their source, bounds as lists)."""
        d = asdict(self)
        d["families"] = list(self.families)
        if isinstance(self.priors, Priors):
            d["priors"] = self.priors.source
        if self.columns is not None:
            d["columns"] = list(self.columns)
        if self.bounds is not None:
            d["bounds"] = {k: [float(v[0]), float(v[1])] for k, v in self.bounds.items()}
        return d

    def analysis_options(self) -> dict:
        """Keyword arguments of
        :func:`dbbcal.identification.identifiability.identifiability` for this config."""
        noise_rule = self.noise_mm is not None
        return {"noise_mm": self.noise_mm,
                "max_std_mm": self.max_std_mm if noise_rule else None,
                "pose_precision_mm": self.pose_precision_mm}

    def __repr__(self) -> str:
        changed = [f"{f.name}={getattr(self, f.name)!r}" for f in fields(self)
                   if getattr(self, f.name) != f.default]
        return f"CalibrationConfig({', '.join(changed)})"
