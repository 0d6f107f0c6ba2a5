"""The radial signatures of the effects a circle test is diagnosed for, one
:class:`~dbbcal.metrology.effect_ranking.EffectTerm` each, from one run or from the CCW
and CW runs of a set-up together (rows stacked in run order).

Bar angle t, radial deviation d = reading = radius - R (mm), R the bar length.

Of the circle (radial space, shared by the runs of a set-up):

* **centre offset** (nuisance, not ranked): ``cos t, sin t``, the set-up of the centre ball;
* **radius error**: a constant: the bar length, a scale common to both axes, a static
  deflection (gravity), the radius lost to a lag common to all joints;
* **scale mismatch** of the plane's u and v axes: ``cos 2t`` (``e_u - e_v = 2 A / R``);
* **squareness** of the plane's axes: ``sin 2t`` (the v axis leaning towards +u by
  ``alpha = 2 A / R``: a point (u, v) seen at (u + alpha v, v));
* **static shape**: harmonics 3..K of t, K as :mod:`~dbbcal.metrology.harmonic_order`
  determines: the robot's geometry, compliance and the low orders of its gears' cyclic
  errors, which one circle does not tell apart.

Of each joint j, from the joints of the samples (logged or nominal inverse kinematics) and
``s_j``, the change of the reading per radian of joint j (the radial component of the
joint's Jacobian column, :mod:`dbbcal.workflow.circle_diagnostics`); a joint offset
``delta q_j`` then reads ``s_j delta q_j``. The offsets' shapes are the identification's
parameter families' (each run's :class:`~dbbcal.metrology.joint_signatures.JointOffsetShapes`):

* **lost motion**: a play of width b_j (``s_j`` times the play offset);
* **reversal spikes**: a transient of amplitude p_j against the new direction of motion
  after each reversal of the joint, decaying over w (2 deg) of bar travel;
* **cyclic error**: ``s_j (a cos(h q_j) + b sin(h q_j))`` at the orders h per joint
  revolution that :func:`~dbbcal.metrology.cyclic_search.find_cyclic_lines` finds;
* **servo mismatch** (set-ups with both directions and sample times only): lags tau_j,
  ``-s_j qdot_j tau_j``; a lag common to all joints moves the tool along its path, which
  the bar does not see to first order, so the lags are fitted relative to their mean
  (contrasts that sum to zero over the joints that move). In one direction a lag's
  signature is a smooth function of t that the static shape reproduces (to within 0.1 %
  on the paper's circles), so one run cannot tell it from a static error.

Without ``s`` (no robot model) lost motion and spikes are a free step and a free spike
at each reversal of the joint, in mm; cyclic error and servo mismatch need the robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dbbcal.metrology.diagnostics import DEFAULT_REVERSAL_TOL_DEG, DEFAULT_SPIKE_WIDTH_DEG
from dbbcal.metrology.diagnostics import joint_reversals as _joint_reversals
from dbbcal.metrology.effect_ranking import EffectTerm
from dbbcal.metrology.joint_signatures import JointOffsetShapes
from dbbcal.metrology.reversal_spikes import ReversalSpikes

__all__ = ["ARCMIN_PER_RAD", "CircleTerms", "RunSignals", "circle_terms", "cyclic_terms"]

ARCMIN_PER_RAD = 180.0 * 60.0 / math.pi
ARCSEC_PER_RAD = 60.0 * ARCMIN_PER_RAD


@dataclass(frozen=True)
class RunSignals:
    """One run of a circle, samples in time order.

    Attributes
    ----------
    angle_rad, deviation_mm:
        (N,) bar angle (rad) and reading = radius - nominal radius (mm).
    nominal_radius_mm:
        R, mm.
    time_s:
        (N,) sample times, s, or None.
    joints_rad:
        (N, n) joint angles (rad), or None.
    sensitivity_mm_per_rad:
        (N, n) change of the reading per radian of each joint, or None (no robot).
    name:
        The run's name (messages).
    shapes:
        The joint-level effects' offsets of the run's samples (with the sensitivities:
        :func:`dbbcal.workflow.circle_diagnostics.run_signals` builds both), or None.
    """

    angle_rad: np.ndarray
    deviation_mm: np.ndarray
    nominal_radius_mm: float
    time_s: np.ndarray | None = None
    joints_rad: np.ndarray | None = None
    sensitivity_mm_per_rad: np.ndarray | None = None
    name: str = ""
    shapes: JointOffsetShapes | None = None

    def __post_init__(self) -> None:
        if self.sensitivity_mm_per_rad is not None and (self.joints_rad is None
                                                        or self.shapes is None):
            raise ValueError("RunSignals: sensitivities need the joints and their effects' "
                             "shapes (build the run with "
                             "dbbcal.workflow.circle_diagnostics.run_signals).")

    @property
    def n(self) -> int:
        return int(np.asarray(self.angle_rad).size)

    def travel_rad(self) -> np.ndarray:
        """(N,) bar angle travelled since the first sample, rad."""
        t = np.asarray(self.angle_rad, float)
        return np.r_[0.0, np.cumsum(np.abs(np.diff(np.unwrap(t))))]


def _stacked(runs, per_run) -> np.ndarray:
    """Rows of every run in turn: ``per_run(run)`` is (N_run, k)."""
    return np.vstack([np.asarray(per_run(r), float).reshape(r.n, -1) for r in runs])


def _moving(run: RunSignals, tol_rad: float) -> np.ndarray:
    return np.ptp(run.joints_rad, axis=0) > tol_rad


def _block(runs, k: int, values) -> np.ndarray:
    """(sum N, columns): run k's (N_k, c) ``values`` in its rows, zeros elsewhere."""
    values = np.asarray(values, float).reshape(runs[k].n, -1)
    out = np.zeros((sum(r.n for r in runs), values.shape[1]))
    start = sum(r.n for r in runs[:k])
    out[start:start + runs[k].n] = values
    return out


