"""Diagnostics of a circular test: the radial deviation decomposed into harmonics, steps
and reversal spikes, fitted jointly by linear least squares.

The radial deviation of sample i (time order) is ``d_i = r_i - R`` about the nominal
centre (mm). The model is

    d_i = c0 + sum_{k=1..K} A_k cos(k t_i - phi_k)
              + sum_j s_j * [i after reversal j]
              + sum_j p_j * exp(-(travel since reversal j) / w)    (after reversal j)

* ``A_k cos(k t - phi_k)``, k = 1..K: the harmonics, up to the order the arc and the
  sample count determine (:func:`~dbbcal.metrology.harmonic_order.determined_order`:
  at most 10, condition number of the harmonic design matrix at most 30), or a
  requested K. Order 1 is the offset of
  the least-squares circle centre from the nominal centre (to first order in e/R:
  ``A_1`` = |e|, ``phi_1`` = its direction in the circle plane); order 2 is ellipticity
  (a scale mismatch between the two axes of the plane); higher orders are cyclic errors
  (transmission error, lobing). The phase convention: ``d_k(t) = A_k cos(k t - phi_k)``
  with ``phi_k`` in [0, 360) deg, so the first maximum of that harmonic lies at
  ``t = phi_k / k``.
* steps ``s_j``: the deviation jumps by ``s_j`` at the sample where a joint's velocity
  changes sign (a robot reverses joints, not axes: backlash, friction) and stays for the
  rest of the run, in time order;
* spikes ``p_j``: a transient of amplitude ``p_j`` at the same reversal, decaying with the
  angle travelled since it as ``exp(-dt / w)`` (``w`` = ``spike_width_deg``, default
  2 deg): the reversal spike of ballbar plots, with its width fixed so that the model
  stays linear.

Everything is solved at once by minimum-norm linear least squares (SVD, the rank
tolerance of ``numpy.linalg.lstsq``): the harmonics are not
orthogonal to the steps, so fitting them one after the other would leak a step into the
harmonics. A profile made exactly of these terms is recovered to rounding error. A step or
spike whose column is (numerically) dependent on the others is reported as not
determined rather than given an arbitrary value. When the samples are too few for a step
and a spike at every reversal beside the harmonics, the steps and spikes are left out (a
note says so) rather than the fit refused.

What each error source contributes, ranked, is :mod:`dbbcal.metrology.effect_ranking`'s
(this decomposition is its radial-space part).

Reversals come from the joint angles of the samples, logged by the controller or from the
nominal inverse kinematics (:func:`joint_reversals`).
"""

from __future__ import annotations

import math
import threading
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from dbbcal.errors import InputError
from dbbcal.metrology.harmonic_order import HarmonicOrder, determined_order
from dbbcal.reprs import compact_repr

__all__ = [
    "DEFAULT_REVERSAL_TOL_DEG",
    "DEFAULT_SPIKE_WIDTH_DEG",
    "CircleDiagnostics",
    "Harmonic",
    "Reversal",
    "diagnose",
    "joint_reversals",
]

DEFAULT_SPIKE_WIDTH_DEG = 2.0
"""Decay angle of a reversal spike (deg); ballbar reversal spikes last a few degrees."""
DEFAULT_REVERSAL_TOL_DEG = 1e-3
"""A joint counts as reversed only once it has come back this far (deg) from its extreme:
logged joints carry encoder noise of ~1e-4 deg, which must not read as reversals."""


@dataclass(frozen=True)
class Harmonic:
    """One harmonic ``amplitude_mm * cos(order * t - phase)`` of the radial deviation
    (amplitude and phase None when the samples do not determine it, e.g. a short arc)."""

    order: int
    amplitude_mm: float | None
    phase_deg: float | None

    def to_dict(self) -> dict:
        return {"order": self.order, "amplitude_mm": self.amplitude_mm,
                "phase_deg": self.phase_deg}


@dataclass(frozen=True)
class Reversal:
    """Where joint ``joint`` (1-based; 0 if given by index) changes direction: sample
    ``index`` (time order), at bar angle ``angle_deg`` in [0, 360); with the fitted step
    and spike (mm, None if the column is not determined by the data)."""

    joint: int
    index: int
    angle_deg: float
    step_mm: float | None = None
    spike_mm: float | None = None

    def to_dict(self) -> dict:
        return {"joint": self.joint, "index": self.index, "angle_deg": self.angle_deg,
                "step_mm": self.step_mm, "spike_mm": self.spike_mm}


