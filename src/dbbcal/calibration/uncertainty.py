"""Standard errors that hold with correlated residuals: set-ups as clusters.

Residuals along a circle are correlated (what the geometric model cannot explain is
smooth in the bar angle), so ``s^2 (J^T J)^-1`` with 10,000 readings treated as
independent understates the uncertainty by the square root of the autocorrelation time.
The set-ups are independent of each other (each is its own placement of the centre ball,
run at another place of the workspace), so the cluster-robust ("sandwich") covariance with
one cluster per set-up holds whatever the correlation within a set-up:

``C = c (A^T A)^+ [sum_g A_g^T r_g r_g^T A_g] (A^T A)^+``,  ``c = G/(G-1) (m-1)/(m-k)``

with ``A`` the Jacobian of the fitted combinations projected, set-up by set-up, off the
set-up's fitted centre-ball columns, ``A_g, r_g`` its rows and residuals on set-up g, G
the number of set-ups, m readings and k fitted combinations (the usual small-sample
factor). With few set-ups (G close to k) it is itself uncertain; the report states G.

It covers random errors only: a deterministic effect (gravity compliance acting through
the true model) biases the effective combinations the same way in every draw, and no
covariance covers that (docs/method.md gives the bias measured on the virtual cell).
"""

from __future__ import annotations

import numpy as np

__all__ = ["cluster_covariance"]


def cluster_covariance(obs, jk_fit: np.ndarray, jn: np.ndarray, fit_set: np.ndarray,
                       r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cluster-robust covariance of the fitted combinations and the nuisance variances.

    ``jk_fit`` (m, k) the weighted Jacobian of the fitted combinations, ``jn`` (m, K) of
    the nuisance, ``fit_set`` (K,) the fitted nuisance, ``r`` (m,) the weighted residual at
    the solution. Returns ``(C (k, k), nuisance variances (K,), NaN where not fitted)``;
    a set-up's centre variance is its own residual variance times its autocorrelation time
    (the readings are not independent) through its QR factors, plus the part the
    kinematic uncertainty moves it by.
    """
    from dbbcal.calibration.combinations import _setup_rows
    from dbbcal.calibration.noise import autocorrelation_time

    m, k = jk_fit.shape
    groups, _ = obs.nuisance_groups()
    a = jk_fit.copy()
    facts = []
    for rows, cols in groups:
        c = cols[fit_set[cols]]
        if c.size:
            q, rr = np.linalg.qr(jn[rows][:, c])
            a[rows] -= q @ (q.T @ a[rows])
            facts.append((rows, c, q, rr))
    var_n = np.full(jn.shape[1], np.nan)
    if k == 0:
        cz = np.zeros((0, 0))
    else:
        _, s, vt = np.linalg.svd(a, full_matrices=False)
        keep = s > max(m, k) * np.finfo(float).eps * s[0]
        bread = (vt[keep].T / s[keep] ** 2) @ vt[keep]
        clusters = _setup_rows(obs)
        meat = np.zeros((k, k))
        for _, rows in clusters:
            sc = a[rows].T @ r[rows]
            meat += np.outer(sc, sc)
        g = len(clusters)
        c = (g / (g - 1.0) if g > 1 else np.inf) * (m - 1.0) / max(m - k, 1)
        cz = c * bread @ meat @ bread
    for rows, c, q, rr in facts:
        e = r[rows]
        n = e.size
        dof = max(n - c.size, 1)
        tau = autocorrelation_time(e)
        s2 = float(e @ e) / dof * tau
        rinv = np.linalg.inv(rr)
        cov = s2 * rinv @ rinv.T
        if k:
            gm = np.linalg.solve(rr, q.T @ jk_fit[rows])
            cov = cov + gm @ cz @ gm.T
        var_n[c] = np.diag(cov)
    return cz, var_n
