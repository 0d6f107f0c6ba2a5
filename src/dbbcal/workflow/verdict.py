"""One verdict: what a calibration (or a verification) delivered, judged once.

The exit code of ``dbbcal calibrate``, the ``status`` and ``warnings`` of its
results.json, the API's :class:`~dbbcal.workflow.results.Calibration` (``applied``,
``worse``, ``warnings``, ``refused``) and the first lines of the report are all read from
one :class:`Verdict`, made once by :func:`judge_calibration`; ``dbbcal verify`` and the
demo judge their measured figures with :func:`judge_classes`.

A verdict judges **classes** of figures (:class:`JudgedClass`): one figure before and
after over some members, e.g. the in-sample residual RMS, the held-out residual RMS of the
cross-validation, ISO 230-4 G and the paper's RE of each direction's circles (each
circle a member), the set-ups' hysteresis H, an interferometer line's residual, a
verification's mean RE and its spread. A class **got worse** when its figure after
exceeds its figure before, or a member's does (by more than :data:`WORSE_RTOL`, so that
equal figures rounded apart are not a worsening); each class that got worse is one
warning, in every place warnings are shown. Other parts of a calibration (parameter
families, pose kinds, the cross-validation curve) hand their own classes in
(``extra_classes``): a verdict is a list of judged classes plus the plausibility checks.

Changes are signed one way everywhere (:func:`change_pct`, :func:`format_change`):
``100 (after - before) / before``, so a reduction of the error is negative, "-12.3 %".
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

__all__ = [
    "CHANGE_SIGN_NOTE",
    "WORSE_RTOL",
    "JudgedClass",
    "Verdict",
    "change_pct",
    "format_change",
    "is_worse",
    "judge_calibration",
    "judge_classes",
    "refusal",
]

WORSE_RTOL = 1e-9
"""A figure after counts as worse than before when it exceeds it by more than this
fraction: two figures that are equal up to rounding (1e-16 relative per operation, some
hundreds of operations) are not a worsening, any real change (a tenth of a nanometre on a
millimetre) is."""

CHANGE_SIGN_NOTE = ("changes are after relative to before, 100 (after - before) / before: "
                    "-x % means the error fell by x %")
"""The one sentence that says what the sign of a change means (printed once per output)."""


def change_pct(before: float | None, after: float | None) -> float | None:
    """``100 (after - before) / before`` (negative: the figure fell), or None when either
    is missing or ``before`` is 0 (no relative change is defined)."""
    if before is None or after is None:
        return None
    before, after = float(before), float(after)
    if before == 0 or not (math.isfinite(before) and math.isfinite(after)):
        return None
    return 100.0 * (after - before) / before


def format_change(pct: float | None) -> str:
    """A change as ``"-12.3 %"`` / ``"+4.0 %"`` (always signed); None as ``"n/a"``."""
    return "n/a" if pct is None else f"{pct:+.1f} %"


def is_worse(before: float | None, after: float | None) -> bool:
    """``after`` exceeds ``before`` by more than :data:`WORSE_RTOL` (False when either is
    missing)."""
    if before is None or after is None:
        return False
    return float(after) > float(before) * (1.0 + WORSE_RTOL)


def _um(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{1e3 * v:.2f} um"


@dataclass(frozen=True)
class JudgedClass:
    """One class of figures judged before -> after (lengths mm).

    Attributes
    ----------
    kind:
        What is judged: ``"residuals"`` (in-sample residual RMS), ``"held-out"`` (the
        cross-validation's held-out residual RMS), ``"circles"`` (G or RE of the circles
        of a direction, or of all), ``"set-ups"`` (hysteresis H), ``"line"`` (an
        interferometer line), ``"figure"`` (a verification figure: mean RE, its spread, a
        range), ``"poses"``; other parts add their own (``"family"``, ``"pose kind"``).
    figure, scope:
        The figure (``"G"``, ``"RE"``, ``"H"``, ``"residual RMS"``, ``"std of RE"``) and
        over what (``"CW circles"``, ``"set-ups"``, ``"line X"``).
    before, after:
        The figure (a mean over the members, where there are members) before and after;
        None when not known.
    members:
        How many members the class has (0: a single figure).
    worse_members:
        The members whose own figure got worse.
    after_source:
        What "after" is: ``"measured"``, ``"predicted, held out"``, ``"predicted,
        in-sample"``, ``"cross-validated"``.
    refuses:
        A worsening of this class refuses the model (the in-sample residuals: a fit never
        makes them worse unless it failed), beside being a warning.
    """

    kind: str
    figure: str
    scope: str
    before: float | None
    after: float | None
    members: int = 0
    worse_members: tuple[str, ...] = ()
    after_source: str = "measured"
    refuses: bool = False

    @property
    def change_pct(self) -> float | None:
        """The signed relative change of the figure, % (:func:`change_pct`)."""
        return change_pct(self.before, self.after)

    @property
    def figure_worse(self) -> bool:
        """The class's own figure (the mean, where there are members) got worse."""
        return is_worse(self.before, self.after)

    @property
    def worse(self) -> bool:
        """The figure or any member got worse."""
        return self.figure_worse or bool(self.worse_members)

    def sentence(self) -> str:
        """What got worse, in one sentence ("" when nothing did)."""
        if not self.worse:
            return ""
        parts = []
        if self.worse_members:
            parts.append(f"{self.figure} got worse on {len(self.worse_members)} of "
                         f"{self.members} {self.scope}")
        if self.figure_worse:
            what = (f"the mean {self.figure} of the {self.scope}" if self.members
                    else f"{self.figure} of {self.scope}")
            parts.append(f"{what} got worse: {_um(self.before)} -> {_um(self.after)} "
                         f"({format_change(self.change_pct)})")
        return "; ".join(parts) + f" ({self.after_source})"

    def __repr__(self) -> str:
        return (f"JudgedClass({self.figure} of {self.scope}: {_um(self.before)} -> "
                f"{_um(self.after)} {self.after_source}"
                + (", WORSE" if self.worse else "") + ")")

    def to_json_dict(self) -> dict:
        return {"kind": self.kind, "figure": self.figure, "scope": self.scope,
                "before_mm": self.before, "after_mm": self.after,
                "change_pct": self.change_pct, "members": self.members,
                "worse_members": list(self.worse_members), "after_source": self.after_source,
                "worse": self.worse, "warning": self.sentence()}