def _fmt(values, what: str, unit_index: int = 0) -> str:
    _, v, s, u = values[unit_index]
    return f"{what} {v:+.3g} {u} (s.e. {s:.2g})"


def _static_terms(runs, order: int) -> list[EffectTerm]:
    R = float(runs[0].nominal_radius_mm)

    def harm(k, fn):
        return _stacked(runs, lambda r: fn(k * np.asarray(r.angle_rad, float)))

    terms = []
    if order >= 1:  # (an arc too short for order 1 cannot tell an offset from a radius)
        terms.append(EffectTerm("centre", "centre-ball offset", np.column_stack(
            [harm(1, np.cos), harm(1, np.sin)]), (("u", "µm", 1e3), ("v", "µm", 1e3)),
            "first harmonic of the bar angle: the set-up of the centre ball", nuisance=True))
    terms.append(EffectTerm(
        "radius", "radius error", _stacked(runs, lambda r: np.ones(r.n)),
        (("radius error", "µm", 1e3),),
        "constant radial deviation: bar length, a scale common to both axes, a static "
        "deflection, or the radius a lag common to all joints takes off",
        summary=lambda v: _fmt(v, "mean radius")))
    if order >= 2:
        terms.append(EffectTerm(
            "scale", "scale mismatch", harm(2, np.cos), (("e_u - e_v", "ppm", 2e6 / R),),
            "cos 2t: the circle longer along the plane's u axis than along v (or shorter)",
            summary=lambda v: _fmt(v, "scale u - v")))
        terms.append(EffectTerm(
            "squareness", "squareness", harm(2, np.sin),
            (("v axis towards +u", "arcsec", 2.0 / R * ARCSEC_PER_RAD),),
            "sin 2t: an oval along the plane's diagonals; the v axis leans towards +u by "
            "the angle given", summary=lambda v: _fmt(v, "squareness")))
    if order >= 3:
        cols, params = [], []
        for k in range(3, order + 1):
            cols += [harm(k, np.cos), harm(k, np.sin)]
            params += [(f"cos {k}t", "µm", 1e3), (f"sin {k}t", "µm", 1e3)]
        terms.append(EffectTerm(
            "shape", f"static shape (orders 3-{order})", np.column_stack(cols),
            tuple(params), f"harmonics 3..{order} of the bar angle: robot geometry, "
            "compliance, low orders of the gears' cyclic error (one circle does not tell "
            "them apart)", summary=lambda v: f"orders 3-{order}"))
    return terms


