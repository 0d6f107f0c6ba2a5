"""Identifiability: which kinematic parameters (and combinations) a campaign determines.

The analysis works on the model Jacobian of an :class:`ObservationModel` at a given
parameter point (by default the nominal model), in five steps:

1. **Column scaling.** Angle columns (mm per rad) are divided by a characteristic
   length ``L_c`` (default: the largest distance of the tool point from the base over the
   campaign, mm), so that every column is in mm of reading per mm of parameter (an angle
   error e is compared with the length error ``L_c e`` it produces at the arm's reach).
2. **Nuisance first.** The set-up parameters (centre balls, interferometer zeros, bar
   offset) must be free whatever the robot does, so they are analysed first: the
   centre-ball component normal to a set-up's circle plane is held at nominal (the bar
   sees it only at second order, or through a path that leaves the plane by the servo
   lag, ~0.1 mm, which would otherwise admit it and let it run by hundreds of mm), zero
   nuisance columns and dependent ones are reported as unidentifiable nuisance; the
   kinematic columns are then projected onto the orthogonal complement of the
   identifiable nuisance columns (what a centre shift can explain is not evidence about
   the robot).
3. **Zero columns ("unrecognised").** A projected column whose norm is below the rank
   tolerance times ``sqrt(m)`` (the norm of a column that moves every reading by 1 mm per
   mm-equivalent of parameter; ``||w||`` with weights w).
4. **Dependent columns ("related").** The numerical rank r is the number of singular
   values of the scaled, projected matrix above the tolerance; QR with column pivoting
   (``scipy.linalg.qr(pivoting=True)``) orders the columns, the first r are the
   identifiable parameters, the others are "related": each is a linear combination of
   the identifiable ones (its coefficients are reported), so the null space is spanned by
   one vector per unidentifiable parameter, written in parameter names and physical
   units (mm, rad): moving the parameters by that vector leaves every reading unchanged
   to first order. Which members of a related group are called identifiable is a choice
   (the best-conditioned subset); the span is not.
5. **Figures.** Condition number (largest over smallest singular value of the scaled
   Jacobian of the identifiable parameters) and the observability indices of Sun &
   Hollerbach (2008), computed from those r singular values s_1 >= ... >= s_r, with m
   the number of readings:

   * O1 = (s_1 s_2 ... s_r)^(1/r) / sqrt(m)  (Borm and Menq);
   * O2 = s_r / s_1  (inverse condition number; Driels and Pathre);
   * O3 = s_r  (minimum singular value; Nahvi and Hollerbach);
   * O4 = s_r^2 / s_1  (noise amplification index; Nahvi and Hollerbach);
   * O5 = (1/s_1 + ... + 1/s_r)^-1  (Sun and Hollerbach), given as well.

Rank tolerance: a singular value (or a column norm) is zero when it is below
``rtol * s_max`` with, by default, ``rtol = max(max(m, P) * eps, pose_precision_mm / L_c)``.
The first term is machine precision times size (eps = 2.2e-16): the backward error of a
floating-point SVD of an m x P matrix is of that size, so smaller singular values cannot be
told from rounding (numpy's ``matrix_rank`` rule). The second is the precision of the
poses themselves: the joints come from an inverse kinematics solved to 1e-9 mm or from a
controller log, so a parameter whose effect is below ``pose_precision_mm`` (default
1e-6 mm) per mm-equivalent of error at the reach ``L_c`` is indistinguishable from the
imprecision of the poses (this is what classifies a centre ball's normal component, whose
column is ``(p - c)_normal / ||p - c||``, i.e. the IK residual, as zero).
Optionally a noise rule is added: with reading noise ``noise_mm`` (one standard
deviation) a combination whose standard error ``noise_mm / s_i`` (mm at ``L_c``) exceeds
``max_std_mm`` is also counted as unidentifiable, since the data cannot pin it down to the
accuracy asked for.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from dbbcal.reprs import compact_repr

__all__ = [
    "IdentifiabilityResult",
    "analyse_jacobian",
    "characteristic_length",
    "identifiability",
]

EPS = np.finfo(float).eps


@dataclass
class IdentifiabilityResult:
    """Outcome of the identifiability analysis (names as in ``RobotModel.param_names``).

    Attributes
    ----------
    param_names:
        The kinematic parameters considered.
    identifiable, unidentifiable:
        A partition of ``param_names`` (identifiable in pivot order).
    unrecognised, related:
        ``unidentifiable`` split into zero columns and dependent columns.
    rank:
        Number of identifiable combinations (= len(identifiable)).
    condition_number:
        s_1 / s_r of the scaled Jacobian of the identifiable parameters.
    singular_values:
        All singular values of the scaled, projected kinematic Jacobian (mm per mm).
    relations:
        ``{related name: {identifiable name: coefficient}}``: the related parameter's
        column equals that combination of identifiable columns (physical units), so its
        error is absorbed into the identifiable ones with those coefficients.
    null_space:
        One dict per unidentifiable parameter, ``{name: component}`` (mm, rad), a basis of
        the first-order null space written in parameter names.
    nuisance, nuisance_identifiable, nuisance_unidentifiable:
        All nuisance names and their split.
    observability:
        ``{"O1": .., "O2": .., "O3": .., "O4": .., "O5": ..}``.
    tolerance:
        How the rank was decided: ``rtol``, ``reason``, ``noise_mm``, ``max_std_mm``,
        ``characteristic_length_mm``.
    n_readings:
        Number of readings m.
    considered:
        Text saying which parameters were considered (joint / base / tool).
    """

    __repr__ = compact_repr

    param_names: list[str]
    identifiable: list[str]
    unidentifiable: list[str]
    unrecognised: list[str]
    related: list[str]
    rank: int
    condition_number: float
    singular_values: np.ndarray
    relations: dict[str, dict[str, float]]
    null_space: list[dict[str, float]]
    nuisance: list[str]
    nuisance_identifiable: list[str]
    nuisance_unidentifiable: list[str]
    observability: dict[str, float]
    tolerance: dict[str, object]
    n_readings: int
    considered: str = "joint parameters"
    kinds: dict[str, int] = field(default_factory=dict)

    def to_json_dict(self) -> dict:
        """The keys of docs/formats.md (``rank``, ``identifiable``, ``unidentifiable``,
        ``condition_number``, ``nuisance``) plus the details."""
        return {
            "rank": int(self.rank),
            "identifiable": list(self.identifiable),
            "unidentifiable": list(self.unidentifiable),
            "condition_number": _finite(self.condition_number),
            "nuisance": list(self.nuisance),
            "considered": self.considered,
            "unrecognised": list(self.unrecognised),
            "related": list(self.related),
            "relations": {k: dict(v) for k, v in self.relations.items()},
            "null_space": [dict(v) for v in self.null_space],
            "nuisance_identifiable": list(self.nuisance_identifiable),
            "nuisance_unidentifiable": list(self.nuisance_unidentifiable),
            "singular_values": [float(s) for s in self.singular_values],
            "observability": {k: _finite(v) for k, v in self.observability.items()},
            "tolerance": dict(self.tolerance),
            "n_readings": int(self.n_readings),
            "readings_by_kind": dict(self.kinds),
        }

    def summary(self) -> str:
        """A few lines of text for a terminal."""
        lines = [
            f"considered: {len(self.param_names)} {self.considered}; {self.n_readings} readings "
            + ", ".join(f"{v} {k}" for k, v in self.kinds.items()),
            f"structural rank {self.rank} (the combinations this campaign can determine; "
            f"a basis of parameters: {', '.join(self.identifiable) or '-'})",
            f"unrecognised (no effect): {', '.join(self.unrecognised) or '-'}",
            f"related (dependent): {', '.join(self.related) or '-'}",
            f"condition number {self.condition_number:.4g}; "
            + ", ".join(f"{k} {v:.4g}" for k, v in self.observability.items()),
        ]
        for name, rel in self.relations.items():
            terms = " ".join(f"{c:+.6g}*{n}" for n, c in rel.items()) or "0"
            lines.append(f"  {name} acts as {terms}")
        nu = self.nuisance_unidentifiable
        lines.append(f"nuisance: {len(self.nuisance)} ({len(self.nuisance_identifiable)} "
                     f"identifiable); held at nominal: {', '.join(nu) if nu else '-'}")
        lines.append(f"rank tolerance: {self.tolerance['reason']}")
        return "\n".join(lines)


def _finite(v: float):
    v = float(v)
    return v if np.isfinite(v) else None


def characteristic_length(q_positions_mm: np.ndarray) -> float:
    """Largest distance of the tool point from the base over the poses (3, N) or (N, 3), mm."""
    p = np.asarray(q_positions_mm, dtype=float)
    if p.shape[0] == 3 and p.ndim == 2 and p.shape[1] != 3:
        p = p.T
    return float(np.max(np.linalg.norm(p.reshape(-1, 3), axis=1)))


def _independent(a: np.ndarray, tol_rel: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rank-revealing split of the columns of ``a`` (already scaled).

    Returns (independent column indices in pivot order, dependent indices, singular values).
    """
    if a.shape[1] == 0:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0)
    s = np.linalg.svd(a, compute_uv=False)
    r = int(np.sum(s > tol_rel * s[0])) if s.size and s[0] > 0 else 0
    _, _, piv = sla.qr(a, mode="economic", pivoting=True)
    ind, dep = piv[:r], piv[r:]
    # the first r pivots normally have rank r; if rounding made QR choose a deficient
    # subset, repair greedily (add columns in pivot order while the rank grows)
    if r and np.linalg.svd(a[:, ind], compute_uv=False)[-1] <= tol_rel * s[0]:
        chosen: list[int] = []
        for j in piv:
            trial = [*chosen, int(j)]
            sv = np.linalg.svd(a[:, trial], compute_uv=False)
            if sv[-1] > tol_rel * s[0]:
                chosen = trial
            if len(chosen) == r:
                break
        ind = np.array(chosen, dtype=int)
        dep = np.array([j for j in piv if j not in set(chosen)], dtype=int)
    return ind, dep, s


