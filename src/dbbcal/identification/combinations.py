"""The identified combinations: what the default fit adjusts, and how much of it.

A DBB campaign determines combinations of parameters, not parameters (``alpha3`` and
``alpha4`` act together, ``alpha1`` acts as ``200 mm * d3``, ...). The default fit
therefore works in the basis of those combinations instead of on a subset of parameters
picked by QR pivoting (which flips between members of a related group on rounding-level
differences, e.g. the same data read from memory or from a CSV):

1. the kinematic Jacobian at the nominal model is scaled (angles times ``L_c``, so every
   coordinate is mm of tool displacement at the arm's reach) and projected, set-up by
   set-up, off the span of the set-up's fitted centre-ball columns (what a centre shift
   explains is no evidence about the robot): ``A_p = U S V^T``;
2. combination i is the scaled direction ``v_i`` with singular value ``s_i``; the model
   fitted with the leading k combinations is ``x = x0 + D V_k z`` (D the scaling, 1 for
   lengths and 1/L_c for angles, so ``z`` is mm of tool displacement at L_c):
   the parameters move only along the k best-determined directions and not at all along
   the others, i.e. the free part is fixed by the **minimum L_c-scaled norm** (a stated
   metric, continuous in the data, not a pivoting choice);
3. the standard error of combination i is ``sqrt(sum_g sigma_g^2 ||U_ig||^2) / s_i`` with
   ``U_ig`` the rows of ``u_i`` on set-up g and ``sigma_g`` its effective noise
   (:mod:`dbbcal.identification.noise`: post-fit residual, autocorrelation along the circle,
   floored at the bar's specification);
4. the candidates are nested: k = 0 (nominal), 1, ..., r (the structural rank), the
   combinations ordered by their standard error at the noise of the data and labelled
   by whether it is below the tolerance :data:`DEFAULT_MAX_STD_MM`; cross-validation
   picks among them (:mod:`dbbcal.identification.selection`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbbcal.identification.blocks import DbbBlock
from dbbcal.identification.noise import bar_spec_mm, positive_autocovariance, repeat_noise
from dbbcal.identification.pose_block import PoseBlock
from dbbcal.reprs import compact_repr

__all__ = ["DEFAULT_MAX_STD_MM", "CombinationBasis", "combination_basis",
           "combination_std", "full_rank_residual"]

DEFAULT_MAX_STD_MM = 0.050
"""Largest standard error (mm of tool displacement at the arm's reach L_c) of a combination
the default fit adjusts: 50 um, a quarter of the geometric errors an industrial arm
typically has (0.1-0.3 mm; the virtual cell draws 0.2 mm): a combination determined worse
than that would move the model by about as much as it corrects. The bar's accuracy
(0.7 um + 0.3 % of the reading) is the floor of the noise, not the tolerance: on real
cells the standard errors are dominated by what the geometric model cannot explain
(compliance, gear ripple: tens of um, correlated along each circle). Measured on the
virtual cell (seed 1, 60 readings per circle): 7 combinations pass at the bar's
specification, 3 at the noise of the data, and the held-out error is 147 um nominal,
82 um with 1, 70 um with 3, 68 um with 6 combinations (docs/method.md).

It is not derived from the bar's accuracy: the derivation examined (a combination's
standard error propagated to the non-rigid tool displacement over the calibrated poses,
or to a verification reading, below the accuracy) gives 3-9 um for every leading
combination of the example and of 8 virtual-cell campaigns, 3-7 times the accuracy, so it
fits nothing where cross-validation halves the held-out error, and it cannot rank the
combinations (docs/method.md section 4.1, ``benchmarks/tolerance.py``)."""


@dataclass
class CombinationBasis:
    """The scaled SVD of the projected kinematic Jacobian at the nominal model.

    Attributes
    ----------
    scale:
        (P,) column scale (1 for lengths, 1/L_c for angles): a parameter change dx is
        ``dx / scale`` mm-equivalent.
    s:
        (r,) singular values above the rank tolerance (mm of reading per mm-equivalent).
    v:
        (P, r) scaled directions (columns unit).
    u:
        (m, r) the corresponding unit reading patterns (weighted rows).
    length_scale_mm:
        L_c.
    """

    __repr__ = compact_repr

    scale: np.ndarray
    s: np.ndarray
    v: np.ndarray
    u: np.ndarray
    length_scale_mm: float

    @property
    def rank(self) -> int:
        return int(self.s.size)

    def physical(self, k: int) -> np.ndarray:
        """(P, k) map from the first k combination coordinates (mm-equivalent) to the
        physical parameter changes (mm, rad)."""
        return self.v[:, :k] * self.scale[:, None]

    def embedded(self, rows: np.ndarray, scale: np.ndarray) -> CombinationBasis:
        """The basis of a subset of the considered parameters (``rows`` of them) in the
        space of all of them: zero loadings on the others, ``scale`` (P,) their column
        scale."""
        v = np.zeros((scale.size, self.rank))
        v[np.asarray(rows, int)] = self.v
        return CombinationBasis(scale=np.asarray(scale, float), s=self.s, v=v, u=self.u,
                                length_scale_mm=self.length_scale_mm)

    def permuted(self, order: np.ndarray) -> CombinationBasis:
        """The same combinations in another order (``order`` (r,) indices)."""
        o = np.asarray(order, int)
        return CombinationBasis(scale=self.scale, s=self.s[o], v=self.v[:, o], u=self.u[:, o],
                                length_scale_mm=self.length_scale_mm)

    def loadings(self, i: int, names, tol: float = 1e-3) -> dict[str, float]:
        """Combination i in parameter names: ``{name: physical change per mm-equivalent}``
        for the parameters whose scaled loading exceeds ``tol`` of the largest."""
        vi = self.v[:, i]
        sign = 1.0 if vi[np.argmax(np.abs(vi))] > 0 else -1.0
        big = np.abs(vi) > tol * np.abs(vi).max()
        return {n: float(sign * vi[j] * self.scale[j]) for j, n in enumerate(names) if big[j]}


def combination_basis(jk: np.ndarray, jn: np.ndarray, groups, fit_n: np.ndarray,
                      scale: np.ndarray, rtol: float, length_scale_mm: float
                      ) -> CombinationBasis:
    """The basis of :class:`CombinationBasis` from the weighted Jacobians.

    ``jk`` (m, P) and ``jn`` (m, K) as ``ObservationModel.jacobians`` returns; ``groups``
    the set-up structure (``nuisance_groups()[0]``); ``fit_n`` the fitted nuisance
    indices; a singular value is kept when above ``rtol`` times the largest.
    """
    a = jk * scale
    fit = np.zeros(jn.shape[1], bool)
    fit[np.asarray(fit_n, dtype=int)] = True
    for rows, cols in groups:
        c = cols[fit[cols]]
        if c.size:
            q, _ = np.linalg.qr(jn[rows][:, c])
            a[rows] -= q @ (q.T @ a[rows])
    u, s, vt = np.linalg.svd(a, full_matrices=False)
    r = int(np.sum(s > rtol * s[0])) if s.size and s[0] > 0 else 0
    v = vt[:r].T.copy()
    # a deterministic sign: the largest loading of every direction positive
    for i in range(r):
        if v[np.argmax(np.abs(v[:, i])), i] < 0:
            v[:, i] *= -1.0
            u[:, i] *= -1.0
    return CombinationBasis(scale=np.asarray(scale, float), s=s[:r].copy(), v=v,
                            u=u[:, :r].copy(), length_scale_mm=float(length_scale_mm))


def combination_std(basis: CombinationBasis, obs, sigma_by_setup: dict[str, float]
                    ) -> np.ndarray:
    """(r,) standard errors (mm-equivalent) of the combinations for per-set-up effective
    noise ``{set-up or block name: sigma (mm)}`` (rows are weighted by 1/sigma_mm of their
    block, so the noise is weighted alike)."""
    var = np.zeros(basis.rank)
    w = obs.weights
    for name, rows in _setup_rows(obs):
        sig = sigma_by_setup[name] * w[rows]
        var += np.sum((basis.u[rows] * sig[:, None]) ** 2, axis=0)
    return np.sqrt(var) / basis.s


def _setup_rows(obs):
    """(name, rows) of every set-up with nuisance, then every other block."""
    out = []
    seen: set[int] = set()
    for k, (name, _, members) in enumerate(obs._setups):
        out.append((name, obs.setup_rows(k)))
        seen.update(members)
    for i, b in enumerate(obs.blocks):
        if i not in seen:
            out.append((b.name, obs._row_slices[i]))
    return out


def full_rank_residual(basis: CombinationBasis, obs, residual_mm: np.ndarray
                       ) -> np.ndarray:
    """(m,) the residual (mm) of the largest candidate, every combination of ``basis``
    fitted (linearised: the weighted residual projected off ``basis.u``), with the
    small-sample factor ``sqrt(m / (m - r))`` (r the combinations; the set-ups' nuisance
    is already projected off both).

    The standard errors that order and label the candidates are computed from it, not
    from the residual of a smaller fit: a combination not fitted leaves its own signal in
    the residual, and the residual's projection on its pattern then inflates its own
    standard error (the omitted signal counts as noise), which orders the combinations
    the data most support last. The residual of the unrestricted model is the standard
    estimate of the error in nested selection (the denominator of the F test, the sigma
    of Mallows' C_p); the factor is the usual degrees-of-freedom correction of the
    sandwich (HC1)."""
    w = obs.weights
    ew = residual_mm * w
    ew = ew - basis.u @ (basis.u.T @ ew)
    m, r = ew.size, basis.rank
    return ew / w * np.sqrt(m / max(m - r, 1))


def combination_std_hac(basis: CombinationBasis, obs, residual_mm: np.ndarray
                        ) -> np.ndarray:
    """(r,) standard errors (mm-equivalent) with the residual's correlation along each
    circle: per circle, ``Var(u_i . e) = sum_k gamma_k sum_j u_ij u_i(j+k)`` over the lags
    ``|k|`` up to the first non-positive autocorrelation of the circle's residual (the
    window of :func:`~dbbcal.identification.noise.autocorrelation_time`), ``gamma_k`` the
    residual's (biased) autocovariance; floored per circle at the white variance of the
    noise measured from repeated circles where the campaign has them and of the
    bar's specification. A pattern that varies slowly along the circle is penalised by
    the correlation, one that varies fast is not: a pattern-specific effective sample
    count. Circles (blocks) are independent of each other. Pose data run along no path:
    their poses are the independent clusters (:func:`_pose_cluster_variance`)."""
    rep = repeat_noise(obs)                  # measured reading noise: a floor beside spec
    setup_of = obs.setup_of_block()
    r = basis.rank
    var = np.zeros(r)
    w = obs.weights
    for b, rs in zip(obs.blocks, obs._row_slices, strict=True):
        e_all = residual_mm[rs]
        n = b.n_samples
        nc = e_all.size // n
        spec = bar_spec_mm(obs.measured[rs]) if b.reads_along else \
            bar_spec_mm(np.zeros(1))
        spec = max(spec, float(getattr(b, "noise_floor_mm", 0.0)))   # pose data
        if rep is not None and isinstance(b, DbbBlock):
            spec = max(spec, rep.for_setup(setup_of[b.name]))
        if isinstance(b, PoseBlock):                 # static poses: clustered by pose
            var += _pose_cluster_variance(b, basis.u[rs] * w[rs, None], e_all, spec)
            continue
        for j in range(nc):
            sl = slice(rs.start + j * n, rs.start + (j + 1) * n)
            e = e_all[j * n:(j + 1) * n]
            u = basis.u[sl] * w[sl, None]            # the pattern acting on the mm residual
            x = e - e.mean()
            c0 = float(x @ x) / n
            acov = positive_autocovariance(x)
            kmax = acov.size - 1
            fu = np.fft.rfft(u, 2 * n, axis=0)
            uac = np.fft.irfft(fu * np.conj(fu), axis=0)[:kmax + 1]   # (kmax+1, r)
            v = c0 * uac[0] + 2.0 * (acov[1:kmax + 1, None] * uac[1:]).sum(axis=0)
            floor = spec * spec * uac[0]
            var += np.maximum(v, floor)
    return np.sqrt(var) / basis.s


def _pose_cluster_variance(b, u: np.ndarray, e: np.ndarray, spec: float) -> np.ndarray:
    """(r,) variance of ``u_i . e`` over one pose block with its poses as the independent
    clusters (the cluster-robust form ``sum_p (u_pi . e_p)^2``, ``p`` the rows of a pose:
    the x, y and z of all its points, which share the pose's joint errors), floored at the
    white variance of the instrument's noise ``spec``. ``u`` (rows, r) the patterns acting
    on the mm residual ``e`` (rows,). Unlike the autocorrelation along a circle this does
    not depend on the order of the rows in the file."""
    _, pose = np.unique(np.asarray(b.pose_ids, dtype=object).astype(str), return_inverse=True)
    pose_of_row = np.tile(pose.reshape(-1), b.n_comp)
    scores = np.zeros((int(pose.max()) + 1 if pose.size else 0, u.shape[1]))
    np.add.at(scores, pose_of_row, u * e[:, None])
    return np.maximum((scores * scores).sum(axis=0), spec * spec * (u * u).sum(axis=0))
