"""Identification: the paper's iterative least squares and Levenberg-Marquardt.

Both solvers work on an :class:`~dbbcal.calibration.observations.ObservationModel`:
residuals ``S = measured - predicted`` and the model Jacobian ``J`` (``J eta = S``).

**The paper's method** (``method="paper"``), section 2.3 of the paper with its errata
(docs/paper.md section 3). Each iteration:

1. evaluate S and J at the current model; scale the columns (angles times 1/L_c, then
   unit norm) and drop the zero columns;
2. solve ``J eta = S`` by least squares on the independent combinations: the kinematic
   columns and S are first projected off the span of the nuisance columns (what a
   centre-ball shift explains is left to the centre), then the kinematic step is the
   truncated-SVD (minimum-norm) solution at the numerical rank (the rank rule of
   ``identifiability.py``), which moves the parameters only along directions the data
   determine and never along the null space (no normal equations), and the nuisance step
   is the least-squares fit of what remains;
3. check 1: ``max |eta| < eps`` (default 0.01) with eta in dimensionless form (angles in
   rad, lengths divided by L_c). If not, eta is recalculated as the Levenberg-damped
   solution ``sum_i s_i / (s_i^2 + lambda) (u_i . S) v_i`` with the smallest lambda that
   brings max|eta| below 0.999 eps (the weakly determined directions are shortened first);
4. check 2: ``||S'|| < ||S||`` with S' the residual of the corrected model. If not, the
   step is halved (up to ``max_halvings`` times); if it still fails the iteration is
   rejected, recorded, and the method stops (the same point gives the same step);
5. otherwise the corrected model replaces the current one; repeat up to ``n_iter`` times.

By default the rank is re-determined at every iteration, at the current model: away from
the exactly nominal geometry some combinations that are unidentifiable at nominal become
weakly identifiable (docs/method.md gives the numbers), and noise-free position data with
errors outside the nominal identifiable span need them to reach the nanometre level.
``reselect=False`` keeps the set identifiable at the nominal model instead (what LM
does); on DBB data that is the better choice, since the weak directions then only chase
second-order residuals (docs/method.md).

**Levenberg-Marquardt** (``method="lm"``): ``scipy.optimize.least_squares`` with the
analytic Jacobian, over the identifiable parameters of the analysis at the nominal model
plus the identifiable nuisance parameters; every other parameter is held at its nominal
value and reported as such. ``loss`` (a robust loss such as ``"soft_l1"``, ``"huber"``)
and ``bounds`` select the ``trf`` method, otherwise MINPACK's ``lm`` is used (on the
variable-projection form when every fitted nuisance parameter belongs to one set-up).
Guarantees: the returned model is never worse than the start (weighted residual norm at
the nominal model and nominal set-ups; otherwise the start is returned with
``converged=False`` and the reason in the history and the message), and ``converged`` is
True only if MINPACK stopped on a tolerance, every set-up fit converged, and (without
loss and bounds) the solution is stationary: largest residual/column cosine <= 1e-6.

**Results** (:class:`CalibrationResult`): identified values; standard errors from the
covariance ``s^2 (J^T J)^-1`` of the fitted variables at the solution, computed by SVD,
with ``s^2 = ||r||^2 / (m - p)`` the residual variance; the correlation matrix; residual
RMS before and after; the iteration history. An identified value is the estimate of the
identifiable *combination* its parameter stands for (``identifiability.relations``): the
errors of related parameters are absorbed into it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dbbcal.calibration.combinations import DEFAULT_MAX_STD_MM
from dbbcal.calibration.lm import solve_lm
from dbbcal.errors import ComputationError, InputError

__all__ = [
    "CalibrationResult",
    "IterationRecord",
    "calibrate_campaign",
    "identify",
]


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


GTOL_CHECK = 1e-5
"""Largest cosine between the residual and a fitted column at a solution LM reports as
converged (see the first-order check in :func:`identify`). Measured: 1e-13 to 4e-9 at
converged fits of well-determined columns; up to 1.6e-6 along a weak fitted combination
(singular value 1 % of the largest), where a step's cost reduction (cosine^2, 2e-12
relative) is at the precision of the set-up fits the reduced cost is made of, so neither
LM nor a Gauss-Newton step can lower it; a solver stopped away from a minimum leaves
1e-2 or more."""


def _num(v):
    v = float(v)
    return v if np.isfinite(v) else None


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
        The :class:`~dbbcal.calibration.identifiability.IdentifiabilityResult` at nominal.
    converged, message:
        Whether the solver reports convergence, and its message.
    """

    method: str
    nominal: object
    calibrated: object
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
    identifiability: object
    converged: bool
    message: str
    block_names: list[str] = field(default_factory=list)
    block_rms_after_mm: dict[str, float] = field(default_factory=dict)
    block_rms_before_mm: dict[str, float] = field(default_factory=dict)
    block_setups: dict[str, str] = field(default_factory=dict)
    trust: object = None
    jumps: list = field(default_factory=list)

    @property
    def applied(self) -> bool:
        """False when the default rule found no change worth applying (cross-validation
        not lower than nominal, or nothing determined): the model is then the nominal."""
        return True if self.trust is None else bool(self.trust.applied)

    @property
    def held_out(self) -> dict[str, np.ndarray]:
        """``{circle name: (rows,) residual mm}`` under the cross-validation fold
        that held its set-up out, for an applied default fit; {} otherwise (then the
        report's 'after' is the in-sample prediction, and says so)."""
        if self.trust is None or not self.trust.applied:
            return {}
        return dict(self.trust.held_out)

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
        params = {}
        for i, n in enumerate(self.param_names):
            params[n] = {
                "nominal": float(self.nominal_values[i]),
                "identified": float(self.identified_values[i]),
                "std": _num(self.std[i]),
                "fitted": bool(self.fitted[i]),
                "unit": "mm" if self.nominal.is_length[self.nominal.param_index[n]] else "rad",
            }
        nuis = {n: {"value": float(v), "std": _num(s), "fitted": bool(f)}
                for n, v, s, f in zip(self.nuisance_names, self.nuisance_values,
                                      self.nuisance_std, self.nuisance_fitted, strict=True)}
        return {
            "identifiability": self.identifiability.to_json_dict(),
            "params": params,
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
            "trust": None if self.trust is None else self.trust.to_json_dict(),
            "jumps": [j.to_json_dict() for j in self.jumps],
        }

    def write_robot(self, path, force: bool = False) -> None:
        """Write the calibrated robot TOML (atomic; refuses an existing file unless force)."""
        from dbbcal.fileio import check_writable

        check_writable(path, force)
        self.calibrated.to_toml(path, force=True)


