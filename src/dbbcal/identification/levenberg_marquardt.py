"""The Levenberg-Marquardt solver of :func:`dbbcal.identification.identify.identify`.

``identify(obs, method="lm")`` runs it over the identifiable parameters of the analysis
at the nominal model plus the identifiable nuisance parameters (``rule="columns"``; every
other parameter is held at its nominal value and reported as such), or over the leading
combinations of the default rule (:mod:`dbbcal.identification.default_fit`). ``loss`` (a robust
loss such as ``"soft_l1"``, ``"huber"``) and ``bounds`` select the ``trf`` method.

The robot parameters move as ``x = x0 + B z`` with ``B`` (P, k) either a column selection
(the parameters the identifiability analysis calls identifiable) or the physical map of
the leading combinations (:mod:`dbbcal.identification.combinations`); ``z`` (k,) and the
fitted nuisance are the variables. Without a robust loss and bounds MINPACK's ``lm`` runs
on the variable-projection form (each set-up's nuisance is its own least-squares fit for
the current robot, Kaufman's projected Jacobian), otherwise ``trf`` on the full problem.

Stopping: ``xtol = 1e-12`` (relative step, parameters to 12 digits) and ``ftol = 1e-12``:
a step that changes the sum of squares by less than 1e-12 of itself (the residual norm by
5e-13) means the residual no longer changes. Near a minimum the relative reduction of a
step is about the squared cosine between residual and Jacobian, so 1e-12 stops at a
cosine of about 1e-6, the stationarity test of the caller (1e-10 stopped short of it on a
noisy campaign: cosine 1.6e-6); ``gtol = 1e-15`` (MINPACK's own gradient test is left to
that check).
"""

from __future__ import annotations

import numpy as np
from scipy import optimize

from dbbcal.errors import ComputationError, InputError

__all__ = ["FTOL", "XTOL", "column_bounds", "project_off_setups", "solve_lm"]

XTOL = 1e-12
FTOL = 1e-12


def solve_lm(obs, x0, n0, basis, fit_n, records, *, record_cls, rms, sel=None,
             loss="linear", f_scale=1.0, lohi=None, max_nfev=None, progress=None,
             prior=None):
    """Minimise the weighted residual over ``z`` (and the fitted nuisance ``fit_n``).

    Parameters
    ----------
    basis:
        (P, k) physical map ``x = x0 + basis z``.
    sel:
        Optional column indices when ``basis`` is a column selection (faster Jacobians).
    records:
        List the iteration records are appended to (``record_cls`` instances).
    lohi:
        Optional (lo, hi) bounds on ``[z, nuisance]`` (only with a column selection).
    prior:
        Optional :class:`~dbbcal.identification.priors.PriorRows`: the model is then
        ``x = x0 + prior.offset + basis z`` and the prior rows are appended to the
        residual (MAP); ``last_jac`` keeps the data rows only.

    Returns
    -------
    (x, nuisance, converged, message, last_jac, use_trf): ``last_jac`` holds the residual
    and Jacobians of the last evaluation (``x, nu, r, jk (m, k), jn``).
    """
    nk = basis.shape[1]
    fit_n = np.asarray(fit_n, dtype=int)
    fit = _Evaluations(obs, x0, basis, sel, prior, records, record_cls, rms, progress,
                       nk + fit_n.size)
    z0 = np.concatenate([np.zeros(nk), n0[fit_n]])
    lo, hi = lohi if lohi is not None else (np.full(z0.size, -np.inf),
                                            np.full(z0.size, np.inf))
    use_trf = loss != "linear" or bool(np.isfinite(lo).any() or np.isfinite(hi).any())
    groups, glob = obs.nuisance_groups()
    free = np.zeros(n0.size, bool)
    free[fit_n] = True
    varpro = not use_trf and fit_n.size > 0 and not np.any(free[glob])
    kw = dict(x_scale="jac", ftol=FTOL, xtol=XTOL, gtol=1e-15)
    if max_nfev is not None:
        kw["max_nfev"] = max_nfev
    inner_failed: list[tuple[str, str]] = []
    if nk == 0:
        # nothing kinematic to fit: the set-up fit alone
        x = fit.start.copy()
        nu, inner_failed = obs.fit_local_nuisance(x, n0, free, return_status=True)
        converged = not inner_failed
        message = "no kinematic combination fitted (nominal model); set-ups fitted"
        return x, nu, converged, _with_inner(message, inner_failed), fit.last_jac, False
    if varpro:
        sol, x, nuis, inner_failed = _solve_projected(fit, n0, free, groups, kw)
    else:
        sol, x, nuis = _solve_full(fit, z0, n0, fit_n, (lo, hi), kw, use_trf=use_trf,
                                   loss=loss, f_scale=f_scale)
    if sol.status < 0:
        raise ComputationError(f"Levenberg-Marquardt failed: {sol.message}")
    converged = bool(sol.status > 0) and not inner_failed
    return (x, nuis, converged, _with_inner(str(sol.message), inner_failed), fit.last_jac,
            use_trf)