def analyse_jacobian(jk: np.ndarray, jn: np.ndarray, param_names, nuisance_names, is_length,
                     length_scale_mm: float, *, rtol: float | None = None,
                     pose_precision_mm: float = 1e-6, noise_mm: float | None = None,
                     max_std_mm: float | None = None,
                     considered: str = "joint parameters",
                     kinds: dict[str, int] | None = None,
                     column_ref: float | None = None,
                     nuisance_groups=None,
                     nuisance_held=None,
                     unit_mm=None) -> IdentifiabilityResult:
    """Identifiability from model Jacobians (see the module docstring).

    Parameters
    ----------
    jk:
        (m, P) d(readings)/d(kinematic params) (mm per mm or per rad).
    jn:
        (m, K) d(readings)/d(nuisance) (mm per mm).
    param_names, nuisance_names:
        Column names.
    is_length:
        (P,) True for length parameters (mm), False for angles (rad).
    length_scale_mm:
        Characteristic length L_c dividing the angle columns, mm.
    rtol:
        Relative singular-value tolerance (default
        ``max(max(m, P + K) * eps, pose_precision_mm / length_scale_mm)``).
    pose_precision_mm:
        Precision of the model positions at the given joints, mm (default 1e-6).
    noise_mm, max_std_mm:
        Optional noise rule (both needed): reading standard deviation and the largest
        acceptable standard error of an identified combination (mm at ``L_c``).
    column_ref:
        Norm of a column whose every reading moves 1 mm (per mm-equivalent of parameter):
        the reference of the zero-column test (default ``sqrt(m)``, i.e. unit weights;
        with weights w it is ``||w||``).
    nuisance_groups:
        Optional ``(groups, shared)`` as ``ObservationModel.nuisance_groups`` returns:
        per set-up its rows and nuisance columns, and the shared nuisance columns; the
        nuisance stage then works set-up by set-up (same result, much less work).
    nuisance_held:
        Optional (K,) bool: nuisance held at nominal whatever its column (the centre-ball
        component normal to the circle plane, ``ObservationModel.plane_normal_nuisance``);
        reported as unidentifiable nuisance.
    unit_mm:
        Optional (P,) mm-equivalent of one unit of each parameter, overriding the scale
        that ``is_length`` gives (1 mm for lengths, L_c for angles): the model's extension
        parameters (:meth:`ObservationModel.unit_mm`).
    """
    jk = np.asarray(jk, dtype=float)
    jn = np.asarray(jn, dtype=float).reshape(jk.shape[0], -1)
    m, n_p = jk.shape
    is_length = np.asarray(is_length, dtype=bool)
    rtol, reason = _rank_tolerance(m, n_p + jn.shape[1], length_scale_mm, pose_precision_mm,
                                   rtol)
    scale = (np.where(is_length, 1.0, 1.0 / length_scale_mm) if unit_mm is None
             else 1.0 / np.asarray(unit_mm, dtype=float))
    ref = float(np.sqrt(m)) if column_ref is None else float(column_ref)
    kp, n_ind = _project_out_nuisance(jk * scale, jn, rtol, ref, nuisance_groups, nuisance_held)
    # zero columns, then rank and pivoting on the projected kinematic part
    nonzero = np.flatnonzero(np.linalg.norm(kp, axis=0) > rtol * ref)
    ind_local, dep_local, s_all = _independent(kp[:, nonzero], rtol)
    ind, dep = nonzero[ind_local], nonzero[dep_local]
    if noise_mm is not None and max_std_mm is not None and ind.size:
        ind, dep = _apply_noise_rule(kp, ind, dep, noise_mm, max_std_mm)
        reason += (f"; and a combination whose standard error noise/s_i = {noise_mm:g} mm / s_i "
                   f"exceeds {max_std_mm:g} mm (at L_c = {length_scale_mm:.6g} mm) is "
                   "unidentifiable")
    tolerance = {"rtol": float(rtol), "reason": reason,
                 "noise_mm": None if noise_mm is None else float(noise_mm),
                 "max_std_mm": None if max_std_mm is None else float(max_std_mm),
                 "characteristic_length_mm": float(length_scale_mm)}
    return _named_result(kp, ind, dep, nonzero, s_all, scale, n_ind, list(param_names),
                         nuisance_names, tolerance=tolerance, considered=considered,
                         kinds=kinds)


