"""The folds of the cross-validation: leave set-ups out, or blocked within set-ups.

Two plans (:class:`FoldPlan`), chosen by :func:`choose_folds` (with the rank check of
:mod:`dbbcal.identification.cross_validation`):

* **leave one set-up out** (:func:`leave_setups_out`): every fold holds out one set-up,
  all its circles (the CCW and CW runs of one placement of the centre ball run nearly
  the same poses; set-ups whose circles run over the same poses are held out together);
  its centre is fitted on its own readings with the fold's kinematics frozen. Pose data
  (:class:`~dbbcal.identification.pose_block.PoseBlock`) are not held out station by
  station but K-fold by pose (:func:`pose_units`): every point of a pose in one fold, the
  poses of every pose set dealt in turn to ``K = min(MIN_FOLDS, poses)`` folds (pose i
  to fold i mod K, so every fold samples the whole campaign), each station's placement
  fitted on the fold's training poses. Used when this gives at least :data:`MIN_FOLDS`
  folds and leaving any one out keeps the rank of every candidate.
* **blocked within set-ups** (:func:`blocked_folds`), otherwise: a campaign designed to
  the identifiability limit has few set-ups, and leaving one out removes what only that
  set-up determines, so those folds cannot judge the candidates that matter. Each
  circle is cut into arcs (by bar angle) at least :data:`ARC_TAUS` correlation times
  long; the readings within :data:`BUFFER_TAUS` correlation time of a held-out arc, on
  either side, are dropped from that fold's training data (they are correlated with
  it); the circles of a set-up that run over the same poses (the CCW and CW runs) are
  cut at the same bar angles and their arcs held out together; every set-up's centre
  is fitted on its training readings only. Static data (poses, interferometer targets)
  are held out pose by pose, all readings of one pose together (every tool point of a
  pose of a pose set, :func:`pose_units`). The held-out units
  (set-up, circle group, arc) are dealt round-robin to :data:`MIN_FOLDS` folds.

The correlation time of a set-up is the autocorrelation time ``tau`` (readings) of its
post-fit residual (:func:`dbbcal.identification.noise.setup_noise`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from dbbcal.identification.blocks import DbbBlock
from dbbcal.identification.combinations import _setup_rows
from dbbcal.identification.pose_block import PoseBlock

__all__ = ["ARC_TAUS", "BUFFER_TAUS", "MIN_FOLDS", "Fold", "FoldPlan", "blocked_folds",
           "leave_setups_out", "pose_units", "setup_of_row"]

MIN_FOLDS = 8
"""Fewest folds the one-standard-error rule is computed over: with fewer, the standard
deviation of the per-fold differences is itself too uncertain to set a margin (its
relative standard error is about ``1 / sqrt(2 (F - 1))``: 27 % at 8 folds, 50 % at 3)."""

ARC_TAUS = 3.0
"""A held-out arc is at least this many correlation times long, so that most of it is
not correlated with the training data beside it."""

BUFFER_TAUS = 1.0
"""Readings within this many correlation times of a held-out arc are dropped from the
fold's training data."""

PATH_KINDS = ("dbb", "xy", "xyz")
"""Blocks measured along a path (a circle): cut into arcs. Other kinds (poses,
interferometer targets) are static: held out pose by pose."""


@dataclass
class Fold:
    """One fold: ``name``, the held-out rows ``test`` (index array), the training mask
    ``train`` (m,) bool (test and buffer rows False) and ``units`` (what it holds out)."""

    name: str
    test: np.ndarray
    train: np.ndarray = field(repr=False)
    units: list[str] = field(default_factory=list)