class _Evaluations:
    """What every residual and Jacobian evaluation of one :func:`solve_lm` fit shares.

    The model map ``x = start + basis z`` (``start`` = x0, plus the prior's offset), the
    prior rows, the iteration records and ``last_jac`` (the data rows of the last Jacobian
    evaluation: ``x, nu, r, jk (m, k), jn``); ``n_variables`` = k + fitted nuisance.
    """

    def __init__(self, obs, x0, basis, sel, prior, records, record_cls, rms, progress,
                 n_variables: int):
        self.obs, self.basis, self.sel, self.prior = obs, basis, sel, prior
        self.records, self.record_cls, self.rms = records, record_cls, rms
        self.progress, self.n_variables = progress, n_variables
        self.last_jac: dict[str, np.ndarray] = {}
        self.start = x0 if prior is None else x0 + prior.offset
        self.jp = None if prior is None else prior.jacobian(basis)

    def to_x(self, zk: np.ndarray) -> np.ndarray:
        """Robot parameters (P,) (mm, rad) at the combination values ``zk`` (k,)."""
        return self.start + self.basis @ zk

    def with_prior(self, r: np.ndarray, x: np.ndarray) -> np.ndarray:
        """The weighted residual ``r`` (m,) with the prior rows appended (if any)."""
        return r if self.prior is None else np.concatenate([r, self.prior.residual(x)])

    def jac_with_prior(self, a: np.ndarray) -> np.ndarray:
        """The Jacobian ``a`` (m, n) with the prior rows' Jacobian appended (if any)."""
        jp = self.jp
        return a if self.prior is None else np.vstack([a, np.hstack(
            [jp, np.zeros((jp.shape[0], a.shape[1] - jp.shape[1]))])])

    def jk_of(self, x: np.ndarray, nu: np.ndarray):
        """(r (m,), jk (m, k) in the basis' variables, jn (m, K)) at ``x``, ``nu``."""
        if self.sel is not None:
            r, jk, jn = self.obs.jacobians(x, nu, subset=self.sel)
        else:
            r, jk, jn = self.obs.jacobians(x, nu)
            jk = jk @ self.basis
        return r, jk, jn

    def note(self, r: np.ndarray, text: str) -> None:
        """Append an iteration record for the residual ``r`` (and report progress)."""
        records = self.records
        records.append(self.record_cls(len(records) + 1, True, text,
                                       float(np.linalg.norm(r)), float("nan"), float("nan"),
                                       self.n_variables, 1.0, self.rms(r / self.obs.weights)))
        if self.progress:
            self.progress(f"LM iteration {len(records)}: ||r|| "
                          f"{records[-1].residual_norm:.6g}", len(records), None)