# ----------------------------------------------------------------------------- helpers


def _scaled(obs, length_scale_mm: float) -> np.ndarray:
    """Column scale factors of [kinematic, nuisance]: 1/L_c for angles, 1 for lengths."""
    is_len = obs.robot.is_length[obs.columns]
    return np.concatenate([np.where(is_len, 1.0, 1.0 / length_scale_mm),
                           np.ones(len(obs.nuisance_names))])


def _rms(r: np.ndarray) -> float:
    return float(np.sqrt(np.mean(r * r))) if r.size else 0.0


def _covariance(a: np.ndarray, r: np.ndarray, rtol: float) -> tuple[np.ndarray, float]:
    """Covariance ``s^2 (A^T A)^+`` by SVD (A the residual-weighted model Jacobian)."""
    m = a.shape[0]
    norms = np.linalg.norm(a, axis=0)
    norms[norms == 0] = 1.0
    _, s, vt = np.linalg.svd(a / norms, full_matrices=False)
    keep = s > rtol * s[0] if s.size else np.zeros(0, bool)
    dof = m - int(keep.sum())
    s2 = float(r @ r) / dof if dof > 0 else float("nan")
    vs = vt[keep].T / s[keep]
    cov = (vs @ vs.T) / np.outer(norms, norms) * s2
    return cov, s2