@dataclass
class FoldPlan:
    """The folds and why (module docstring)."""

    kind: str
    reason: str
    folds: list[Fold]
    tau_readings: dict[str, float] = field(default_factory=dict)
    n_units: int = 0
    notes: list[str] = field(default_factory=list)

    def to_json_dict(self) -> dict:
        d = {"kind": self.kind, "reason": self.reason, "count": len(self.folds),
             "folds": [{"name": f.name, "held_out_readings": int(f.test.size),
                        "training_readings": int(f.train.sum()), "holds_out": f.units}
                       for f in self.folds]}
        if self.kind == "blocked":
            d["rule"] = (f"arcs at least {ARC_TAUS:g} correlation times long; "
                         f"{BUFFER_TAUS:g} correlation time dropped from training on each "
                         "side of a held-out arc; circles of a set-up over the same poses "
                         "(CCW and CW) held out together; every set-up's centre fitted on "
                         "its training readings only; static poses held out one pose at a "
                         f"time; {self.n_units} units dealt round-robin to the folds")
            d["correlation_time_readings"] = self.tau_readings
        if self.notes:
            d["notes"] = self.notes
        return d


def setup_of_row(obs) -> np.ndarray:
    """(m,) index into :func:`_setup_rows` order of the set-up each row belongs to."""
    out = np.empty(obs.n_rows, dtype=int)
    for i, (_, rows) in enumerate(_setup_rows(obs)):
        out[rows] = i
    return out


def _members(obs, poses: bool = True) -> list[tuple[str, list[int]]]:
    """(name, block indices) of every set-up with nuisance, then every other block;
    without the pose blocks and their stations when ``poses`` is False."""
    out = [(name, list(members)) for name, _, members in obs._setups]
    seen = {i for _, m in out for i in m}
    out += [(b.name, [i]) for i, b in enumerate(obs.blocks) if i not in seen]
    if poses:
        return out
    return [(n, m) for n, m in out if not isinstance(obs.blocks[m[0]], PoseBlock)]


def pose_units(obs) -> list[tuple[str, np.ndarray]]:
    """``(label, residual rows)`` of every pose of the pose data: the x, y and z rows of
    all its points (over the stations that measured it), keyed by pose set and pose id,
    in the order the poses first appear; [] without pose data."""
    rows: dict[tuple[str, str], list[np.ndarray]] = {}
    for b, rs in zip(obs.blocks, obs._row_slices, strict=True):
        if not isinstance(b, PoseBlock):
            continue
        n = b.n_samples
        for j, pid in enumerate(b.pose_ids):       # component-major: x, y, z rows
            rows.setdefault((b.pose_set or b.name, pid), []).append(
                rs.start + j + n * np.arange(3))
    return [(f"{s} pose {p}", np.sort(np.concatenate(r))) for (s, p), r in rows.items()]


def _pose_folds(obs, n_folds: int = MIN_FOLDS) -> list[Fold]:
    """The K folds by pose of the pose data (module docstring)."""
    units = pose_units(obs)
    k = min(int(n_folds), len(units))
    folds = []
    for f in range(k):
        mine = units[f::k]
        test = np.unique(np.concatenate([r for _, r in mine]))
        train = np.ones(obs.n_rows, bool)
        train[test] = False
        folds.append(Fold(f"poses fold {f + 1} of {k}", test, train, [u for u, _ in mine]))
    return folds


def _could_share_poses(a, b) -> bool:
    """A quick test before :func:`_same_poses`: two circles over the same poses have the
    same kind, the same centre ball position (bar circles: centre, plane and bar length
    within 1 mm) or the same mean position."""
    if a.kind != b.kind or a.kind not in PATH_KINDS:
        return False
    if isinstance(a, DbbBlock):
        return (a.plane_normal == b.plane_normal and abs(a.bar_length_mm - b.bar_length_mm)
                < 1.0 and float(np.linalg.norm(a.centre_mm - b.centre_mm)) < 1.0)
    return float(np.linalg.norm(a.measured.mean(axis=0) - b.measured.mean(axis=0))) < 1.0