def _named_result(kp: np.ndarray, ind: np.ndarray, dep: np.ndarray, nonzero: np.ndarray,
                  s_all: np.ndarray, scale: np.ndarray, n_ind: np.ndarray, names: list[str],
                  nuisance_names, *, tolerance: dict, considered: str,
                  kinds: dict[str, int] | None) -> IdentifiabilityResult:
    """The column split (indices into the scaled ``kp`` (m, P); ``n_ind``: chosen nuisance
    columns; ``scale`` (P,)) as a named result, with the figures, relations, null space."""
    m, n_p = kp.shape
    zero = [j for j in range(n_p) if j not in set(nonzero.tolist())]
    cond, obs = _observability(kp, ind, m)
    relations, null_space = _relations_and_null_space(kp, ind, dep, zero, scale, names)
    return IdentifiabilityResult(
        param_names=names,
        identifiable=[names[i] for i in ind],
        unidentifiable=[names[j] for j in range(n_p) if j not in set(ind.tolist())],
        unrecognised=[names[j] for j in zero],
        related=[names[j] for j in dep],
        rank=int(ind.size),
        condition_number=cond,
        singular_values=s_all,
        relations=relations,
        null_space=null_space,
        nuisance=list(nuisance_names),
        nuisance_identifiable=[nuisance_names[i] for i in sorted(n_ind)],
        nuisance_unidentifiable=[n for i, n in enumerate(nuisance_names)
                                 if i not in set(n_ind.tolist())],
        observability=obs,
        tolerance=tolerance,
        n_readings=int(m),
        considered=considered,
        kinds=dict(kinds or {}),
    )