def _covariance_blocked(ak: np.ndarray, jn: np.ndarray, groups, fit_set: np.ndarray,
                        r: np.ndarray, rtol: float) -> tuple[np.ndarray, np.ndarray]:
    """Covariance with set-up nuisance eliminated block by block (all by QR / SVD).

    With ``A`` the kinematic columns and ``B_b`` each set-up's fitted nuisance columns,
    the kinematic covariance is ``s^2 (A_p^T A_p)^+`` with ``A_p`` = A projected off every
    ``B_b`` (the Schur complement), and the nuisance variances are the diagonals of
    ``s^2 R_b^-1 R_b^-T + G_b C_kk G_b^T`` with ``B_b = Q_b R_b``, ``G_b = R_b^-1 Q_b^T A_b``.
    Returns ``(C_kk, nuisance variances (K,))``.
    """
    m = ak.shape[0]
    ap = ak.copy()
    facts = []
    n_fit = 0
    for rows, cols in groups:
        c = cols[fit_set[cols]]
        if c.size == 0:
            continue
        q, rr = np.linalg.qr(jn[rows][:, c])
        ap[rows] -= q @ (q.T @ ak[rows])
        facts.append((rows, c, q, rr))
        n_fit += c.size
    norms = np.linalg.norm(ap, axis=0)
    norms[norms == 0] = 1.0
    _, s, vt = np.linalg.svd(ap / norms, full_matrices=False)
    keep = s > rtol * s[0] if s.size else np.zeros(0, bool)
    dof = m - int(keep.sum()) - n_fit
    s2 = float(r @ r) / dof if dof > 0 else float("nan")
    vs = vt[keep].T / s[keep]
    ckk = (vs @ vs.T) / np.outer(norms, norms) * s2
    var = np.full(jn.shape[1], np.nan)
    for rows, c, q, rr in facts:
        g = np.linalg.solve(rr, q.T @ ak[rows])
        rinv = np.linalg.inv(rr)
        var[c] = np.diag(s2 * rinv @ rinv.T + g @ ckk @ g.T)
    return ckk, var


def _analysis(obs, x, nuis, rtol, pose_precision_mm, noise_mm, max_std_mm, length_scale_mm):
    from dbbcal.calibration.identifiability import identifiability

    return identifiability(obs, x, nuis, rtol=rtol, pose_precision_mm=pose_precision_mm,
                           noise_mm=noise_mm, max_std_mm=max_std_mm,
                           length_scale_mm=length_scale_mm)


# ----------------------------------------------------------------------------- solvers


def _tsvd(a: np.ndarray, rtol: float, ref: float):
    """Truncated SVD of the nonzero, unit-normalised columns of ``a``.

    A column is zero when its norm is below ``rtol * ref`` (see identifiability.py).
    Returns (nonzero mask, column norms, U_r, s_r, V_r) at the numerical rank.
    """
    norms = np.linalg.norm(a, axis=0)
    nz = norms > rtol * ref
    if not np.any(nz):
        return nz, norms, np.zeros((a.shape[0], 0)), np.zeros(0), np.zeros((0, 0))
    u, s, vt = np.linalg.svd(a[:, nz] / norms[nz], full_matrices=False)
    rank = int(np.sum(s > rtol * s[0]))
    return nz, norms, u[:, :rank], s[:rank], vt[:rank].T