def leave_setups_out(obs) -> FoldPlan:
    """One fold per set-up (module docstring); set-ups whose circles run over the same
    poses (a CCW and a CW run given separate set-ups) are held out together, as one fold;
    the pose data K-fold by pose after them.
    """
    groups = _members(obs, poses=False)
    parent = list(range(len(groups)))

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i

    for i, (_, mi) in enumerate(groups):
        for j in range(i + 1, len(groups)):
            if root(i) == root(j):
                continue
            if any(_could_share_poses(obs.blocks[a], obs.blocks[b])
                   and _same_poses(obs.blocks[a].q, obs.blocks[b].q)
                   for a in mi for b in groups[j][1]):
                parent[root(j)] = root(i)
    rows_of = dict(_setup_rows(obs))
    folds, joined = [], {}
    for i, (name, _) in enumerate(groups):
        joined.setdefault(root(i), []).append(name)
    for names in joined.values():
        test = np.unique(np.concatenate([np.arange(obs.n_rows)[rows_of[n]] for n in names]))
        train = np.ones(obs.n_rows, bool)
        train[test] = False
        folds.append(Fold("+".join(names), test, train, names))
    by_pose = _pose_folds(obs)
    parts = [f"{len(groups)} set-ups ({len(folds)} folds: those over the same poses held "
             "out together)"] if groups or not by_pose else []
    if by_pose:
        parts.append(f"{len(pose_units(obs))} poses ({len(by_pose)} folds by pose)")
    kind = "leave-one-set-up-out" if groups else "K-fold by pose"
    if groups and by_pose:
        kind += ", K-fold by pose"
    return FoldPlan(kind, " and ".join(parts), folds + by_pose)


def _block_rows(obs, i: int, samples: np.ndarray) -> np.ndarray:
    """Residual rows of samples (indices within block i): component-major layout."""
    b, rs = obs.blocks[i], obs._row_slices[i]
    n = b.n_samples
    return np.concatenate([rs.start + c * n + samples for c in range(b.n_comp)])


def _nominal_positions(obs, i: int) -> np.ndarray:
    """(N, 3) nominal tool positions of block i's samples."""
    return obs.robot.fk_positions(obs.blocks[i].q)


def _same_poses(qa: np.ndarray, qb: np.ndarray) -> bool:
    """Two circles run over the same poses: the median joint-space distance from a
    sample of one to the nearest of the other is at most the median step between
    consecutive samples of the first (they interleave)."""
    if qa.shape[0] < 2 or qb.shape[0] < 2:
        return False
    step = float(np.median(np.linalg.norm(np.diff(qa, axis=0), axis=1)))
    d = np.linalg.norm(qa[:, None, :] - qb[None, :, :], axis=2).min(axis=1)
    return float(np.median(d)) <= max(step, 1e-9)


def _pose_groups(obs, members: list[int]) -> list[list[int]]:
    """The path blocks of one set-up grouped by the poses they run over."""
    groups: list[list[int]] = []
    for i in members:
        for g in groups:
            if _same_poses(obs.blocks[g[0]].q, obs.blocks[i].q):
                g.append(i)
                break
        else:
            groups.append([i])
    return groups


def _frame(obs, i: int) -> tuple[np.ndarray, np.ndarray]:
    """(centre (3,), in-plane axes (2, 3)) of path block i: the centre ball and the plane's
    base axes for a bar circle, else the centroid and the best-fit plane."""
    p = _nominal_positions(obs, i)
    b = obs.blocks[i]
    if isinstance(b, DbbBlock):
        axes = [k for k in range(3) if k != b.plane_normal]
        return b.centre_mm, np.eye(3)[axes]
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    return c, vt[:2]


def _angles(obs, i: int, centre, axes) -> np.ndarray:
    """(N,) bar angle of block i's samples, deg, unwrapped along the path."""
    d = _nominal_positions(obs, i) - centre
    return np.degrees(np.unwrap(np.arctan2(d @ axes[1], d @ axes[0])))


