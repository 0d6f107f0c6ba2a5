"""The set-up fit: the best nuisance parameters of every set-up for a fixed robot.

Used by the variable-projection form of LM (each set-up's centre ball is its own
least-squares fit for the current robot), by cross-validation (a held-out set-up is
scored after fitting only its own centre) and by a fit that is not applied (the nominal
model with every set-up fitted).
"""

from __future__ import annotations

import numpy as np

from dbbcal.identification.blocks import AxisBlock
from dbbcal.identification.pose_block import PoseBlock

__all__ = ["fit_local_nuisance", "fit_plan", "fit_stacked", "setup_arrays", "setup_stack"]


def fit_local_nuisance(obs, x_cols, nuisance, free, max_iter: int = 50,
                       tol_mm: float = 1e-12, gtol: float = 1e-10,
                       return_status: bool = False, row_weights: np.ndarray | None = None):
    """Best set-up parameters for fixed robot parameters (Gauss-Newton per set-up).

    Minimises each set-up's residual over its own nuisance parameters whose ``free``
    entry is True (others, and the shared bar offset, stay as given), with the
    positions of the robot ``x_cols`` held fixed, starting from ``nuisance``. Each step
    is the Newton step with the exact Hessian of the set-up's cost when that is
    positive definite, else the Gauss-Newton step, the least-squares solution of the
    set-up's nuisance Jacobian by SVD (a nearly dependent column, such as a centre
    height seen only through a slightly non-planar path, then gives the minimum-norm
    step rather than an overflow); a step is only taken if it lowers that set-up's
    residual norm: it is halved until it does (up to 40 times, then the other step).
    The fit is therefore monotone (to the rounding of the cost, where a predicted
    reduction is too small to be checked on it): no set-up ends with a larger residual
    than it started with. A set-up has converged when its residual
    is orthogonal to its nuisance columns to ``gtol`` (the cosine
    ``||U^T r|| / ||r||``, scale-free; 1e-10 is far above the rounding level of a few
    hundred readings, about 1e-14, and far below any reduction worth a step), when
    that gradient or the residual is at its rounding level, or when the step is below
    ``tol_mm`` (rounding of mm coordinates of size 1e3 is about 1e-13 mm); one that
    stops otherwise (``max_iter`` reached, or no step lowers a residual that is not
    stationary) is reported.

    The set-ups are independent problems of a few unknowns each, so those of one shape
    (number of readings, which centre components are free) take their steps together:
    every SVD, eigendecomposition and product below is one stacked numpy call over the
    group (the same LAPACK/BLAS call per set-up as a loop of single calls would make, so
    the same bits), and the halving of each set-up's step is its own. A set-up leaves the
    group when it has converged or stopped; a fit of one set-up (cross-validation) is a
    group of one.

    ``row_weights`` (m,), optional, multiplies every row's weight: 0 leaves a row out of
    the fit (cross-validation fits a set-up's centre on its training readings only); a
    set-up whose rows all have weight 0 keeps its starting values.

    Returns the new (K,) nuisance vector, and with ``return_status`` also the list of
    ``(set-up name, reason)`` for the set-ups that did not converge.
    """
    free = np.asarray(free, dtype=bool)
    rw = None if row_weights is None else np.asarray(row_weights, dtype=float)
    job = (obs, x_cols, nuisance, free, rw, _fit_plan(obs, free, rw))
    (nu,), failed = fit_stacked([job], max_iter=max_iter, tol_mm=tol_mm, gtol=gtol)
    status = [(obs._setups[k][0], why) for (_, k), why in sorted(failed.items())]
    return (nu, status) if return_status else nu