def _paper_iterations(obs, x, nuis, *, eps, n_iter, max_halvings, rtol_fn, scale,
                      length_scale_mm, log, fixed=None):
    records: list[IterationRecord] = []
    n_x = x.size
    for it in range(1, n_iter + 1):
        r, jk, jn = obs.jacobians(x, nuis)
        norm_s = float(np.linalg.norm(r))
        ak = jk * scale[:n_x]                       # d reading / d (mm-equivalent)
        if fixed is not None:                       # only the nominal identifiable set
            keep_k = np.zeros(n_x, bool)
            keep_k[fixed[0]] = True
            keep_n = np.zeros(jn.shape[1], bool)
            keep_n[fixed[1]] = True
            ak = ak * keep_k
            jn = jn * keep_n
        rtol = rtol_fn((jk.shape[0], jk.shape[1] + jn.shape[1]))
        # nuisance first: project the kinematic columns and S off the nuisance span
        ref = float(np.linalg.norm(obs.weights))
        nzn, nrm_n, un, sn, vn = _tsvd(jn, rtol, ref)
        kp = ak - un @ (un.T @ ak)
        sp = r - un @ (un.T @ r)
        nzk, nrm_k, uk, sk, vk = _tsvd(kp, rtol, ref)
        rank = int(sk.size)
        if rank == 0:
            records.append(IterationRecord(it, False, "rejected: no identifiable column",
                                           norm_s, norm_s, float("nan"), 0))
            break
        ukr = uk.T @ sp

        def step_for(lam: float, vk=vk, ukr=ukr, sk=sk, nzk=nzk, nrm_k=nrm_k, ak=ak, r=r,
                     nzn=nzn, nrm_n=nrm_n, un=un, sn=sn, vn=vn) -> np.ndarray:
            ek = np.zeros(n_x)
            ek[nzk] = (vk @ (ukr * sk / (sk * sk + lam))) / nrm_k[nzk]
            en = np.zeros(len(nrm_n))
            if sn.size:                              # nuisance given the kinematic step
                en[nzn] = (vn @ ((un.T @ (r - ak @ ek)) / sn)) / nrm_n[nzn]
            return np.concatenate([ek, en])          # mm-equivalent (angles times L_c)

        eta_eq = step_for(0.0)
        max_eta = float(np.abs(eta_eq).max() / length_scale_mm)
        step = 1.0
        why = []
        if eps is not None and max_eta >= eps:
            # recalculate eta: Levenberg damping of the kinematic step, the smallest
            # lambda that brings max|eta| under eps (bisection on log lambda)
            lo_l, hi_l = np.log(sk[-1] ** 2 * 1e-6), np.log(sk[0] ** 2 * 1e12)
            for _b in range(60):
                mid = 0.5 * (lo_l + hi_l)
                if np.abs(step_for(np.exp(mid))).max() / length_scale_mm < 0.999 * eps:
                    hi_l = mid
                else:
                    lo_l = mid
            lam = float(np.exp(hi_l))
            eta_eq = step_for(lam)
            why.append(f"max|eta| {max_eta:.3g} >= eps {eps:g}: recalculated with damping "
                       f"lambda {lam:.3g} (max|eta| {np.abs(eta_eq).max() / length_scale_mm:.3g})")
        eta = eta_eq * scale                         # mm / rad
        accepted = False
        norm_after = norm_s
        for _h in range(max_halvings + 1):
            x_new = x + step * eta[:n_x]
            n_new = nuis + step * eta[n_x:]
            norm_after = float(np.linalg.norm(obs.residuals(x_new, n_new)))
            if norm_after < norm_s:
                accepted = True
                break
            step *= 0.5
        if accepted:
            if step < 1.0 and not why:
                why.append(f"||S'|| >= ||S|| at the full step: halved to {step:.3g}")
            reason = "accepted" + (" (" + "; ".join(why) + ")" if why else "")
            x, nuis = x_new, n_new
        else:
            reason = (f"rejected: ||S'|| >= ||S|| ({norm_s:.6g}) even after "
                      f"{max_halvings} halvings; stopped")
        records.append(IterationRecord(it, accepted, reason, norm_s, norm_after, max_eta, rank,
                                       step, _rms(obs.residuals(x, nuis) / obs.weights)))
        if log:
            log(f"iteration {it}: ||S|| {norm_s:.6g} -> {norm_after:.6g}, rank {rank}, "
                f"max|eta| {max_eta:.3g}, {reason}")
        if not accepted:
            break
    return x, nuis, records