STATES = ("calibrated", "not-applied", "refused", "failed")
"""The states of a calibration's verdict: the model was written (``calibrated``, exit 0);
the default rule found no change that lowers the held-out error (``not-applied``); the
result must not be used (``refused``: no convergence, residuals worse, or any warning
under ``--strict``); the identification failed (``failed``). Every state but the first
exits 1 and writes no model."""


@dataclass(frozen=True)
class Verdict:
    """The one judgement of a calibration or verification (module docstring).

    ``state`` one of :data:`STATES` (a verification's is ``"verified"``), ``classes``
    every :class:`JudgedClass`, ``plausibility`` the plausibility warnings
    (:func:`~dbbcal.workflow.plausibility.plausibility_warnings`), ``refusal`` why no
    model may be written ("" when it may).
    """

    state: str
    classes: tuple[JudgedClass, ...] = ()
    plausibility: tuple[str, ...] = ()
    refusal: str = ""

    @property
    def worse(self) -> tuple[JudgedClass, ...]:
        """The classes that got worse."""
        return tuple(c for c in self.classes if c.worse)

    @property
    def warnings(self) -> tuple[str, ...]:
        """Every warning: the plausibility warnings, then one per class that got worse."""
        return tuple(self.plausibility) + tuple(c.sentence() for c in self.worse)

    @property
    def model_written(self) -> bool:
        """The model may be used (and ``dbbcal calibrate`` writes it)."""
        return self.state in ("calibrated", "verified")

    @property
    def exit_code(self) -> int:
        """0 when the model was written (calibrate) or verified, else 1."""
        return 0 if self.model_written else 1

    def line(self) -> str:
        """The verdict in one line: the state, the exit code, how many warnings (they are
        listed in :attr:`warnings`) or why no model was written."""
        n = len(self.warnings)
        tail = f"{n} warning(s)" if n else "no warnings"
        if self.state == "calibrated":
            return f"calibrated (exit 0): the model was written; {tail}"
        if self.model_written:
            return f"{self.state} (exit 0); {tail}"
        return f"{self.state} (exit {self.exit_code}): no model written: {self.refusal}"

    def status(self, result=None) -> dict:
        """The ``status`` of results.json: ``ok`` (the model was written), ``state``,
        ``exit_code``, ``verdict`` (:meth:`line`), ``warnings``, ``worse`` (the classes
        that got worse), ``model_written``, ``why_no_model`` when refused, and from
        ``result`` (a CalibrationResult) ``converged`` and ``message``."""
        out = {"ok": self.model_written, "state": self.state, "exit_code": self.exit_code,
               "verdict": self.line(), "warnings": list(self.warnings),
               "worse": [c.to_json_dict() for c in self.worse],
               "model_written": self.model_written}
        if result is not None:
            out.update(converged=bool(result.converged), message=result.message)
        if self.refusal:
            out["why_no_model"] = self.refusal
        return out

    def __repr__(self) -> str:
        text = f"Verdict({self.state}, {len(self.classes)} classes judged"
        if self.worse:
            text += f", {len(self.worse)} worse"
        if self.plausibility:
            text += f", {len(self.plausibility)} plausibility warning(s)"
        return text + ")"

    def to_json_dict(self) -> dict:
        return {"state": self.state, "refusal": self.refusal,
                "warnings": list(self.warnings),
                "classes": [c.to_json_dict() for c in self.classes]}