def _reversals(runs, tol_deg: float) -> list[dict[int, list[int]]]:
    """Per run: joint (1-based) -> reversal samples (not the last one)."""
    out = []
    for r in runs:
        by_joint: dict[int, list[int]] = {}
        for j, i in _joint_reversals(np.degrees(r.joints_rad), tol_deg):
            if i < r.n - 1:
                by_joint.setdefault(j, []).append(i)
        out.append(by_joint)
    return out


def _spike_shape(travel: np.ndarray, index: int, width_rad: float) -> np.ndarray:
    """exp(-travel / w) after sample ``index`` (-1: from the first sample on); ``travel``
    (N,) the run's :meth:`RunSignals.travel_rad`."""
    out = np.zeros(travel.size)
    start = travel[index] if index >= 0 else 0.0
    out[index + 1:] = np.exp(-(travel[index + 1:] - start) / width_rad)
    return out


def _lost_motion_term(runs, j: int, width: float) -> EffectTerm:
    """Lost motion of joint j (0-based) linearised at ``width`` (rad)."""
    plays = [r.shapes.lost_motion(j + 1, width) for r in runs]  # (offset, d / d width)
    col = np.concatenate([r.sensitivity_mm_per_rad[:, j] * play[1]
                          for r, play in zip(runs, plays, strict=True)])
    offset = None
    if width > 0:
        # the Gauss-Newton linearisation about the width b0: offset(b0) - b0 * basis(b0)
        offset = np.concatenate([r.sensitivity_mm_per_rad[:, j] * play[0]
                                 for r, play in zip(runs, plays, strict=True)]) - width * col
    return EffectTerm(
        f"lost_motion:{j + 1}", "lost motion", col[:, None],
        (("width b", "arcmin", ARCMIN_PER_RAD),),
        "a play of width b in the joint (the output trails by b/2 in the direction of "
        "motion; after a reversal it waits until the input has come back by b), mapped to "
        "the bar through the joint's Jacobian", joint=j + 1,
        summary=lambda v: _fmt(v, "b"), offset=offset)


def _decays(travels, revs, width_rad: float) -> list[dict[int, np.ndarray]]:
    """Per run, :func:`_spike_shape` from the first sample (index -1) and from each
    reversal sample of any joint: index -> (N,) decay, every value the bits of
    :func:`_spike_shape`'s (one exponential per element, the samples up to the index
    given ``exp(-inf) = 0``)."""
    out = []
    for travel, by_joint in zip(travels, revs, strict=True):
        index = np.array(sorted({-1}.union(*by_joint.values())))
        start = np.where(index >= 0, travel[np.maximum(index, 0)], 0.0)
        after = np.arange(travel.size)[None, :] > index[:, None]
        rows = np.exp(-np.where(after, travel[None, :] - start[:, None], np.inf) / width_rad)
        out.append(dict(zip(index.tolist(), rows, strict=True)))
    return out


def _start_transient(runs, decays) -> EffectTerm:
    """Nuisance: a transient decaying from each run's first sample over the spikes' bar
    travel (a reversal in the lead-in arc just before the data arc leaves its spike or
    settling there: on the paper's circles joint 3 turns 95 ms before the data start);
    ``decays`` those of :func:`_decays`."""
    cols = [_block(runs, k, decay[-1]) for k, decay in enumerate(decays)]
    return EffectTerm("start", "start transient", np.hstack(cols),
                      tuple((f"run {k + 1}", "µm", 1e3) for k in range(len(runs))),
                      "a transient decaying from the first sample", nuisance=True)