def identify(obs, method: str = "lm", *, rule: str | None = None,
             eps: float | None = 0.01, n_iter: int = 10,
             max_halvings: int = 10, reselect: bool | None = None, loss: str = "linear",
             f_scale: float = 1.0,
             bounds: dict[str, tuple[float, float]] | None = None, rtol: float | None = None,
             pose_precision_mm: float = 1e-6, noise_mm: float | None = None,
             max_std_mm: float | None = None, length_scale_mm: float | None = None,
             max_nfev: int | None = None, cross_validate: bool = True,
             gauge: bool = True, n_combinations: int | None = None,
             progress: Callable[[str], None] | None = None) -> CalibrationResult:
    """Identify the parameters of ``obs`` (an ObservationModel) by ``method``.

    Parameters
    ----------
    method:
        ``"lm"`` (Levenberg-Marquardt) or ``"paper"``.
    rule:
        What is fitted. ``"auto"`` (default for LM without ``noise_mm``/``bounds``): the
        leading combinations of the scaled, set-up-projected Jacobian whose standard error,
        from the noise the data show (post-fit residual, correlation along each circle,
        floored at the bar's specification), is below ``max_std_mm`` (default
        :data:`~dbbcal.calibration.combinations.DEFAULT_MAX_STD_MM`), the free part fixed
        by the minimum L_c-scaled norm, the truncation chosen by leave-set-ups-out
        cross-validation (``cross_validate``), the rigid gauge fixed (``gauge``);
        ``n_combinations`` forces the number of leading combinations (no rule, no
        cross-validation: the oracle of ``benchmarks/trust.py``).
        ``"columns"``: the parameters the identifiability analysis calls identifiable
        (rank tolerance, optionally its noise rule ``noise_mm``/``max_std_mm``), the
        version-1 behaviour and the paper's method.
    eps, n_iter, max_halvings:
        The paper's method: step bound (dimensionless, see the module docstring; None
        disables check 1), number of iterations, step halvings of check 2.
    reselect:
        The paper's method: re-determine the independent columns at every iteration (at
        the current model) or keep the set identifiable at the nominal model. Default:
        fixed on data with DBB readings (re-selecting lets weak directions chase
        second-order residuals and stall), re-selected otherwise.
    loss, f_scale, bounds:
        LM: robust loss of ``scipy.optimize.least_squares`` and its scale (in units of
        the weighted residuals), and ``{param name: (low, high)}`` bounds (mm, rad) on
        fitted parameters (``rule="columns"`` only).
    rtol, pose_precision_mm, noise_mm, max_std_mm, length_scale_mm:
        Identifiability options (see ``identifiability.analyse_jacobian``).
    max_nfev:
        LM: the largest number of function evaluations (default scipy's).
    progress:
        Optional callable receiving one line of text per iteration.

    Raises
    ------
    ComputationError
        Nothing identifiable (rank 0, or no combination within the tolerance), or a
        solver failure.
    """
    from dbbcal.calibration.identifiability import EPS, characteristic_length

    if method not in ("lm", "paper"):
        raise InputError(f"method {method!r} must be 'lm' or 'paper'.")
    if rule is None:
        rule = "auto" if (method == "lm" and noise_mm is None and not bounds) else "columns"
    if rule not in ("auto", "columns"):
        raise InputError(f"rule {rule!r} must be 'auto' or 'columns'.")
    if rule == "auto" and (method != "lm" or bounds):
        raise InputError("rule 'auto' fits combinations with LM; bounds on parameters and "
                         "the paper's method need rule='columns'.")
    x0 = obs.x0()
    n0 = obs.nuisance0.copy()
    if length_scale_mm is None:
        length_scale_mm = characteristic_length(obs.robot.fk_positions(obs.q))
    ident = _analysis(obs, x0, n0, rtol, pose_precision_mm,
                      noise_mm if rule == "columns" else None,
                      max_std_mm if rule == "columns" else None, length_scale_mm)
    if ident.rank == 0:
        raise ComputationError("nothing is identifiable from these data: every kinematic "
                               "column is zero or explained by the set-up parameters.")
    r0 = obs.residuals(x0, n0)
    before = _rms(r0 / obs.weights)
    fit_k = np.array([obs.param_names.index(n) for n in ident.identifiable], dtype=int)
    fit_n = np.array([obs.nuisance_names.index(n) for n in ident.nuisance_identifiable],
                     dtype=int)
    scale = _scaled(obs, length_scale_mm)

    def rtol_fn(shape):
        if rtol is not None:
            return rtol
        return max(max(shape) * EPS, pose_precision_mm / length_scale_mm)

    records: list[IterationRecord] = []
    use_trf = False
    last_jac: dict[str, np.ndarray] = {}
    converged = True
    message = ""
    trust = None
    basis = None
    if method == "paper":
        if reselect is None:
            reselect = not any(b.kind == "dbb" for b in obs.blocks)
        x, nuis, records = _paper_iterations(
            obs, x0.copy(), n0.copy(), eps=eps, n_iter=n_iter, max_halvings=max_halvings,
            rtol_fn=rtol_fn, scale=scale, length_scale_mm=length_scale_mm, log=progress,
            fixed=None if reselect else (fit_k, fit_n))
        message = (f"{sum(r.accepted for r in records)} of {len(records)} iteration(s) "
                   "accepted")
        basis = np.eye(x0.size)[:, fit_k]
    elif rule == "columns":
        lohi = None
        if bounds:
            nz = fit_k.size + fit_n.size
            lo, hi = np.full(nz, -np.inf), np.full(nz, np.inf)
            for name, (a, b) in bounds.items():
                if name not in obs.param_names:
                    raise InputError(f"bounds: unknown parameter {name!r}; known: "
                                     f"{', '.join(obs.param_names)}.")
                if name in ident.identifiable:
                    k = ident.identifiable.index(name)
                    v0 = x0[fit_k[k]]
                    if not float(a) < float(b) or not float(a) <= v0 <= float(b):
                        raise InputError(f"bounds for {name}: ({a}, {b}) must satisfy low < "
                                         f"high and contain the nominal value {v0!r}.")
                    lo[k], hi[k] = float(a) - v0, float(b) - v0
            lohi = (lo, hi)
        basis = np.eye(x0.size)[:, fit_k]
        x, nuis, converged, message, last_jac, use_trf = solve_lm(
            obs, x0, n0, basis, fit_n, records, record_cls=IterationRecord, rms=_rms,
            sel=fit_k, loss=loss, f_scale=f_scale, lohi=lohi, max_nfev=max_nfev,
            progress=progress)
    else:
        from dbbcal.calibration.trust import fit_combinations

        trust = fit_combinations(
            obs, x0, n0, fit_n, scale, length_scale_mm, rtol_fn,
            max_std_mm=DEFAULT_MAX_STD_MM if max_std_mm is None else max_std_mm,
            records=records, record_cls=IterationRecord, rms=_rms, loss=loss,
            f_scale=f_scale, max_nfev=max_nfev, progress=progress,
            cross_validate=cross_validate, force_k=n_combinations)
        x, nuis, converged, message, last_jac = (trust.x, trust.nuisance, trust.converged,
                                                 trust.message, trust.last_jac)
        basis = trust.basis_matrix

    # Never return a model worse than the start: the cost minimised is the weighted
    # residual norm, compared here with the same function at the start (x0, n0). With one
    # sigma for every reading (the default) its order is that of the reported RMS.
    r_end = obs.residuals(x, nuis)
    norm0 = float(np.linalg.norm(r0))
    norm_end = float(np.linalg.norm(r_end))
    if not np.isfinite(norm_end) or norm_end > norm0:
        why = (f"rejected: the solution's residual norm {norm_end:.6g} exceeds the start's "
               f"{norm0:.6g} (RMS {_rms(r_end / obs.weights):.6g} mm against "
               f"{before:.6g} mm); returned the start")
        records.append(IterationRecord(len(records) + 1, False, why, norm0, norm_end,
                                       float("nan"), int(basis.shape[1] + fit_n.size), 0.0,
                                       before))
        if progress:
            progress(f"{method} iteration {len(records)}: {why}")
        x, nuis = x0.copy(), n0.copy()
        r_end = r0
        converged = False
        message = f"{message}; {why}" if message else why

    # uncertainty and stationarity at the solution, over the fitted variables
    nb = basis.shape[1]
    if last_jac and np.array_equal(last_jac["x"], x) and np.array_equal(last_jac["nu"], nuis):
        r, jk_fit, jn = last_jac["r"], last_jac["jk"], last_jac["jn"]
    else:
        r, jk_all, jn = obs.jacobians(x, nuis)
        jk_fit = jk_all @ basis
    if (method == "paper" or not use_trf) and converged and nb:
        # first-order check of the least-squares problem solved (MINPACK's gtol measure):
        # at a minimum the residual is orthogonal to every fitted column, kinematic and
        # nuisance (with the set-up parameters eliminated, the nuisance part is the inner
        # fit's own condition and the kinematic part the reduced gradient, which is exact).
        # Measured at converged solutions: 1e-13 to 4e-9; a step-size stop (xtol) away
        # from a minimum leaves far more, so 1e-6 separates the two with margin. The
        # paper's method is held to the same test: its iterations say what they did, the
        # test whether they arrived.
        cols = np.hstack([jk_fit, jn[:, fit_n]])
        nr = float(np.linalg.norm(r))
        cn = np.linalg.norm(cols, axis=0)
        cn[cn == 0] = 1.0
        # a residual at the rounding level of the positions (eps L_c per reading, 1e3
        # for what accumulates along the chain) has no direction worth testing
        floor = 1e3 * EPS * length_scale_mm * float(np.linalg.norm(obs.weights))
        cosine = float(np.abs(cols.T @ r / cn).max() / nr) if nr > floor else 0.0
        if cosine > GTOL_CHECK:
            converged = False
            message += (f"; not a stationary point: the residual's largest cosine with a "
                        f"fitted column is {cosine:.3g} > {GTOL_CHECK:g}")
    if method == "paper" and not records:
        converged = False
    groups, glob = obs.nuisance_groups()
    fit_set = np.zeros(n0.size, bool)
    fit_set[fit_n] = True
    std = np.full(x0.size, np.nan)
    nstd = np.full(n0.size, np.nan)
    if trust is not None:
        from dbbcal.calibration.uncertainty import cluster_covariance

        cz, nvar = cluster_covariance(obs, jk_fit, jn, fit_set, r)
        trust.set_covariance(cz)
        cov = basis @ cz @ basis.T
        dk_all = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        moved = (np.abs(basis).max(axis=1) > 1e-12 * float(np.abs(basis).max())
                 if basis.size else np.zeros(x0.size, bool))
        std[moved] = dk_all[moved]
        nstd[fit_set] = np.sqrt(np.clip(nvar[fit_set], 0.0, None))
        corr_idx = np.flatnonzero(moved)
        ck = cov[np.ix_(corr_idx, corr_idx)]
        corr_names = [obs.param_names[i] for i in corr_idx]
        fitted = moved
    else:
        if not np.any(fit_set[glob]):
            cov, nvar = _covariance_blocked(jk_fit, jn, groups, fit_set, r,
                                            rtol_fn((jk_fit.shape[0], nb + fit_n.size)))
            std[fit_k] = np.sqrt(np.clip(np.diag(cov), 0.0, None))
            nstd[fit_set] = np.sqrt(np.clip(nvar[fit_set], 0.0, None))
        else:
            a = np.hstack([jk_fit, jn[:, fit_n]])
            cov, _ = _covariance(a, r, rtol_fn(a.shape))
            sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
            std[fit_k] = sd[:nb]
            nstd[fit_n] = sd[nb:]
        ck = cov[:nb, :nb]
        corr_names = list(ident.identifiable)
        fitted = np.zeros(x0.size, bool)
        fitted[fit_k] = True
    dk = np.sqrt(np.clip(np.diag(ck), 1e-300, None))
    corr = ck / np.outer(dk, dk)
    nfitted = np.zeros(n0.size, bool)
    nfitted[fit_n] = True
    res_after = r_end / obs.weights              # the same function as "before"
    res_before = r0 / obs.weights
    full = obs._full_params(x)
    if trust is not None and gauge and trust.applied:
        # the rigid motion the bar cannot see, removed (readings unchanged)
        from dbbcal.calibration.gauge import fix_gauge

        full, nuis, trust.gauge = fix_gauge(obs, full, nuis)
        x = full[obs.columns].copy()
    calibrated = obs.robot.with_params(full)
    names = [b.name for b in obs.blocks]
    rb = obs.block_residuals(res_before)
    ra = obs.block_residuals(res_after)
    result = CalibrationResult(
        method=method, nominal=obs.robot, calibrated=calibrated,
        param_names=list(obs.param_names), nominal_values=x0, identified_values=x,
        std=std, fitted=fitted, correlation_names=corr_names,
        correlation=corr, nuisance_names=list(obs.nuisance_names), nuisance_values=nuis,
        nuisance_std=nstd, nuisance_fitted=nfitted, residual_rms_before_mm=before,
        residual_rms_after_mm=_rms(res_after), residuals_after=res_after,
        iterations=records, identifiability=ident, converged=converged, message=message,
        block_names=names, block_rms_after_mm={n: _rms(ra[n]) for n in names},
        block_rms_before_mm={n: _rms(rb[n]) for n in names},
        block_setups=obs.setup_of_block(),
        trust=trust,
    )
    return result