def fit_stacked(jobs, max_iter: int = 50, tol_mm: float = 1e-12, gtol: float = 1e-10
                ) -> tuple[list[np.ndarray], dict[tuple[int, int], str]]:
    """Several independent set-up fits (:func:`fit_local_nuisance`) at once.

    ``jobs`` lists ``(obs, x_cols, nuisance, free, row_weights, plan)``, each a fit of
    its own model (or the same one) at its own robot parameters, from its own start, with
    its own pattern and its plan (:func:`fit_plan`). The DBB set-ups of every job that
    share a shape and a bar offset take their steps as one group (:func:`_fit_group`:
    each set-up's arithmetic is its own, so every job gets the bits of its fit alone,
    with the Python work of one fit per shape). Returns each job's (K,) nuisance vector
    and ``{(job index, set-up index): reason}`` for the set-ups that did not converge.
    """
    out, shapes = [], {}
    for j, (obs, x_cols, nuisance, free, rw, (direct, groups)) in enumerate(jobs):
        nu = np.array(nuisance, dtype=float)
        out.append(nu)
        if not direct and not groups:
            continue
        p = obs.positions_at(x_cols)
        for k, idx in direct:
            _fit_direct(obs, k, idx, p, nu, free, rw)
        d_l = nu[-1] if obs.bar_offset else 0.0
        for ks, local, (poses, meas, w, bar, rnd), slices in groups:
            c0 = np.array([nu[ns] for ns in slices])
            pb = np.ascontiguousarray(p[:, poses].transpose(1, 0, 2))   # (G, 3, n)
            shapes.setdefault((meas.shape[1], local.tobytes(), float(d_l)), []).append(
                (j, ks, slices, local, pb, meas, w, bar, rnd, c0))
    failed: dict[tuple[int, int], str] = {}
    for (_, _, d_l), parts in shapes.items():
        arrays = [np.concatenate([pt[i] for pt in parts]) if len(parts) > 1 else parts[0][i]
                  for i in range(4, 10)]
        c, why = _fit_group(*arrays, parts[0][3], d_l, max_iter, tol_mm, gtol)
        i = 0
        for j, ks, slices, *_ in parts:
            for k, ns in zip(ks, slices, strict=True):
                out[j][ns] = c[i]
                if why[i]:
                    failed[(j, k)] = why[i]
                i += 1
    return out, failed


def _fit_plan(obs, free: np.ndarray, rw: np.ndarray | None) -> tuple[list, list]:
    """:func:`fit_plan`, the last pattern's plan kept on ``obs`` (cross-validation fits
    every candidate of a fold with one pattern), under the pattern's bytes."""
    key = (free.tobytes(), None if rw is None else rw.tobytes())
    last = obs._setup_cache.get("fit plan")
    if last is not None and last[0] == key:
        return last[1]
    plan = fit_plan(obs, free, rw)
    obs._setup_cache["fit plan"] = (key, plan)
    return plan


def fit_plan(obs, free: np.ndarray, rw: np.ndarray | None) -> tuple[list, list]:
    """What :func:`fit_local_nuisance` fits for the pattern ``free`` and ``rw``, which does
    not depend on the robot: ``(direct, groups)``, the set-ups with a free nuisance and a
    row of positive weight, split into those fitted directly (a pose station, an
    interferometer line: ``[(set-up index, free nuisance indices)]``) and the DBB set-ups
    grouped by shape (number of readings, free components): per group ``(set-up indices,
    free components, :func:`setup_stack` with the weights times ``rw``, nuisance
    slices)``. ``free`` (K,) bool, ``rw`` (m,) float or None."""
    direct, shapes = [], {}
    for k, (_, ns, members) in enumerate(obs._setups):
        idx = np.arange(ns.start, ns.stop)[free[ns]]
        if not idx.size or (rw is not None and not np.any(rw[obs.setup_rows(k)] > 0)):
            continue
        if isinstance(obs.blocks[members[0]], (PoseBlock, AxisBlock)):
            direct.append((k, idx))
        else:
            shape = (setup_arrays(obs, k)[0].size, tuple(idx - ns.start))
            shapes.setdefault(shape, []).append(k)
    groups = []
    for (_, local), ks in shapes.items():
        poses, meas, w, bar, rnd = setup_stack(obs, tuple(ks))
        if rw is not None:
            w = w * np.array([rw[obs.setup_rows(k)] for k in ks])
        groups.append((tuple(ks), np.array(local, dtype=int), (poses, meas, w, bar, rnd),
                       [obs._setups[k][1] for k in ks]))
    return direct, groups