def _turn_samples(runs, revs) -> EffectTerm | None:
    """Nuisance: the reading at each reversal sample itself, free. The joint turned
    somewhere within a sample interval of it, so a step or spike may or may not have begun
    there (one sample of a 80 um spike misplaced is 2.6 um RMS on 943 samples)."""
    cols = []
    for k, r in enumerate(runs):
        for i in sorted({i for v in revs[k].values() for i in v}):
            col = np.zeros(r.n)
            col[i] = 1.0
            cols.append(_block(runs, k, col))
    if not cols:
        return None
    return EffectTerm("turns", "reversal samples", np.hstack(cols),
                      tuple((f"sample {m}", "µm", 1e3) for m in range(len(cols))),
                      "the reading at each reversal sample, fitted freely", nuisance=True)


def _joint_terms_free(runs, travels, j: int, revs, width_rad) -> list[EffectTerm]:
    """Lost motion (steps) and spikes of joint j at its reversals, free per reversal."""
    steps, spikes, names = [], [], []
    for k, r in enumerate(runs):
        for i in revs[k].get(j + 1, []):
            steps.append(_block(runs, k, (np.arange(r.n) > i).astype(float)))
            spikes.append(_block(runs, k, _spike_shape(travels[k], i, width_rad)))
            names.append(f"{r.name + ' ' if len(runs) > 1 else ''}sample {i}")
    if not steps:
        return []
    return [EffectTerm(
        f"lost_motion:{j + 1}", "lost motion (steps)", np.hstack(steps),
        tuple((f"step at {nm}", "µm", 1e3) for nm in names),
        "a free step of the reading at each reversal of the joint (no robot model: the "
        "steps are not tied to one play width)", joint=j + 1,
        summary=lambda v: "steps " + ", ".join(f"{x[1]:+.1f}" for x in v) + " µm"),
        EffectTerm(
        f"spikes:{j + 1}", "reversal spikes", np.hstack(spikes),
        tuple((f"spike at {nm}", "µm", 1e3) for nm in names),
        f"a free transient at each reversal of the joint, decaying over "
        f"{math.degrees(width_rad):g} deg of bar travel", joint=j + 1,
        summary=lambda v: "spikes " + ", ".join(f"{x[1]:+.1f}" for x in v) + " µm")]


def _servo_term(runs, moving: np.ndarray) -> EffectTerm | None:
    joints = np.flatnonzero(moving)
    if joints.size < 2:
        return None
    cols = np.vstack([r.sensitivity_mm_per_rad[:, joints] * r.shapes.servo_lag()[:, joints]
                      for r in runs])
    # contrasts orthogonal to the common lag (which the bar does not see)
    m = joints.size
    # the centring matrix's m - 1 unit singular vectors: orthonormal, each summing to 0
    basis = np.linalg.svd(np.eye(m) - 1.0 / m)[0][:, : m - 1]
    names = [f"j{j + 1}" for j in joints]
    return EffectTerm(
        "servo", "servo mismatch", cols @ basis,
        tuple((f"lag of joint {j + 1} - mean", "ms", 1e3) for j in joints),
        "following lags tau_j of the joints (offset -tau_j * qdot_j, mapped through the "
        "Jacobian), fitted to the CCW and CW runs together: only the lags' differences "
        "show on the bar", param_map=basis,
        summary=lambda v: ", ".join(f"{nm} {x[1]:+.2f}" for nm, x in zip(names, v,
                                                                         strict=True))
        + " ms")