@dataclass(frozen=True)
class CircleDiagnostics:
    """Joint least-squares decomposition of one run's radial deviation (mm).

    Attributes
    ----------
    mean_mm:
        The constant term c0 (mean radius error: a bar-length or scale offset).
    harmonics:
        Orders 1..K, amplitude and phase (see the module docstring).
    reversals:
        Joint reversals with their fitted steps and spikes.
    residual_rms_mm:
        RMS of what the model leaves (noise, sharper features, orders above K).
    spike_width_deg:
        The fixed spike decay angle.
    reversals_source:
        ``"joints"``, ``"given"``, or why there are none (e.g. no logged joints).
    order:
        The :class:`~dbbcal.metrology.harmonic_order.HarmonicOrder` fitted (K, its
        condition number, what limited it).
    """

    __repr__ = compact_repr

    mean_mm: float
    harmonics: list[Harmonic]
    reversals: list[Reversal]
    residual_rms_mm: float
    spike_width_deg: float
    reversals_source: str = "joints"
    notes: list[str] = field(default_factory=list)
    order: HarmonicOrder | None = None

    def harmonic(self, order: int) -> Harmonic:
        """The harmonic of ``order`` (1-based); KeyError above the fitted order."""
        for h in self.harmonics:
            if h.order == order:
                return h
        raise KeyError(order)

    def to_dict(self) -> dict:
        """JSON form: ``harmonics`` [{order, amplitude_mm, phase_deg}] (orders 1..K),
        ``harmonic_order`` (K, its condition number and what limited it), ``reversals``,
        ``mean_mm``, ``residual_rms_mm``, ``spike_width_deg``, ``reversals_source``."""
        return {"mean_mm": self.mean_mm,
                "harmonics": [h.to_dict() for h in self.harmonics],
                "harmonic_order": None if self.order is None else self.order.to_dict(),
                "reversals": [r.to_dict() for r in self.reversals],
                "residual_rms_mm": self.residual_rms_mm,
                "spike_width_deg": self.spike_width_deg,
                "reversals_source": self.reversals_source,
                "notes": list(self.notes)}


def joint_reversals(joints_deg, tol_deg: float = DEFAULT_REVERSAL_TOL_DEG
                    ) -> list[tuple[int, int]]:
    """Samples where a joint's velocity changes sign: ``[(joint (1-based), index)]``.

    ``joints_deg`` is (N, n) in time order. A joint reverses at its running extreme once
    it has moved back by more than ``tol_deg`` from it (hysteresis against encoder noise);
    the reversal sample is the extreme itself. Sorted by index, then joint.
    """
    q = np.asarray(joints_deg, dtype=float)
    if q.ndim != 2 or q.shape[0] < 3:
        raise InputError(f"joint_reversals: joints must be (N >= 3, n); got {q.shape}.")
    if not (math.isfinite(tol_deg) and tol_deg > 0):
        raise InputError(f"joint_reversals: tol_deg {tol_deg!r} must be positive.")
    out = []
    for j in range(q.shape[1]):
        x = q[:, j].tolist()  # Python floats: a scalar loop indexes them cheaper than numpy's
        direction, ext, imin, imax = 0, 0, 0, 0
        for i in range(1, len(x)):
            if direction == 0:
                imin = i if x[i] < x[imin] else imin
                imax = i if x[i] > x[imax] else imax
                if x[i] - x[imin] > tol_deg:
                    direction, ext = 1, imax
                elif x[imax] - x[i] > tol_deg:
                    direction, ext = -1, imin
            elif direction > 0:
                if x[i] >= x[ext]:
                    ext = i
                elif x[ext] - x[i] > tol_deg:
                    out.append((j + 1, ext))
                    direction, ext = -1, i
            elif x[i] <= x[ext]:
                ext = i
            elif x[i] - x[ext] > tol_deg:
                out.append((j + 1, ext))
                direction, ext = 1, i
    return sorted(out, key=lambda p: (p[1], p[0]))


def _columns(t: np.ndarray, orders: int, rev_idx: list[int], width_rad: float):
    n = t.size
    cols = [np.ones(n)]
    for k in range(1, orders + 1):
        cols += [np.cos(k * t), np.sin(k * t)]
    travel = np.r_[0.0, np.cumsum(np.abs(np.diff(np.unwrap(t))))]
    for i in rev_idx:
        after = np.arange(n) > i
        cols.append(after.astype(float))
        spike = np.zeros(n)
        spike[after] = np.exp(-(travel[after] - travel[i]) / width_rad)
        cols.append(spike)
    return np.column_stack(cols)