def _fit_direct(obs, k: int, idx: np.ndarray, p: np.ndarray, nu: np.ndarray,
                free: np.ndarray, rw: np.ndarray | None) -> None:
    """Fit set-up ``k``'s nuisance (free indices ``idx``) in ``nu`` in place, directly: a
    pose station (its rigid fit) or an interferometer line (linear in its zero: one exact
    step)."""
    _, ns, members = obs._setups[k]
    b = obs.blocks[members[0]]
    if isinstance(b, PoseBlock):                 # a station: the rigid fit
        pb = p[:, obs.setup_poses(k)]
        samples = None if rw is None else np.flatnonzero(      # x rows = samples
            rw[obs.setup_rows(k)][:b.n_samples] > 0)
        nu[ns] = b.fit_station(pb, nu[ns], free[ns], samples=samples)
        return
    rs = obs.setup_rows(k)                       # an AxisBlock
    pb = p[:, obs.setup_poses(k)]
    gap = obs.measured[rs] - b.direction @ (pb - b.origin_mm[:, None])
    nu[idx] = np.mean(gap) if rw is None else np.average(gap, weights=rw[rs])


def _resid(pb, c, meas, w, bar, d_l):
    """Weighted residuals (G, n), offsets (G, 3, n) and distances (G, n) of G set-ups."""
    d = pb - c[:, :, None]
    r = np.sqrt(np.sum(d * d, axis=1))
    return (meas - (r - bar - d_l)) * w, d, r