class CircleTerms:
    """The terms of ``runs`` (one run, or the runs of one set-up) with harmonics to
    ``order`` (module docstring), built once: :meth:`terms` gives them for given
    lost-motion widths and cyclic lines, recomputing only what those change (plays, their
    terms and lines are cached). ``absent``: [(effect, why it is not fitted)]."""

    def __init__(self, runs: list[RunSignals], order: int, *,
                 spike_width_deg: float = DEFAULT_SPIKE_WIDTH_DEG,
                 reversal_tol_deg: float = DEFAULT_REVERSAL_TOL_DEG) -> None:
        self.runs = runs
        self.fixed = _static_terms(runs, order)
        self.absent: list[tuple[str, str]] = []
        self.lost_motion_joints: list[int] = []
        self._play_terms: dict = {}
        self._play_parts: dict = {}
        self._play_sens: np.ndarray | None = None
        self._lines: dict = {}
        self.mapped = False
        if any(r.joints_rad is None for r in runs):
            self.absent.append(("lost motion, reversal spikes, cyclic error, servo mismatch",
                                "no joint angles (log q1..qN, or give the robot and the "
                                "circle's tool orientation)"))
            return
        width = math.radians(spike_width_deg)
        revs = _reversals(runs, reversal_tol_deg)
        self._revs = revs
        self._travels = [r.travel_rad() for r in runs]
        self.spike_width_deg = float(spike_width_deg)
        turn = _turn_samples(runs, revs)
        if turn is not None:
            self.fixed.append(turn)
        decays = _decays(self._travels, revs, width)
        self.fixed.append(_start_transient(runs, decays))
        tol = math.radians(reversal_tol_deg)
        moving = np.any([_moving(r, tol) for r in runs], axis=0)
        self.mapped = all(r.sensitivity_mm_per_rad is not None for r in runs)
        if not self.mapped:
            for j in np.flatnonzero(moving):
                self.fixed += _joint_terms_free(runs, self._travels, j, revs, width)
            self.absent.append(("cyclic error, servo mismatch", "no robot model to map "
                                "joint offsets to the bar (give the robot)"))
            return
        self.directions = [r.shapes.directions for r in runs]
        s_max = np.max([np.abs(r.sensitivity_mm_per_rad).max(axis=0) for r in runs], axis=0)
        moving &= s_max > 1e-6 * max(float(s_max.max()), 1e-300)
        self.lost_motion_joints = [int(j) for j in np.flatnonzero(moving)]
        self._spikes = ReversalSpikes(runs, self._travels, revs, self.directions,
                                      self.lost_motion_joints)
        self.fixed += self._spikes.terms(width)[1]
        if len({_direction(r) for r in runs}) < 2:
            self.absent.append(("servo mismatch", "needs the CCW and CW runs of the set-up: "
                                "in one direction a joint's lag reads as a static error"))
        elif any(r.time_s is None for r in runs):
            self.absent.append(("servo mismatch", "no sample times (time_s) to give the "
                                "joint rates"))
        else:
            term = _servo_term(runs, moving)
            if term is not None:
                self.fixed.append(term)

    def set_spike_width(self, width_deg: float) -> None:
        """Evaluate the reversal spikes (through the sensitivities) with another decay."""
        if not self.mapped:
            return
        width = math.radians(width_deg)
        self.spike_width_deg = float(width_deg)
        start, spikes = self._spikes.terms(width)     # (_start_transient, _spike_term's)
        self.fixed = [t for t in self.fixed if not t.key.startswith(("spikes:", "start"))
                      ] + [start, *spikes]

    def play_term(self, j: int, width: float) -> EffectTerm:
        """The lost motion of joint j (0-based, one of :attr:`lost_motion_joints`)
        linearised at ``width`` rad (kept per joint and width)."""
        w = float(width)
        term = self._play_terms.get((j, w))
        if term is None:
            if len(self._play_terms) > 4096:
                self._play_terms.clear()
            term = self._play_terms[j, w] = _lost_motion_term(self.runs, j, w)
        return term

    def play_parts(self, widths) -> tuple[np.ndarray, np.ndarray]:
        """Every lost-motion joint's play at ``widths`` (n,) rad at once: ((N, k) offsets,
        (N, k) columns), k the :attr:`lost_motion_joints` in turn; column i holds the bits
        of :meth:`play_term`'s ``offset`` (when its width is > 0; else no offset) and
        ``columns[:, 0]`` for joint ``lost_motion_joints[i]`` (kept per widths)."""
        w = np.asarray(widths, dtype=float)[self.lost_motion_joints]
        key = w.tobytes()
        hit = self._play_parts.get(key)
        if hit is None:
            if len(self._play_parts) >= 256:
                self._play_parts.clear()
            if self._play_sens is None:      # the runs' sensitivities, stacked once
                self._play_sens = np.concatenate([
                    r.sensitivity_mm_per_rad[:, self.lost_motion_joints] for r in self.runs])
            joints = np.asarray(self.lost_motion_joints) + 1
            parts = [r.shapes.lost_motion_columns(joints, w) for r in self.runs]
            play, slope = parts[0] if len(parts) == 1 else (
                np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))
            s = self._play_sens              # elementwise: the runs' products, stacked
            col = s * slope
            hit = self._play_parts[key] = (s * play - w * col, col)
        return hit

    def terms(self, widths=None, lines: dict | None = None) -> list[EffectTerm]:
        """Every term: the fixed ones, lost motion linearised at ``widths`` (n,) rad (None:
        instantaneous switches) and the cyclic ``lines`` ({joint: [orders]})."""
        out = list(self.fixed)
        for j in self.lost_motion_joints:
            out.append(self.play_term(j, 0.0 if widths is None else widths[j]))
        return out + self.line_terms(lines)

    def line_terms(self, lines: dict | None) -> list[EffectTerm]:
        """The cyclic terms of ``lines`` ({joint: [orders]}), joints in turn: those
        :meth:`terms` ends with (kept per joint and orders)."""
        out = []
        for j, orders in sorted((lines or {}).items()):
            key = (j, tuple(sorted(orders)))
            if key not in self._lines:
                self._lines[key] = cyclic_terms(self.runs, {j: list(orders)})[0]
            out.append(self._lines[key])
        return out