def _solve_projected(fit: _Evaluations, n0: np.ndarray, free: np.ndarray, groups, kw: dict):
    """MINPACK ``lm`` on the variable-projection form, then the Gauss-Newton polish.

    Every inner fit (each set-up's free nuisance, ``free`` (K,) bool) starts from ``n0``,
    so the reduced residual is a function of z (k,) alone and LM's acceptance test means
    what it says; each inner fit is monotone, so the value at z = 0 is at most "before"
    (docs/method.md). Returns (scipy result, x (P,), nuisance (K,), failed inner fits).
    """
    obs = fit.obs
    cache: dict[str, object] = {"z": None}

    def inner(z):
        if cache["z"] is not None and np.array_equal(cache["z"], z):
            return cache["x"], cache["nu"]
        x = fit.to_x(z)
        nu, failed = obs.fit_local_nuisance(x, n0, free, return_status=True)
        cache.update(z=np.array(z), x=x, nu=nu, failed=failed)
        return x, nu

    def fun_vp(z):
        x, nu = inner(z)
        return fit.with_prior(obs.residuals(x, nu), x)

    def jac_vp(z, record=True):
        x, nu = inner(z)
        fit.last_jac.clear()        # the last Jacobians are not alive beside the new ones
        r, jk, jn = fit.jk_of(x, nu)
        fit.last_jac.update(x=x, nu=nu, r=r, jk=jk, jn=jn)
        a = project_off_setups(-jk, jn, groups, free)
        if record:
            fit.note(r, "LM outer iteration (Jacobian evaluation, set-up parameters "
                        "eliminated)")
        return fit.jac_with_prior(a)

    sol = optimize.least_squares(fun_vp, np.zeros(fit.basis.shape[1]), jac=jac_vp,
                                 method="lm", **kw)
    z = np.array(sol.x)
    if sol.status > 0:
        z = _polish_gauss_newton(z, fun_vp, lambda zz: jac_vp(zz, record=False), fit.note)
    x, nuis = inner(z)
    return sol, x, nuis, list(cache["failed"])


def _polish_gauss_newton(z: np.ndarray, fun, jac, note) -> np.ndarray:
    """At most 3 Gauss-Newton steps on the reduced problem, each kept only if it lowers
    the residual, and only in the tail (largest scaled gradient cosine in (1e-9, 1e-4]).

    LM's scaled trust region shortens steps along weak directions, so it can stop (ftol)
    with their gradient at ~1e-6 of the residual; a step by least squares (SVD) takes them
    home. ``z`` (k,); ``fun(z)`` the residual, ``jac(z)`` its Jacobian. Returns the new z.
    """
    r_z = fun(z)
    for _ in range(3):
        a = jac(z)
        g = a.T @ r_z
        an = np.linalg.norm(a, axis=0)
        an[an == 0] = 1.0
        nr = float(np.linalg.norm(r_z))
        cos = float(np.abs(g / an).max()) / nr if nr > 0.0 else 0.0
        # only the tail: stationary already (<= 1e-9), or LM stopped far from a
        # minimum (> 1e-4), which is reported, not repaired
        if not 1e-9 < cos <= 1e-4:
            break
        dz = -np.linalg.lstsq(a, r_z, rcond=None)[0]
        r_t = fun(z + dz)
        if not float(r_t @ r_t) < float(r_z @ r_z):
            break
        z, r_z = z + dz, r_t
        note(r_z, "Gauss-Newton polish step (set-up parameters eliminated)")
    return z