def _rank_tolerance(m: int, n_columns: int, length_scale_mm: float,
                    pose_precision_mm: float, rtol: float | None) -> tuple[float, str]:
    """(rtol, the sentence explaining it): a given ``rtol``, else ``max(max(m, P + K) * eps,
    pose_precision_mm / L_c)`` with ``n_columns`` = P + K and L_c in mm (module docstring)."""
    if rtol is not None:
        return rtol, f"singular values below rtol = {rtol:.3g} times the largest are zero (given)"
    machine = max(m, n_columns) * EPS
    pose = pose_precision_mm / length_scale_mm
    rtol = max(machine, pose)
    reason = (f"singular values and column norms below rtol = {rtol:.3g} times the largest "
              f"are zero: rtol = max(machine precision x size = {max(m, n_columns)} x "
              f"{EPS:.3g} = {machine:.3g}, pose precision {pose_precision_mm:g} mm / "
              f"L_c {length_scale_mm:.6g} mm = {pose:.3g})")
    return rtol, reason


def _project_out_nuisance(ks: np.ndarray, jn: np.ndarray, rtol: float, ref: float,
                          nuisance_groups, nuisance_held) -> tuple[np.ndarray, np.ndarray]:
    """Step 2: nuisance first, set-up by set-up (their columns live on disjoint rows), then
    the shared nuisance on what is left; held columns are never chosen.

    ``ks`` (m, P) scaled kinematic Jacobian (mm per mm-equivalent), ``jn`` (m, K) nuisance
    Jacobian (mm per mm), ``ref`` the zero-column reference norm. Returns (``ks`` projected
    off the chosen nuisance columns (m, P), the chosen columns' indices, sorted).
    """
    m, n_k = jn.shape
    if nuisance_groups is None:
        groups, glob = [(slice(0, m), np.arange(n_k))], np.zeros(0, int)
    else:
        groups, glob = nuisance_groups
    kp = ks.copy()
    jg = jn[:, glob].copy()
    chosen: list[int] = []
    held = (np.zeros(n_k, bool) if nuisance_held is None
            else np.asarray(nuisance_held, dtype=bool))
    for rows, cols in groups:
        cols = np.asarray(cols, dtype=int)
        cols = cols[~held[cols]]
        sub = jn[rows][:, cols]
        nrm = np.linalg.norm(sub, axis=0)
        nz = np.flatnonzero(nrm > rtol * ref)
        if nz.size == 0:
            continue
        ind_n, _, _ = _independent(sub[:, nz] / nrm[nz], rtol)
        keep = nz[ind_n]
        chosen += cols[keep].tolist()
        qn, _ = np.linalg.qr(sub[:, keep] / nrm[keep])
        kp[rows] -= qn @ (qn.T @ kp[rows])
        jg[rows] -= qn @ (qn.T @ jg[rows])
    if glob.size:
        nrm = np.linalg.norm(jg, axis=0)
        nz = np.flatnonzero(nrm > rtol * ref)
        if nz.size:
            ind_n, _, _ = _independent(jg[:, nz] / nrm[nz], rtol)
            keep = nz[ind_n]
            chosen += glob[keep].tolist()
            qn, _ = np.linalg.qr(jg[:, keep] / nrm[keep])
            kp -= qn @ (qn.T @ kp)
    return kp, np.array(sorted(chosen), dtype=int)


