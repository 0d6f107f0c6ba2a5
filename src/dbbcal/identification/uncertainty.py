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
Pose data are clustered by pose (the points of one pose share its joint errors; the poses
are independent): :func:`~dbbcal.identification.pose_clusters.clusters`.

It treats what the model cannot explain as set-up-to-set-up scatter: on the virtual cell
it is dominated by the deterministic misfit (lost motion, compliance, gear ripple), the
same in every
repeated measurement, so it is not the scatter of the estimate over repeated
measurements (measured: 6-19 um against a true scatter of 0.04-0.07 um, docs/method.md
section 4.1). That scatter, the **random error**, is :func:`combination_std_random`:
the reading noise propagated through the fit, measured from repeated circles where the
campaign has them. Neither covers a deterministic effect (gravity compliance acting
through the true model), which biases the effective combinations the same way in every
draw (docs/method.md gives the bias measured on the virtual cell).
"""

from __future__ import annotations

import numpy as np

from dbbcal.identification.blocks import DbbBlock
from dbbcal.identification.noise import autocorrelation_time, difference_noise_mm, repeat_noise
from dbbcal.identification.pose_clusters import clusters as reading_clusters

__all__ = ["RANDOM_SOURCE_REPEATS", "RANDOM_SOURCE_SUCCESSIVE", "cluster_covariance",
           "combination_std_random"]

RANDOM_SOURCE_REPEATS = "repeats"
RANDOM_SOURCE_SUCCESSIVE = "successive-differences"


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
        clusters = reading_clusters(obs)
        meat = np.zeros((k, k))
        for _, rows in clusters:
            sc = a[rows].T @ r[rows]
            meat += np.outer(sc, sc)
        g = len(clusters)
        if g > 1:
            c = g / (g - 1.0) * (m - 1.0) / max(m - k, 1)
            cz = c * bread @ meat @ bread
        else:                        # one cluster: the cluster-robust estimate is undefined
            cz = np.full((k, k), np.inf)
    for rows, c, q, rr in facts:
        e = r[rows]
        n = e.size
        dof = max(n - c.size, 1)
        tau = autocorrelation_time(e)
        s2 = float(e @ e) / dof * tau
        rinv = np.linalg.inv(rr)
        cov = s2 * rinv @ rinv.T
        if k and np.all(np.isfinite(cz)):
            gm = np.linalg.solve(rr, q.T @ jk_fit[rows])
            cov = cov + gm @ cz @ gm.T
        elif k:
            cov = np.full_like(cov, np.inf)
        var_n[c] = np.diag(cov)
    return cz, var_n


def combination_std_random(basis, obs, residual_mm: np.ndarray) -> tuple[np.ndarray, dict]:
    """(r,) random standard errors (mm-equivalent) of the combinations of ``basis``
    (:class:`~dbbcal.identification.combinations.CombinationBasis`), and what they rest on
    (``{"source", "note", "repeats"}``, the ``results.json`` ``trust.random_error``).

    The random error is the scatter of an estimate over repeated measurements of the same
    cell (same robot, same effects, same set-ups): white reading noise ``sigma`` per
    circle propagated through the fit, ``sqrt(sum_j sigma_j^2 u_ij^2) / s_i``. It covers
    the *effective* combination (the noise-free limit of the pipeline on the same cell),
    not the geometric truth. ``sigma`` comes from

    * ``"repeats"``: where the campaign runs circles twice
      (:func:`~dbbcal.identification.noise.repeat_noise`), the set-up's measured noise, else
      the campaign's pooled one: what repeats with the pose cancels in the difference of
      the runs, so this is the random part alone;
    * ``"successive-differences"`` otherwise: per circle, the successive-difference noise
      of the post-fit residual (:func:`~dbbcal.identification.noise.difference_noise_mm`).
      One pass cannot tell a reading-to-reading roughness that repeats with the pose
      (lost-motion steps at joint reversals, gear ripple sampled coarsely) from noise,
      so this is an **upper bound** of the random error (measured: 50-80 times it on the
      virtual cell, docs/method.md section 4.1). Higher-order and robust differences
      were measured as alternatives (``benchmarks/one_pass_noise.py``): within 6-25 % of
      the truth at 360-720 readings per circle, 14-39 times it at 36-180 (an aliased
      gear ripple), with nothing in one pass to tell which, so none replaces it.
    """
    rep = repeat_noise(obs)
    setup_of = obs.setup_of_block()
    var = np.zeros(basis.rank)
    w = obs.weights
    for b, rs in zip(obs.blocks, obs._row_slices, strict=True):
        n = b.n_samples
        nc = (rs.stop - rs.start) // n
        for j in range(nc):
            sl = slice(rs.start + j * n, rs.start + (j + 1) * n)
            if rep is not None and isinstance(b, DbbBlock):
                sig = rep.for_setup(setup_of[b.name])
            else:
                sig = difference_noise_mm(residual_mm[sl])
            var += sig * sig * np.sum((basis.u[sl] * w[sl, None]) ** 2, axis=0)
    if rep is not None:
        info = {"source": RANDOM_SOURCE_REPEATS,
                "note": "combinations[].std_mm is the random error: the reading noise "
                        "measured from repeated circles, propagated through the fit; it "
                        "covers the effective combinations (the noise-free limit on this "
                        "cell), not the geometric truth; std_cluster_mm adds what the model "
                        "cannot explain, set-ups as clusters",
                "repeats": rep.to_json_dict()}
    else:
        info = {"source": RANDOM_SOURCE_SUCCESSIVE,
                "note": "combinations[].std_mm is an upper bound of the random error: "
                        "without repeated circles one pass cannot tell a reading-to-reading "
                        "roughness that repeats with the pose (lost motion at joint "
                        "reversals, gear ripple) "
                        "from noise, so it is counted as noise; run circles twice to measure "
                        "the noise; std_cluster_mm adds what the model cannot explain, "
                        "set-ups as clusters",
                "repeats": None}
    return np.sqrt(var) / basis.s, info
