"""The ranked diagnostics of a campaign's circles as measured ("before"): per circle, and
per set-up for the runs of one circle in both directions together (the CCW/CW pair: servo
mismatch needs it). Computed here, rendered by :mod:`dbbcal.report.setup_pages`.

The robot is the campaign's nominal model (its joint Jacobian maps the joint-level effects
to the bar, :mod:`dbbcal.workflow.circle_diagnostics`); the joints are those of the
samples, logged or the nominal inverse kinematics of the commanded points. The runs of a
set-up that are one circle (same centre ball, plane, tool orientation and bar length) are
diagnosed together; a designed set-up with several circles gets one list per circle and
one per such pair.

A circle measured more densely than :data:`THIN_ABOVE_PER_DEG` readings per degree of bar
travel (full-rate data: 1 kHz is about 26 per degree at the paper's feed) is diagnosed on
every k-th reading, k the whole number of readings per degree, so at about one reading
per degree (the density of ``dbbcal simulate campaign``'s default 360 per turn, and of
the paper's files): the diagnosis costs grow with the readings and the harmonics, lost
motion and servo terms it fits are smooth over a degree. The cyclic-error search then
reaches the orders such a file reaches (a quarter period per reading). The calibration
itself uses every reading.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dbbcal.errors import InputError
from dbbcal.metrology.cyclic_search import SharedExponentials
from dbbcal.metrology.effect_ranking import EffectRanking
from dbbcal.reprs import compact_repr
from dbbcal.workflow.circle_diagnostics import rank_runs, run_signals

__all__ = ["THIN_ABOVE_PER_DEG", "SetupDiagnostics", "setup_diagnostics", "thinning_stride"]

THIN_ABOVE_PER_DEG = 2.0
"""Circles with more readings per degree of bar travel are diagnosed on every k-th one."""


@dataclass
class SetupDiagnostics:
    """The ranked lists of one set-up (um).

    ``runs``: circle name -> :class:`~dbbcal.metrology.effect_ranking.EffectRanking` of
    that run; ``pairs``: (circle names, ranking of those runs together); ``skipped``:
    circle name -> why it has no list.
    """

    __repr__ = compact_repr

    name: str
    runs: dict[str, EffectRanking] = field(default_factory=dict)
    pairs: list[tuple[list[str], EffectRanking]] = field(default_factory=list)
    skipped: dict[str, str] = field(default_factory=dict)

    def to_json_dict(self) -> dict:
        return {"setup": self.name,
                "runs": {k: v.to_dict() for k, v in self.runs.items()},
                "pairs": [{"circles": names, "ranked": r.to_dict()} for names, r in self.pairs],
                "skipped": dict(self.skipped)}


def _geometry(c, bar_length_mm: float) -> tuple:
    frame = np.asarray(c.frame if c.frame is not None else np.eye(3), float)
    return (tuple(np.round(np.asarray(c.centre_mm, float), 6)), tuple(np.round(frame, 9).ravel()),
            tuple(np.round(np.asarray(c.tool_rpy_deg, float), 6)),
            round(float(c.length(bar_length_mm)), 9))


def setup_diagnostics(campaign, setups) -> list[SetupDiagnostics]:
    """The :class:`SetupDiagnostics` of every set-up (``setups``: the
    :class:`~dbbcal.workflow.outcomes.SetupOutcome` list of a calibration) of
    ``campaign``, from the measured profiles."""
    camp = campaign.resolved()
    by_name = {c.name: c for c in camp.circles}
    robot = camp.robot
    out = []
    for s in setups:
        diag = SetupDiagnostics(s.name)
        signals, groups = {}, {}
        shared = SharedExponentials()      # the runs' exponentials, for their pairs
        for o in s.runs:
            c = by_name.get(o.name)
            if c is None:
                continue
            L = c.length(camp.bar_length_mm)
            k = thinning_stride(o.angle_rad)
            signals[o.name] = run_signals(
                o.angle_rad[::k], o.radius_before_mm[::k], L,
                time_s=None if c.data.time_s is None else c.data.time_s[::k],
                joints_rad=None if c.joints_rad is None else c.joints_rad[::k],
                model=robot, plane=c.frame, name=o.name)
            groups.setdefault(_geometry(c, camp.bar_length_mm), []).append(o.name)
        for name, sig in signals.items():
            try:
                diag.runs[name] = rank_runs([sig], source=f"circle {name}",
                                            exponentials=shared)
            except (InputError, np.linalg.LinAlgError) as exc:  # an aid: it never stops a run
                diag.skipped[name] = str(exc)
        for names in groups.values():
            if len(names) < 2 or len({_direction(signals[n]) for n in names}) < 2:
                continue
            try:
                diag.pairs.append((names, rank_runs([signals[n] for n in names],
                                                    source=f"set-up {s.name}",
                                                    exponentials=shared)))
            except (InputError, np.linalg.LinAlgError) as exc:
                diag.skipped[" + ".join(names)] = str(exc)
        out.append(diag)
    return out


def thinning_stride(angle_rad) -> int:
    """Every how many readings a circle is diagnosed: 1, or the whole number of readings
    per degree of bar travel when there are more than :data:`THIN_ABOVE_PER_DEG`."""
    t = np.unwrap(np.asarray(angle_rad, float))
    travel_deg = float(np.degrees(np.ptp(t))) if t.size else 0.0
    if travel_deg <= 0.0:
        return 1
    per_deg = (t.size - 1) / travel_deg           # reading steps per degree
    return int(per_deg) if per_deg > THIN_ABOVE_PER_DEG else 1


def _direction(sig) -> str:
    return "ccw" if float(np.sum(np.diff(np.unwrap(sig.angle_rad)))) >= 0 else "cw"