def _solve_full(fit: _Evaluations, z0: np.ndarray, n0: np.ndarray, fit_n: np.ndarray,
                bounds, kw: dict, *, use_trf: bool, loss: str, f_scale: float):
    """``lm`` (or ``trf`` with a robust loss or bounds) on the full problem: variables
    ``[z (k,), nuisance[fit_n]]`` from ``z0``. Returns (scipy result, x (P,), nuisance (K,))."""
    nk = fit.basis.shape[1]

    def unpack(z):
        nu = n0.copy()
        nu[fit_n] = z[nk:]
        return fit.to_x(z[:nk]), nu

    def fun(z):
        x, nu = unpack(z)
        return fit.with_prior(fit.obs.residuals(x, nu), x)

    def jac(z):
        x, nu = unpack(z)
        r, jk, jn = fit.jk_of(x, nu)
        fit.note(r, "LM outer iteration (Jacobian evaluation)")
        return fit.jac_with_prior(-np.hstack([jk, jn[:, fit_n]]))

    if use_trf:
        sol = optimize.least_squares(fun, z0, jac=jac, method="trf", loss=loss,
                                     f_scale=f_scale, bounds=bounds, **kw)
    else:
        sol = optimize.least_squares(fun, z0, jac=jac, method="lm", **kw)
    x, nuis = unpack(sol.x)
    return sol, x, nuis


def project_off_setups(a: np.ndarray, jn: np.ndarray, groups, free: np.ndarray,
                       extra: np.ndarray | None = None) -> np.ndarray:
    """``a`` (m, k) with every set-up's rows projected off that set-up's free nuisance
    columns, in place: ``a[rows] -= Q Q^T a[rows]`` with ``Q`` from the QR of
    ``jn[rows][:, free columns]`` (``groups`` from ``obs.nuisance_groups()``). The set-ups
    with the same number of rows and of free columns are stacked: one QR and one product
    per group (the same LAPACK/BLAS call per set-up as one at a time). ``extra`` (m,), if
    given, is projected likewise (in place). Returns ``a``."""
    stacks: dict[tuple[int, int], list] = {}
    for rows, cols in groups:
        c = cols[free[cols]]
        if c.size:
            idx = np.arange(rows.start, rows.stop) if isinstance(rows, slice) else rows
            stacks.setdefault((idx.size, c.size), []).append((idx, c))
    for members in stacks.values():
        idx = np.stack([i for i, _ in members])                         # (S, n)
        cols = np.stack([c for _, c in members])                        # (S, kc)
        q, _ = np.linalg.qr(jn[idx[:, :, None], cols[:, None, :]])      # (S, n, kc)
        qt = q.transpose(0, 2, 1)
        blk = a[idx]                                                    # (S, n, k)
        a[idx] = blk - q @ (qt @ blk)
        if extra is not None:
            e = extra[idx][:, :, None]
            extra[idx] = (e - q @ (qt @ e))[:, :, 0]
    return a


def column_bounds(bounds, param_names, identifiable, x0, fit_k, n_nuisance: int
                  ) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)`` bounds on ``[z, nuisance]`` of a column-selection fit from
    ``{param name: (low, high)}`` (mm, rad; bounds of parameters not fitted are ignored).

    Raises InputError for an unknown name, or bounds that do not contain the nominal.
    """
    nz = len(fit_k) + n_nuisance
    lo, hi = np.full(nz, -np.inf), np.full(nz, np.inf)
    for name, (a, b) in bounds.items():
        if name not in param_names:
            raise InputError(f"bounds: unknown parameter {name!r}; known: "
                             f"{', '.join(param_names)}.")
        if name in identifiable:
            k = identifiable.index(name)
            v0 = x0[fit_k[k]]
            if not float(a) < float(b) or not float(a) <= v0 <= float(b):
                raise InputError(f"bounds for {name}: ({a}, {b}) must satisfy low < "
                                 f"high and contain the nominal value {v0!r}.")
            lo[k], hi[k] = float(a) - v0, float(b) - v0
    return lo, hi


def _with_inner(message: str, inner_failed) -> str:
    if not inner_failed:
        return message
    names = ", ".join(n for n, _ in inner_failed[:5])
    more = f" and {len(inner_failed) - 5} more" if len(inner_failed) > 5 else ""
    return (f"{message}; the set-up fit did not converge at the solution for {names}{more} "
            f"({inner_failed[0][1]})")