def circle_terms(runs: list[RunSignals], order: int, *,
                 lost_motion_width_rad: np.ndarray | None = None,
                 spike_width_deg: float = DEFAULT_SPIKE_WIDTH_DEG,
                 reversal_tol_deg: float = DEFAULT_REVERSAL_TOL_DEG
                 ) -> tuple[list[EffectTerm], list[tuple[str, str]]]:
    """The terms of ``runs`` with harmonics to ``order`` and lost motion linearised at
    ``lost_motion_width_rad`` (n,) rad (None: instantaneous); returns (terms, [(effect,
    why it is not fitted)]). See :class:`CircleTerms`."""
    built = CircleTerms(runs, order, spike_width_deg=spike_width_deg,
                        reversal_tol_deg=reversal_tol_deg)
    return built.terms(lost_motion_width_rad), built.absent


def _direction(run: RunSignals) -> str:
    return "ccw" if float(np.sum(np.diff(np.unwrap(run.angle_rad)))) >= 0 else "cw"


def cyclic_terms(runs: list[RunSignals], found: dict[int, list[float]]) -> list[EffectTerm]:
    """One term per joint (1-based keys of ``found``) with its cyclic orders h per joint
    revolution: columns ``s_j cos(h q_j), s_j sin(h q_j)`` (the runs' shapes)."""
    terms = []
    for j, orders in sorted(found.items()):
        h = np.asarray(sorted(orders), float)
        cols = np.vstack([r.sensitivity_mm_per_rad[:, j - 1, None] * r.shapes.transmission(j, h)
                          for r in runs])
        params = []
        for hv in h:
            params += [(f"cos {hv:g}q", "arcsec", ARCSEC_PER_RAD),
                       (f"sin {hv:g}q", "arcsec", ARCSEC_PER_RAD)]
        terms.append(EffectTerm(
            f"cyclic:{j}", "cyclic error", cols, tuple(params),
            "periodic in the joint angle (transmission error of the gear), at the orders "
            "per joint revolution where the residual's periodogram against the joint angle "
            "has a line; mapped through the joint's Jacobian", joint=j,
            summary=lambda v, h=h: ", ".join(
                f"order {hv:g}/rev {math.hypot(v[2 * m][1], v[2 * m + 1][1]):.3g} arcsec"
                for m, hv in enumerate(h))))
    return terms