def _dots(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products of (G, n) arrays (one BLAS dot per row)."""
    return (a[:, None, :] @ b[:, :, None])[:, 0, 0]


def _mv(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Stacked matrix-vector products (G, i, j) @ (G, j) -> (G, i)."""
    return (a @ v[:, :, None])[:, :, 0]


def _rows_of(x: np.ndarray, idx: np.ndarray, n: int) -> np.ndarray:
    """``x[idx]`` for sorted distinct indices ``idx`` into ``x``'s first axis (of length
    ``n``); ``x`` itself when they are all of them (no copy: the same values, so the same
    bits)."""
    return x if idx.size == n else x[idx]


def _fit_group(pb, meas, w, bar, rnd, c0, local, d_l, max_iter, tol_mm, gtol):
    """The set-up fit of G set-ups of one shape (:func:`fit_local_nuisance`).

    ``pb`` (G, 3, n) tool positions, ``meas``, ``w``, ``bar`` (G, n) readings, weights
    and bar lengths, ``rnd`` (G,) rounding level of each residual norm, ``c0`` (G, 3)
    starting centres, ``local`` the free components. Returns the centres (G, 3) and per
    set-up the reason it stopped unconverged ("" if converged).
    """
    n_set, nl = c0.shape[0], local.size
    eps = np.finfo(float).eps
    c = c0.copy()
    res, d, r = _resid(pb, c, meas, w, bar, d_l)
    cost = _dots(res, res)
    why = [f"not converged in {max_iter} Gauss-Newton iterations"] * n_set
    active = np.arange(n_set)
    diag = np.arange(nl)
    for _ in range(max_iter):
        if active.size == 0:
            break
        a = active
        e_all, u, s, vt, g, gg, stat = _gauss_newton_basis(
            _rows_of(d, a, n_set), _rows_of(r, a, n_set), _rows_of(w, a, n_set),
            _rows_of(res, a, n_set), _rows_of(cost, a, n_set), _rows_of(rnd, a, n_set),
            local, gtol)
        for i in a[stat]:
            why[i] = ""
        if stat.any():
            go = ~stat
            a, e_all, u, s, vt, g, gg = a[go], e_all[go], u[go], s[go], vt[go], g[go], gg[go]
        if a.size == 0:
            active = a
            break
        keep = s > s[:, :1] * nl * eps
        gn = _mv(vt.transpose(0, 2, 1), np.divide(g, s, out=np.zeros_like(g), where=keep))
        # Newton step with the exact Hessian of the set-up's cost, in the basis V
        # of the Jacobian's SVD: diag(s^2) + V^T S V with the second-order term
        # S = -sum_i r_i w_i (I - e_i e_i^T) / ||p_i - c|| (the curvature of the
        # bar length). Gauss-Newton alone drops S and crawls where it dominates:
        # a centre height seen only at second order, where the residual, not the
        # Jacobian, carries the curvature. Used when positive definite.
        e = e_all[:, local, :]                                   # (A, nl, n)
        coef = _rows_of(res, a, n_set) * _rows_of(w, a, n_set) / _rows_of(r, a, n_set)
        sm = ((e * coef[:, None, :]) @ e.transpose(0, 2, 1)
              - coef.sum(axis=1)[:, None, None] * np.eye(nl))
        hv = np.zeros((a.size, nl, nl))
        hv[:, diag, diag] = s * s
        hv = hv + (vt @ sm) @ vt.transpose(0, 2, 1)
        lam, ev = np.linalg.eigh(hv)
        pd = lam[:, 0] > lam[:, -1] * nl * eps
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            newton = _mv(vt.transpose(0, 2, 1),
                         _mv(ev, _mv(ev.transpose(0, 2, 1), s * g) / lam))
        steps = np.stack([newton, gn], axis=1)                   # (A, 2, nl)
        # a reduction the Gauss-Newton step predicts, ||U^T r||^2, below what the
        # cost can resolve (its rounding, 2 ||r|| rnd, times 10) cannot be checked
        # on the cost: then the full step is taken if the cost does not rise by
        # more than that rounding (the problem is linear to that precision)
        slack = 20.0 * np.sqrt(_rows_of(cost, a, n_set)) * _rows_of(rnd, a, n_set)
        state = [c, res, d, r, cost]
        taken = _line_search(state, steps, pd, a, slack, gg, pb, meas, w, bar, local, d_l,
                             tol_mm, gtol, why)
        c, res, d, r, cost = state
        active = a[taken]
    return c, why


def _gauss_newton_basis(d, r, w, res, cost, rnd, local, gtol):
    """The SVD of the active set-ups' nuisance Jacobians and their stationarity:
    ``(e_all (A, 3, n) = d r / d p, U, s, V^T, g = U^T r, ||g||^2, stationary (A,))``."""
    e_all = d / r[:, None, :]
    jb = (-e_all.transpose(0, 2, 1))[:, :, local] * w[:, :, None]    # d pred / d c
    u, s, vt = np.linalg.svd(jb, full_matrices=False)
    g = _mv(u.transpose(0, 2, 1), res)
    # stationary: residual orthogonal to the columns (cosine gtol), or a
    # gradient U^T r at its own rounding level (||U^T dr|| <= ||dr|| ~ rnd;
    # 10 for margin), which includes a residual zero to rounding
    gg = _dots(g, g)
    stat = (np.sqrt(gg) <= gtol * np.sqrt(cost)) | (np.sqrt(gg) <= 10.0 * rnd)
    return e_all, u, s, vt, g, gg, stat


def _line_search(state, steps, pd, a, slack, gg, pb, meas, w, bar, local, d_l, tol_mm,
                 gtol, why) -> np.ndarray:
    """Each active set-up's line search (:func:`_fit_group`): its step halved until it
    lowers the cost (41 tries), then the next step (Newton, then Gauss-Newton). Updates
    ``state`` (the group's ``[c, res, d, r, cost]``) and ``why``; returns (A,) whether
    each set-up took a step and stays in the group."""
    c, res, d, r, cost = state
    n_set = c.shape[0]
    trial = np.where(pd, 0, 1)
    t = np.ones(a.size)
    tries = np.zeros(a.size, dtype=int)
    taken = np.zeros(a.size, dtype=bool)
    searching = np.arange(a.size)
    while searching.size:
        j = searching
        aj = _rows_of(a, j, a.size)
        step = steps[j, trial[j]]
        c_try = _rows_of(c, aj, n_set).copy()
        c_try[:, local] += t[j, None] * step
        res_t, d_t, r_t = _resid(_rows_of(pb, aj, n_set), c_try, _rows_of(meas, aj, n_set),
                                 _rows_of(w, aj, n_set), _rows_of(bar, aj, n_set), d_l)
        cost_t = _dots(res_t, res_t)
        cost_j = _rows_of(cost, aj, n_set)
        ok = (cost_t < cost_j) | ((t[j] == 1.0) & (gg[j] <= slack[j])
                                  & (cost_t <= cost_j + slack[j]))
        if ok.any():
            jo, sel = j[ok], aj[ok]
            if sel.size == n_set:            # the whole group moves: its new arrays
                state[:] = c_try, res_t, d_t, r_t, cost_t
                c, res, d, r, cost = state
            else:
                c[sel], res[sel], d[sel], r[sel], cost[sel] = (
                    c_try[ok], res_t[ok], d_t[ok], r_t[ok], cost_t[ok])
            taken[jo] = True
            small = np.abs(t[jo, None] * step[ok]).max(axis=1) < tol_mm
            for i in sel[small]:
                why[i] = ""
            taken[jo[small]] = False                             # converged: leaves
        jn = j[~ok]
        t[jn] *= 0.5
        tries[jn] += 1
        nxt = jn[tries[jn] == 41]
        trial[nxt] += 1
        t[nxt] = 1.0
        tries[nxt] = 0
        out = nxt[trial[nxt] > 1]
        for i in out:
            cosine = float(np.sqrt(gg[i] / cost[a[i]]))
            why[a[i]] = f"no step lowers the residual (cosine {cosine:.3g} > gtol {gtol:g})"
        searching = jn[trial[jn] <= 1]
    return taken


def setup_arrays(obs, k: int) -> tuple[np.ndarray, ...]:
    """Set-up ``k``'s constant arrays for the set-up fit (kept on ``obs``):
    ``(poses, measured, weights, bar lengths (mm), rnd)`` with ``rnd`` the rounding
    level of its residual norm, eps times the norm of the readings' terms
    ``(|measured| + L) w``."""
    got = obs._setup_cache.get(k)
    if got is None:
        members = obs._setups[k][2]
        rs = obs.setup_rows(k)
        meas, w = obs.measured[rs], obs.weights[rs]
        bar = np.concatenate([np.full(obs.blocks[i].n_rows,
                                      getattr(obs.blocks[i], "bar_length_mm", 0.0))
                              for i in members])
        rnd = np.finfo(float).eps * float(np.linalg.norm((np.abs(meas) + bar) * w))
        got = (obs.setup_poses(k), meas, w, bar, rnd)
        obs._setup_cache[k] = got
    return got


def setup_stack(obs, ks: tuple[int, ...]) -> tuple[np.ndarray, ...]:
    """:func:`setup_arrays` of set-ups ``ks`` of one size stacked: poses, measured,
    weights, bar lengths (G, n) and rnd (G,) (kept on ``obs``)."""
    got = obs._setup_cache.get(ks)
    if got is None:
        parts = [setup_arrays(obs, k) for k in ks]
        got = tuple(np.array([pt[i] for pt in parts]) for i in range(5))
        obs._setup_cache[ks] = got
    return got