def calibrate_campaign(campaign, method: str = "lm", *, include_base_tool: bool = False,
                       columns=None, bar_offset: bool = False, sigma_dbb_mm: float = 1.0,
                       sigma_xy_mm: float = 1.0, sigma_axis_mm: float = 1.0,
                       **options) -> CalibrationResult:
    """Identify a campaign's robot: the entry point of ``dbbcal calibrate``.

    Parameters
    ----------
    campaign:
        A :class:`~dbbcal.calibration.campaign.Campaign` (joints resolved on demand).
    method:
        ``"lm"`` or ``"paper"``.
    include_base_tool:
        Consider the base and tool parameters as well as the joint parameters.
    columns:
        Explicit parameter names (or indices) to consider, overriding the above.
    bar_offset:
        Fit one bar-length offset shared by the dbb set-ups.
    sigma_dbb_mm, sigma_xy_mm, sigma_axis_mm:
        Reading standard deviations weighting the kinds against each other.
    options:
        Passed to :func:`identify` (``eps``, ``n_iter``, ``loss``, ``bounds``, ``rtol``,
        ``noise_mm``, ``max_std_mm``, ``progress``, ...).
    """
    from dbbcal.calibration.jumps import screen_jumps
    from dbbcal.calibration.observations import ObservationModel, blocks_from_campaign

    campaign, jumps = screen_jumps(campaign)       # a slipped ball is reported, not fitted
    robot = campaign.robot
    if columns is not None:
        cols = []
        for c in columns:
            if isinstance(c, str):
                if c not in robot.param_index:
                    raise InputError(f"unknown parameter {c!r}; known: "
                                     f"{', '.join(robot.param_names)}.")
                cols.append(robot.param_index[c])
            else:
                cols.append(int(c))
    elif include_base_tool:
        cols = list(range(robot.params.size))
    else:
        cols = list(range(robot.n_kinematic))
    blocks = blocks_from_campaign(campaign, sigma_dbb_mm=sigma_dbb_mm, sigma_xy_mm=sigma_xy_mm,
                                  sigma_axis_mm=sigma_axis_mm)
    obs = ObservationModel(robot, blocks, columns=cols, bar_offset=bar_offset)
    result = identify(obs, method=method, **options)
    result.jumps = jumps
    return result