def _apply_noise_rule(kp: np.ndarray, ind: np.ndarray, dep: np.ndarray, noise_mm: float,
                      max_std_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """The noise rule: keep the leading columns of ``ind`` (into ``kp`` (m, P)) while
    ``noise_mm / s_min <= max_std_mm`` (mm at L_c); the dropped join ``dep``. (ind, dep)."""
    keep = []
    for j in ind:
        trial = [*keep, int(j)]
        sv = np.linalg.svd(kp[:, trial], compute_uv=False)
        if noise_mm / sv[-1] <= max_std_mm:
            keep = trial
    dropped = [int(j) for j in ind if j not in set(keep)]
    return (np.array(keep, dtype=int),
            np.concatenate([dep, np.array(dropped, dtype=int)]).astype(int))


def _observability(kp: np.ndarray, ind: np.ndarray, m: int) -> tuple[float, dict[str, float]]:
    """Step 5: condition number and O1..O5 from the singular values of ``kp[:, ind]`` (mm per
    mm, ``m`` readings); infinite and zeros with no identifiable column."""
    if not ind.size:
        return float("inf"), {"O1": 0.0, "O2": 0.0, "O3": 0.0, "O4": 0.0, "O5": 0.0}
    s_id = np.linalg.svd(kp[:, ind], compute_uv=False)
    cond = float(s_id[0] / s_id[-1])
    obs = {
        "O1": float(np.exp(np.mean(np.log(s_id))) / np.sqrt(m)),
        "O2": float(s_id[-1] / s_id[0]),
        "O3": float(s_id[-1]),
        "O4": float(s_id[-1] ** 2 / s_id[0]),
        "O5": float(1.0 / np.sum(1.0 / s_id)),
    }
    return cond, obs


def _relations_and_null_space(kp: np.ndarray, ind: np.ndarray, dep: np.ndarray,
                              zero: list[int], scale: np.ndarray, names: list[str]
                              ) -> tuple[dict[str, dict[str, float]], list[dict[str, float]]]:
    """Step 4: ``{related: {identifiable: coefficient}}`` (physical units) and one null-space
    vector (mm, rad) per zero or related column, from ``kp`` (m, P) and ``scale`` (P,)."""
    relations: dict[str, dict[str, float]] = {}
    null_space: list[dict[str, float]] = []
    for j in zero:
        null_space.append({names[j]: 1.0})
    if dep.size and not ind.size:
        null_space += [{names[j]: 1.0} for j in dep]
        relations = {names[j]: {} for j in dep}
    elif dep.size:
        coef, *_ = np.linalg.lstsq(kp[:, ind], kp[:, dep], rcond=None)
        for col, j in enumerate(dep):
            # scaled: kp_j = kp_ind c, and J = kp / scale, so J_j = J_ind c scale_ind / scale_j
            c_s = coef[:, col]
            c_phys = c_s * scale[ind] / scale[j]
            # terms below 1e-6 of the largest (scaled) are rounding of the least squares
            big = np.abs(c_s) > 1e-6 * max(1e-300, float(np.abs(c_s).max()))
            rel = {names[i]: float(c) for i, c, b in zip(ind, c_phys, big, strict=True) if b}
            relations[names[j]] = rel
            vec = {names[j]: 1.0}
            vec.update({k: -v for k, v in rel.items()})
            null_space.append(vec)
    return relations, null_space


def considered_text(model, columns) -> str:
    """Say which parameter groups ``columns`` covers (joint / base / tool)."""
    cols = set(int(c) for c in columns)
    nk = model.n_kinematic
    groups = []
    if cols & set(range(nk)):
        groups.append("joint")
    if cols & set(range(nk, nk + 6)):
        groups.append("base")
    if cols & set(range(nk + 6, nk + 12)):
        groups.append("tool")
    return " + ".join(groups) + " parameters"


def identifiability(obs, x=None, nuisance=None, *, rtol: float | None = None,
                    pose_precision_mm: float = 1e-6, noise_mm: float | None = None,
                    max_std_mm: float | None = None,
                    length_scale_mm: float | None = None) -> IdentifiabilityResult:
    """Identifiability of an :class:`~dbbcal.identification.observations.ObservationModel`.

    The Jacobian is taken at ``x`` (considered parameters, default nominal) and
    ``nuisance`` (default the nominal centres / zeros). ``length_scale_mm`` defaults to
    :func:`characteristic_length` of the campaign's tool positions. Other options as in
    :func:`analyse_jacobian`.
    """
    x = obs.x0() if x is None else np.asarray(x, float)
    nuisance = obs.nuisance0 if nuisance is None else np.asarray(nuisance, float)
    _, jk, jn = obs.jacobians(x, nuisance)
    # analyse the unweighted-equivalent problem scaled by the weights (jk, jn are
    # already divided by sigma, which is what the fit sees)
    if length_scale_mm is None:
        length_scale_mm = characteristic_length(obs.positions_at(x).T)
    is_len = np.concatenate([obs.robot.is_length[obs.columns],
                             np.zeros(len(obs.param_names) - obs.n_robot, bool)])
    kinds: dict[str, int] = {}
    for b in obs.blocks:
        kinds[b.kind] = kinds.get(b.kind, 0) + b.n_rows
    return analyse_jacobian(jk, jn, obs.param_names, obs.nuisance_names, is_len,
                            length_scale_mm, rtol=rtol, pose_precision_mm=pose_precision_mm,
                            noise_mm=noise_mm,
                            max_std_mm=max_std_mm,
                            considered=considered_text(obs.robot, obs.columns), kinds=kinds,
                            column_ref=float(np.linalg.norm(obs.weights)),
                            nuisance_groups=obs.nuisance_groups(),
                            nuisance_held=obs.plane_normal_nuisance(),
                            unit_mm=obs.unit_mm(length_scale_mm) if obs.extensions else None)
