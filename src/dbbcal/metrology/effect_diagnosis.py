"""The ranked diagnosis of a circle (one run) or a set-up (its CCW and CW runs): the terms
of :mod:`~dbbcal.metrology.circle_signatures` fitted by
:func:`~dbbcal.metrology.effect_ranking.rank_effects`, with two steps that are not linear:

* **lost-motion transitions**: a play's transition after a reversal lasts until the input
  has come back by the play's width b, so the signature depends on b a little. The fit
  starts from an instantaneous switch and evaluates the signatures again with the widths
  it found, twice (the widths then change by far less than their standard errors);
* **cyclic orders**: the orders per joint revolution of a cyclic (transmission) error are
  not known beforehand; :func:`~dbbcal.metrology.cyclic_search.find_cyclic_lines` finds
  them in the residual of the fit without them (after the widths have converged, which
  are then refined once more with the lines in).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from dbbcal.metrology.circle_signatures import CircleTerms, RunSignals
from dbbcal.metrology.cyclic_search import SharedExponentials, find_cyclic_lines
from dbbcal.metrology.diagnostics import DEFAULT_REVERSAL_TOL_DEG, DEFAULT_SPIKE_WIDTH_DEG
from dbbcal.metrology.effect_ranking import EffectRanking, rank_effects, ranked
from dbbcal.metrology.harmonic_order import determined_order

__all__ = ["diagnose_effects"]


MAX_WIDTH_ITERATIONS = 12
COMMON_WIDTHS_ARCMIN = np.geomspace(0.05, 5.0, 9)
"""The common widths tried as a second start of the width iteration, arcmin."""


def _is_play(t) -> bool:
    return t.key.startswith("lost_motion:") and t.params[0][1] == "arcmin"


class _WidthFit:
    """The lost-motion widths of one diagnosis (Gauss-Newton with step halving): from a
    start, refit with the signatures linearised there and move towards the widths found
    while that lowers the residual of the exact play model (:meth:`ss`), until no width
    changes by more than 0.1 % (or 1e-9 rad). The residual is not convex in the widths (a
    transition's length moves with its width) and joints that reverse together have
    nearly the same signature, so it runs from two starts, the widths given and the best
    width common to every joint of :data:`COMMON_WIDTHS_ARCMIN`, and keeps the lower
    residual. The other terms (those of ``built`` with the cyclic ``lines``) do not
    depend on the widths: they are factored once."""

    def __init__(self, d: np.ndarray, built: CircleTerms, lines: dict, n_joints: int) -> None:
        self.d, self.built, self.n = d, built, n_joints
        others = [t for t in built.terms(np.zeros(n_joints), lines) if not _is_play(t)]
        self.fixed_offset = sum((t.offset for t in others if t.offset is not None),
                                np.zeros(d.size))
        self.q = np.linalg.qr(np.column_stack([t.columns for t in others]))[0]
        self.free = d - self.fixed_offset           # the data less the fixed offsets
        self.joints = list(built.lost_motion_joints)
        self._ss: dict[bytes, float] = {}

    def _project(self, r: np.ndarray) -> np.ndarray:
        return r - self.q @ (self.q.T @ r)

    def ss(self, widths) -> float:
        """Residual sum of squares with the plays at exactly ``widths`` (every other term
        fitted); kept per widths (the descents from the two starts meet the same ones)."""
        key = np.asarray(widths, float).tobytes()
        hit = self._ss.get(key)
        if hit is None:
            hit = self._ss[key] = self._ss_at(widths)
        return hit

    def _ss_at(self, widths) -> float:
        offsets, cols = self.built.play_parts(widths)
        w = np.asarray(widths, dtype=float)[self.joints][:, None]
        # each joint's play, offset + width * column (a play of width 0 has no offset),
        # element by element (a row per joint), then taken off the data joint by joint
        plays = np.where(w > 0, offsets.T, 0.0) + w * cols.T
        r = self.free
        for play in plays:
            r = r - play
        r = self._project(r)
        return float(r @ r)

    def step_target(self, widths) -> np.ndarray:
        """The widths of the linear fit with the signatures linearised at ``widths``."""
        offsets, cols = self.built.play_parts(widths)
        fixed = np.zeros(self.d.size)
        for k, j in enumerate(self.joints):
            if widths[j] > 0:
                fixed = fixed + offsets[:, k]
        r = self._project(self.free - fixed)
        a = self._project(np.ascontiguousarray(cols))
        x, *_ = np.linalg.lstsq(a, r, rcond=None)
        out = np.zeros(self.n)
        for j, v in zip(self.joints, x, strict=True):
            out[j] = max(float(v), 0.0)
        return out

    def run(self, widths) -> np.ndarray:
        starts = [np.array(widths, dtype=float)]
        best = None
        for b in COMMON_WIDTHS_ARCMIN / (180 * 60 / math.pi):
            w = np.zeros(self.n)
            w[self.joints] = b
            ss = self.ss(w)
            if best is None or ss < best[0]:
                best = (ss, w)
        starts.append(best[1])
        return min((self._descend(w) for w in starts), key=lambda r: r[1])[0]

    def _descend(self, w):
        ss = self.ss(w)
        for _ in range(MAX_WIDTH_ITERATIONS):
            step = self.step_target(w) - w
            for _ in range(8):
                trial = np.maximum(w + step, 0.0)
                ss_trial = self.ss(trial)
                if ss_trial <= ss:
                    break
                step = 0.5 * step
            else:
                break
            done = np.all(np.abs(trial - w) <= 1e-3 * trial + 1e-9)
            w, ss = trial, ss_trial
            if done:
                break
        return w, ss


SPIKE_WIDTH_RANGE_DEG = (0.25, 16.0)
"""The decays of a reversal spike searched, deg of bar travel."""


class _SpikeFitLayout:
    """The design matrix and right-hand side of the spike-width search's fits, kept
    between its trial decays: only the spikes' and the start transient's columns change
    with the decay, so they are written into the matrix of the first trial in place (the
    same values, at the same places as a fresh stack), and the terms' fixed offsets (the
    plays') are summed once. Another layout of terms, or an offset on a changing term,
    stacks afresh."""

    CHANGING = ("spikes:", "start")

    def __init__(self) -> None:
        self.keys: list | None = None

    def update(self, terms, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(a, d - offsets) of ``terms`` on the data ``d``."""
        keys = [(t.key, t.columns.shape) for t in terms]
        changing = [t.key.startswith(self.CHANGING) for t in terms]
        if (keys != self.keys
                or any(t.offset is not None for t, c in zip(terms, changing, strict=True) if c)):
            fixed = sum((t.offset for t in terms if t.offset is not None), np.zeros(d.size))
            self.a = np.column_stack([t.columns for t in terms])
            self.rhs = d - fixed
            self.keys = keys
            ends = np.cumsum([t.columns.shape[1] for t in terms])
            self.slots = [slice(e - t.columns.shape[1], e)
                          for t, e, c in zip(terms, ends, changing, strict=True) if c]
            return self.a, self.rhs
        for t, slot in zip((t for t, c in zip(terms, changing, strict=True) if c),
                           self.slots, strict=True):
            self.a[:, slot] = t.columns.reshape(d.size, -1)
        return self.a, self.rhs


def _choose_spike_width(d, built, widths) -> float:
    """The spike decay in :data:`SPIKE_WIDTH_RANGE_DEG` with the least residual (the plays
    at ``widths``, linearised there), by golden-section search on its logarithm (to 2 %);
    sets it on ``built`` and returns it."""

    kept = _SpikeFitLayout()

    def ss(log_w: float) -> float:
        built.set_spike_width(math.exp(log_w))
        a, rhs = kept.update(built.terms(widths), d)
        x, *_ = np.linalg.lstsq(a, rhs, rcond=None)
        r = rhs - a @ x
        return float(r @ r)

    lo, hi = (math.log(w) for w in SPIKE_WIDTH_RANGE_DEG)
    g = (math.sqrt(5) - 1) / 2
    c, e = hi - g * (hi - lo), lo + g * (hi - lo)
    fc, fe = ss(c), ss(e)
    while hi - lo > 0.02:
        if fc <= fe:
            hi, e, fe = e, c, fc
            c = hi - g * (hi - lo)
            fc = ss(c)
        else:
            lo, c, fc = c, e, fe
            e = lo + g * (hi - lo)
            fe = ss(e)
    best = round(math.exp(c if fc <= fe else e), 3)
    built.set_spike_width(best)
    return best


def _physical(items):
    """A play has a positive width: a lost motion fitted below 0 is not one found."""
    out = []
    for it in items:
        if (it.key.startswith("lost_motion:") and it.values[0][3] == "arcmin"
                and it.values[0][1] <= 0 and it.status == "found"):
            it = replace(it, status="not a play (the width fitted is not positive)")
        out.append(it)
    return ranked(out)


def diagnose_effects(runs: list[RunSignals], *, orders: int | None = None,
                     spike_width_deg: float = DEFAULT_SPIKE_WIDTH_DEG,
                     reversal_tol_deg: float = DEFAULT_REVERSAL_TOL_DEG,
                     source: str = "circle",
                     exponentials: SharedExponentials | None = None) -> EffectRanking:
    """The ranked list of ``runs`` (one run, or the runs of one set-up) in um (module
    docstring); ``orders``: the harmonic order (None: what the arc determines);
    ``exponentials``: the cyclic search's, kept across the diagnoses of one set-up."""
    d = np.concatenate([np.asarray(r.deviation_mm, float) for r in runs])
    t = np.concatenate([np.asarray(r.angle_rad, float) for r in runs])
    order = determined_order(t, orders, source=source)
    notes = [f"harmonics to order {order.order} (condition number "
             f"{order.condition_number:.3g}; {order.reason})"]
    built = CircleTerms(runs, order.order, spike_width_deg=spike_width_deg,
                        reversal_tol_deg=reversal_tol_deg)
    columns = sum(t.columns.shape[1] for t in built.terms())
    if columns >= d.size:
        notes.append(f"{d.size} samples are too few for the {columns} terms of the joints' "
                     "effects beside the circle's: only the circle's are fitted")
        built = CircleTerms([replace(r, joints_rad=None, sensitivity_mm_per_rad=None,
                                     shapes=None)
                             for r in runs], order.order)
        built.absent = [("lost motion, reversal spikes, cyclic error, servo mismatch",
                         f"too few samples ({d.size})")]
    n_joints = None if runs[0].joints_rad is None else runs[0].joints_rad.shape[1]
    widths = None if n_joints is None else np.zeros(n_joints)
    found: dict[int, list[float]] = {}

    if built.lost_motion_joints:
        widths = _WidthFit(d, built, found, n_joints).run(widths)
        if any(t.key.startswith("spikes:") for t in built.fixed):
            if _choose_spike_width(d, built, widths) != spike_width_deg:
                widths = _WidthFit(d, built, found, n_joints).run(widths)
            notes.append(f"reversal spikes decay over {built.spike_width_deg:.3g} deg of bar "
                         "travel (the least residual from "
                         f"{SPIKE_WIDTH_RANGE_DEG[0]:g} to {SPIKE_WIDTH_RANGE_DEG[1]:g} deg)")
    if built.mapped:
        found.update(find_cyclic_lines(runs, d, lambda lines: built.terms(widths, lines),
                                       built.line_terms, exponentials))
        if found and built.lost_motion_joints:
            widths = _WidthFit(d, built, found, n_joints).run(widths)
        elif not found:
            notes.append("no cyclic error found: no line in the residual's periodogram "
                         "against any joint angle")
    ranking = rank_effects(d, built.terms(widths, found), notes=notes)
    return EffectRanking(_physical(ranking.items), ranking.not_determined + built.absent,
                         ranking.residual_rms_um, ranking.deviation_rms_um, ranking.samples,
                         ranking.method, ranking.notes)