def _reversal_samples(t, joints_deg, reversal_indices, tol_deg):
    """(joint by reversal sample, source) of a run (see :func:`diagnose`)."""
    if reversal_indices is not None:
        revs = [(0, int(i)) for i in reversal_indices]
        bad = [i for _, i in revs if not 0 <= i < t.size]
        if bad:
            raise InputError(f"diagnose: reversal indices {bad} outside 0..{t.size - 1}.")
        source = "given"
    elif joints_deg is not None:
        q = np.asarray(joints_deg, dtype=float)
        if q.ndim != 2 or q.shape[0] != t.size:
            raise InputError(f"diagnose: joints_deg must be ({t.size}, n); got {q.shape}.")
        revs = joint_reversals(q, tol_deg)
        source = "joints"
    else:
        revs = []
        source = "none: no joint angles (log q1..qN or give the robot)"
    # one step and one spike per reversal sample: two joints reversing at one sample act
    # on the profile as one
    by_index: dict[int, int] = {}
    for j, i in revs:
        by_index.setdefault(i, j)
    return by_index, source


def diagnose(angle_rad, radius_mm, nominal_radius_mm: float, *, joints_deg=None,
             reversal_indices: list[int] | None = None, orders: int | None = None,
             spike_width_deg: float = DEFAULT_SPIKE_WIDTH_DEG,
             reversal_tol_deg: float = DEFAULT_REVERSAL_TOL_DEG,
             source: str = "diagnose") -> CircleDiagnostics:
    """Decompose one run's radial deviation (module docstring).

    Parameters
    ----------
    angle_rad, radius_mm:
        (N,) profile about the nominal centre **in time order** (rad, mm).
    nominal_radius_mm:
        Nominal radius R (bar length), mm.
    joints_deg:
        Optional (N, n) joints of the samples (logged or IK), deg: reversals from
        :func:`joint_reversals`.
    reversal_indices:
        Alternatively, the sample indices of the reversals (joint reported as 0).
    orders:
        Highest harmonic order K; None (default): the order the arc and the sample count
        determine (:func:`~dbbcal.metrology.harmonic_order.determined_order`). A K they
        do not determine raises :class:`~dbbcal.errors.InputError` naming the one they do.
    source:
        Names the profile in messages (a file name).
    """
    t = np.asarray(angle_rad, dtype=float).reshape(-1)
    r = np.asarray(radius_mm, dtype=float).reshape(-1)
    if t.shape != r.shape or t.size < 3 or not (np.isfinite(t).all() and np.isfinite(r).all()):
        raise InputError(f"{source}: angle_rad and radius_mm must be finite (N >= 3,) arrays "
                         f"of one length; got {t.shape} and {r.shape}.")
    if not (math.isfinite(spike_width_deg) and spike_width_deg > 0):
        raise InputError(f"{source}: spike_width_deg {spike_width_deg!r} must be positive.")
    design = _design_of(t, joints_deg, reversal_indices, orders, spike_width_deg,
                        reversal_tol_deg, source)
    order, idx, by_index = design.order, design.idx, design.by_index
    notes = list(design.notes)
    x, undetermined = design.solve(r - float(nominal_radius_mm))
    resid = r - float(nominal_radius_mm) - design.A @ x
    harmonics = []
    for k in range(1, order.order + 1):
        a, b = x[2 * k - 1], x[2 * k]
        if undetermined[2 * k - 1] or undetermined[2 * k]:
            harmonics.append(Harmonic(k, None, None))
            continue
        harmonics.append(Harmonic(k, float(math.hypot(a, b)),
                                  float(math.degrees(math.atan2(b, a)) % 360.0)))
    reversals = []
    base = 1 + 2 * order.order
    angle_deg = np.degrees(t) % 360.0
    for m, i in enumerate(idx):
        cs, cp = base + 2 * m, base + 2 * m + 1
        reversals.append(Reversal(int(by_index[i]), int(i), float(angle_deg[i]),
                                  None if undetermined[cs] else float(x[cs]),
                                  None if undetermined[cp] else float(x[cp])))
    return CircleDiagnostics(float(x[0]), harmonics, reversals,
                             float(np.sqrt(np.mean(resid**2))), float(spike_width_deg),
                             design.reversals_source, notes, order)