def judge_classes(classes: Iterable[JudgedClass], state: str = "verified",
                  plausibility: Sequence[str] = ()) -> Verdict:
    """A verdict of measured figures (verification, demo): no refusal, a warning per
    class that got worse."""
    return Verdict(state, tuple(classes), tuple(plausibility))


def refusal(result, classes: Sequence[JudgedClass] | None = None,
            warnings: Sequence[str] = (), *, strict: bool = False,
            method: str | None = None) -> tuple[str, str]:
    """``(state, why)`` of a calibration ``result``: ``("not-applied", why)`` when the
    default rule applied nothing, ``("refused", why)`` when the solver did not converge,
    a refusing class of ``classes`` got worse (default: the in-sample residuals alone) or,
    with ``strict``, there is any warning; else ``("calibrated", "")``."""
    method = method or result.method
    if classes is None:
        classes = [JudgedClass("residuals", "residual RMS", "all readings",
                               float(result.residual_rms_before_mm),
                               float(result.residual_rms_after_mm),
                               after_source="in-sample", refuses=True)]
    if not result.applied:
        reason = result.combination_fit.reason if result.combination_fit is not None else ""
        return "not-applied", "not-applied" + (f": {reason}" if reason else "")
    if not result.converged:
        return "refused", f"the {method} solver did not converge ({result.message})"
    for c in classes:
        if c.refuses and c.worse:
            return "refused", (f"the fit made the {c.figure} worse ({_um(c.before)} -> "
                               f"{_um(c.after)})")
    if strict and warnings:
        return "refused", "warnings under --strict: " + "; ".join(warnings)
    return "calibrated", ""


def judge_calibration(result, classes: Iterable[JudgedClass], plausibility: Sequence[str],
                      *, strict: bool = False, method: str | None = None,
                      extra_classes: Iterable[JudgedClass] = ()) -> Verdict:
    """The verdict of a calibration ``result`` (a
    :class:`~dbbcal.identification.identify.CalibrationResult`) from its judged
    ``classes`` (:func:`dbbcal.workflow.judged.calibration_classes`), the plausibility
    warnings and the classes other parts judged (``extra_classes``).

    The state: ``not-applied`` when the default rule applied nothing, ``refused`` when
    the solver did not converge, a refusing class got worse (the in-sample residuals) or,
    with ``strict``, there is any warning; else ``calibrated``.
    """
    allc = (*tuple(classes), *tuple(extra_classes))
    warnings = (*tuple(plausibility), *(c.sentence() for c in allc if c.worse))
    state, why = refusal(result, allc, warnings, strict=strict, method=method)
    return Verdict(state, allc, tuple(plausibility), why)