def _arc_units(obs, group: list[int], tau: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """``[(test rows, buffer rows)]`` of the arcs of one group of circles over the same
    poses (module docstring): the group's bar-angle range cut into equal arcs of at least
    ``ARC_TAUS * tau`` readings of its shortest circle; the buffer of an arc is the
    readings outside it within ``BUFFER_TAUS * tau`` readings' worth of angle."""
    centre, axes = _frame(obs, group[0])
    a0 = _angles(obs, group[0], centre, axes)
    n = min(obs.blocks[i].n_samples for i in group)
    lo, hi = float(a0.min()), float(a0.max())
    spacing = (hi - lo) / max(n - 1, 1)
    full = hi - lo + 1.5 * spacing >= 360.0
    span = 360.0 if full else hi - lo
    n_arc = max(1, math.floor(n / (ARC_TAUS * tau)))
    width = span / n_arc if span > 0 else 1.0
    buffer = BUFFER_TAUS * tau * spacing
    per_circle = []
    for i in group:
        ang = _angles(obs, i, centre, axes)
        ang = ang - 360.0 * np.round((np.median(ang) - np.median(a0)) / 360.0)
        rel = np.mod(ang - lo, 360.0) if full else np.clip(ang - lo, 0.0, span)
        per_circle.append((i, rel, np.clip(np.floor(rel / width), 0, n_arc - 1).astype(int)))
    units = []
    for k in range(n_arc):
        a, b = k * width, (k + 1) * width
        test, buf = [], []
        for i, rel, idx in per_circle:
            inside = idx == k
            da, db = np.abs(rel - a), np.abs(rel - b)
            if full:                                     # periodic: around the circle too
                da, db = np.minimum(da, 360.0 - da), np.minimum(db, 360.0 - db)
            dist = np.minimum(da, db)
            near = ~inside & (dist < buffer) if n_arc > 1 else np.zeros(rel.size, bool)
            test.append(_block_rows(obs, i, np.flatnonzero(inside)))
            buf.append(_block_rows(obs, i, np.flatnonzero(near)))
        units.append((np.concatenate(test), np.concatenate(buf)))
    return units


def _static_units(obs, i: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """One unit per pose of a static block (samples with identical joints together)."""
    q = obs.blocks[i].q
    _, inverse = np.unique(np.round(q, 12), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    return [(_block_rows(obs, i, np.flatnonzero(inverse == u)), np.zeros(0, int))
            for u in np.unique(inverse)]


def blocked_folds(obs, tau_by_setup: dict[str, float], n_folds: int = MIN_FOLDS,
                  reason: str = "") -> FoldPlan:
    """Folds blocked within set-ups (module docstring). ``tau_by_setup``: the
    correlation time (readings) of each set-up (of each block without nuisance)."""
    setups = [(name, members) for name, _, members in obs._setups]
    seen = {i for _, m in setups for i in m}
    setups += [(b.name, [i]) for i, b in enumerate(obs.blocks) if i not in seen]
    units: list[tuple[str, np.ndarray, np.ndarray]] = []
    for name, members in setups:
        tau = max(1.0, float(tau_by_setup.get(name, 1.0)))
        path = [i for i in members if obs.blocks[i].kind in PATH_KINDS]
        for g in _pose_groups(obs, path):
            arcs = _arc_units(obs, g, tau)
            label = "+".join(obs.blocks[i].name for i in g)
            for k, (test, buf) in enumerate(arcs):
                units.append((f"{label} arc {k + 1}/{len(arcs)}", test, buf))
        for i in members:
            b = obs.blocks[i]
            if b.kind not in PATH_KINDS and not isinstance(b, PoseBlock):   # pose data: below
                for k, (test, buf) in enumerate(_static_units(obs, i)):
                    units.append((f"{b.name} pose {k + 1}", test, buf))
    units += [(label, rows, np.zeros(0, int)) for label, rows in pose_units(obs)]
    n_f = min(int(n_folds), len(units))
    notes = []
    if n_f < n_folds:
        notes.append(f"only {len(units)} held-out units (arcs and poses): {n_f} folds "
                     f"instead of {n_folds}")
    folds = []
    for f in range(n_f):
        mine = units[f::n_f]
        test = np.unique(np.concatenate([t for _, t, _ in mine]))
        train = np.ones(obs.n_rows, bool)
        for _, t, b in mine:
            train[t] = False
            train[b] = False
        folds.append(Fold(f"fold {f + 1}", test, train, [u for u, _, _ in mine]))
    return FoldPlan("blocked", reason, folds, {k: float(v) for k, v in tau_by_setup.items()},
                    len(units), notes)