@dataclass(frozen=True)
class _Design:
    """What :func:`diagnose` fits a profile with, given its angles and joints: the
    reversal samples (``by_index`` {sample: joint}, ``idx`` those fitted, their source),
    the harmonic order, the columns ``A`` (N, m), their norms and the SVD of the
    unit-norm columns, and the notes on them."""

    by_index: dict
    reversals_source: str
    idx: list
    order: HarmonicOrder
    A: np.ndarray
    norms: np.ndarray
    u: np.ndarray
    sv: np.ndarray
    vt: np.ndarray
    keep: np.ndarray
    undetermined: np.ndarray
    notes: tuple

    def solve(self, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Minimum-norm least squares of ``A x = d`` (d (N,) mm) on this design's SVD of
        the unit-norm columns: x (m,) and the flags of the columns not determined."""
        keep, u, sv, vt = self.keep, self.u, self.sv, self.vt
        x = vt[keep].T @ ((u[:, keep].T @ d) / sv[keep])
        return x / self.norms, self.undetermined


_DESIGNS: OrderedDict = OrderedDict()
_DESIGNS_KEPT = 4
"""How many designs :func:`_design_of` keeps: a circle's before and after profiles (and
its diagnostics) share their angles and joints and come one after the other."""
_DESIGNS_LOCK = threading.Lock()


def _design_of(t, joints_deg, reversal_indices, orders, spike_width_deg: float,
               reversal_tol_deg: float, source: str) -> _Design:
    """The :class:`_Design` of angles ``t`` (N,) with ``joints_deg`` and the options of
    :func:`diagnose`: made once for the same angles, joints and options (by value: the
    bytes of the arrays), the last :data:`_DESIGNS_KEPT` kept."""
    q = None if joints_deg is None else np.asarray(joints_deg, dtype=float)
    key = (t.tobytes(), None if q is None else (q.shape, q.tobytes()),
           None if reversal_indices is None else tuple(int(i) for i in reversal_indices),
           orders, float(spike_width_deg), float(reversal_tol_deg), source)
    try:
        hash(key)
    except TypeError:                # an option of another type: its own error, uncached
        return _make_design(t, q, reversal_indices, orders, spike_width_deg,
                            reversal_tol_deg, source)
    with _DESIGNS_LOCK:
        design = _DESIGNS.get(key)
        if design is not None:
            _DESIGNS.move_to_end(key)
            return design
    design = _make_design(t, q, reversal_indices, orders, spike_width_deg,
                          reversal_tol_deg, source)
    with _DESIGNS_LOCK:
        _DESIGNS[key] = design
        while len(_DESIGNS) > _DESIGNS_KEPT:
            _DESIGNS.popitem(last=False)
    return design


def _make_design(t, joints_deg, reversal_indices, orders, spike_width_deg: float,
                 reversal_tol_deg: float, source: str) -> _Design:
    notes: list[str] = []
    by_index, rev_source = _reversal_samples(t, joints_deg, reversal_indices,
                                             reversal_tol_deg)
    # a reversal at the last sample changes nothing that was measured
    idx = [i for i in sorted(by_index) if i < t.size - 1]
    if len(idx) < len(by_index):
        notes.append("a reversal at the last sample has no samples after it; left out")
    order = determined_order(t, orders, source=source)
    if t.size <= 1 + 2 * order.order + 2 * len(idx):
        if idx:
            notes.append(f"{t.size} samples cannot determine a step and a spike at each of "
                         f"the {len(idx)} reversals beside harmonics 1..{order.order}: "
                         "steps and spikes left out")
        idx = []
    A = _columns(t, order.order, idx, math.radians(spike_width_deg))
    norms, u, sv, vt, keep, undetermined = _unit_svd(A)
    if undetermined.any():
        notes.append("some terms are not determined by these samples (dependent columns); "
                     "they are reported as null")
    return _Design(by_index, rev_source, idx, order, A, norms, u, sv, vt, keep,
                   undetermined, tuple(notes))


def _unit_svd(A: np.ndarray):
    """The column norms of ``A`` (0 taken as 1), the SVD of its unit-norm columns, the
    singular values kept (lstsq's rank tolerance ``sv_max * max(M, N) * eps``) and a flag
    per column whose value no data determine (a component in the numerical null space,
    e.g. a step at the first sample is the constant term)."""
    norms = np.linalg.norm(A, axis=0)
    norms[norms == 0] = 1.0
    As = A / norms
    u, sv, vt = np.linalg.svd(As, full_matrices=False)
    keep = sv > sv[0] * max(As.shape) * np.finfo(float).eps
    undetermined = np.zeros(A.shape[1], bool)
    if not keep.all():
        undetermined = np.abs(vt[~keep]).max(axis=0) > 1e-6
    return norms, u, sv, vt, keep, undetermined
