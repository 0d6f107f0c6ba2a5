"""The paper's iterative least squares (``identify(obs, method="paper")``).

Section 2.3 of the paper with its errata (docs/paper.md section 3). Each iteration:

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
"""

from __future__ import annotations

import numpy as np

from dbbcal.identification.result import IterationRecord, rms

__all__ = ["paper_iterations"]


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


def paper_iterations(obs, x, nuis, *, eps, n_iter, max_halvings, rtol_fn, scale,
                      length_scale_mm, log, fixed=None):
    """Run the paper's iterations from ``(x, nuis)`` (module docstring).

    Parameters
    ----------
    obs:
        The :class:`~dbbcal.identification.observations.ObservationModel`.
    x, nuis:
        (P,) starting robot parameters (mm, rad) and (K,) nuisance values.
    eps, n_iter, max_halvings:
        Step bound (None disables check 1), number of iterations, halvings of check 2.
    rtol_fn:
        Rank tolerance as a function of the Jacobian's shape.
    scale:
        (P + K,) column scale (1/L_c for angles, 1 otherwise).
    length_scale_mm:
        L_c, mm.
    log:
        Optional :data:`dbbcal.progress.Progress`, one line per iteration (``total``
        None).
    fixed:
        Optional ``(kinematic indices, nuisance indices)``: keep this set of columns
        (``reselect=False``) instead of re-determining it at every iteration.

    Returns
    -------
    (x, nuisance, records): the final values and the :class:`IterationRecord` list.
    """
    records: list[IterationRecord] = []
    n_x = x.size
    for it in range(1, n_iter + 1):
        r, jk, jn = obs.jacobians(x, nuis)
        norm_s = float(np.linalg.norm(r))
        ak = jk * scale[:n_x]                       # d reading / d (mm-equivalent)
        if fixed is not None:                       # only the nominal identifiable set
            ak, jn = _keep_fixed_columns(ak, jn, fixed)
        rtol = rtol_fn((jk.shape[0], jk.shape[1] + jn.shape[1]))
        ref = float(np.linalg.norm(obs.weights))
        sk, step_for = _step_function(r, ak, jn, rtol, ref)
        rank = int(sk.size)
        if rank == 0:
            records.append(IterationRecord(it, False, "rejected: no identifiable column",
                                           norm_s, norm_s, float("nan"), 0))
            break
        eta_eq, max_eta, why = _bounded_step(step_for, sk, eps, length_scale_mm)
        accepted, step, x_new, n_new, norm_after = _halve_until_lower(
            obs, x, nuis, eta_eq * scale, norm_s, max_halvings)
        if accepted:
            if step < 1.0 and not why:
                why.append(f"||S'|| >= ||S|| at the full step: halved to {step:.3g}")
            reason = "accepted" + (" (" + "; ".join(why) + ")" if why else "")
            x, nuis = x_new, n_new
        else:
            reason = (f"rejected: ||S'|| >= ||S|| ({norm_s:.6g}) even after "
                      f"{max_halvings} halvings; stopped")
        records.append(IterationRecord(it, accepted, reason, norm_s, norm_after, max_eta, rank,
                                       step, rms(obs.residuals(x, nuis) / obs.weights)))
        if log:
            log(f"iteration {it}: ||S|| {norm_s:.6g} -> {norm_after:.6g}, rank {rank}, "
                f"max|eta| {max_eta:.3g}, {reason}", it, None)
        if not accepted:
            break
    return x, nuis, records


def _keep_fixed_columns(ak: np.ndarray, jn: np.ndarray, fixed):
    """``ak`` (m, P) and ``jn`` (m, K) with every column outside ``fixed`` = (kinematic
    indices, nuisance indices) set to zero (``reselect=False``)."""
    keep_k = np.zeros(ak.shape[1], bool)
    keep_k[fixed[0]] = True
    keep_n = np.zeros(jn.shape[1], bool)
    keep_n[fixed[1]] = True
    return ak * keep_k, jn * keep_n


def _step_function(r: np.ndarray, ak: np.ndarray, jn: np.ndarray, rtol: float, ref: float):
    """Step 2: the least-squares step of ``J eta = S`` as a function of the damping.

    ``r`` (m,) is S, ``ak`` (m, P) the scaled kinematic columns (per mm-equivalent), ``jn``
    (m, K) the nuisance columns; kinematic columns and S are projected off the nuisance
    span, then solved by truncated SVD. Returns (the kinematic singular values s_r,
    ``step_for(lam)``: eta (P + K,) in mm-equivalent (angles times L_c), the kinematic part
    ``sum_i s_i / (s_i^2 + lam) (u_i . S) v_i`` and the nuisance fitted to what remains).
    """
    n_x = ak.shape[1]
    nzn, nrm_n, un, sn, vn = _tsvd(jn, rtol, ref)
    kp = ak - un @ (un.T @ ak)
    sp = r - un @ (un.T @ r)
    nzk, nrm_k, uk, sk, vk = _tsvd(kp, rtol, ref)
    ukr = uk.T @ sp

    def step_for(lam: float) -> np.ndarray:
        ek = np.zeros(n_x)
        ek[nzk] = (vk @ (ukr * sk / (sk * sk + lam))) / nrm_k[nzk]
        en = np.zeros(len(nrm_n))
        if sn.size:                              # nuisance given the kinematic step
            en[nzn] = (vn @ ((un.T @ (r - ak @ ek)) / sn)) / nrm_n[nzn]
        return np.concatenate([ek, en])          # mm-equivalent (angles times L_c)

    return sk, step_for


def _bounded_step(step_for, sk: np.ndarray, eps, length_scale_mm: float):
    """Check 1: the undamped step, or, if its max|eta| (dimensionless: / L_c mm) is at
    least ``eps``, the smallest Levenberg damping that brings it under 0.999 eps
    (bisection on log lambda over s_r^2 1e-6 .. s_1^2 1e12, 60 halvings).

    Returns (eta (P + K,) mm-equivalent, max|eta| of the undamped step, notes).
    """
    eta_eq = step_for(0.0)
    max_eta = float(np.abs(eta_eq).max() / length_scale_mm)
    why = []
    if eps is not None and max_eta >= eps:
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
    return eta_eq, max_eta, why


def _halve_until_lower(obs, x: np.ndarray, nuis: np.ndarray, eta: np.ndarray, norm_s: float,
                       max_halvings: int):
    """Check 2: the step ``eta`` (P + K,) mm / rad, halved up to ``max_halvings`` times
    until ``||S'|| < ||S||`` (= ``norm_s``). Returns (accepted, step factor, x (P,),
    nuisance (K,) at that step, ||S'||)."""
    n_x = x.size
    step = 1.0
    accepted = False
    norm_after = norm_s
    x_new, n_new = x, nuis
    for _h in range(max_halvings + 1):
        x_new = x + step * eta[:n_x]
        n_new = nuis + step * eta[n_x:]
        norm_after = float(np.linalg.norm(obs.residuals(x_new, n_new)))
        if norm_after < norm_s:
            accepted = True
            break
        step *= 0.5
    return accepted, step, x_new, n_new, norm_after
