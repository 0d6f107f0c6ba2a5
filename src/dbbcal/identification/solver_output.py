"""What every solver's answer goes through before it becomes a result.

* :func:`not_worse_than_start`: the returned model is never worse than the start (the
  weighted residual norm at the nominal model and nominal set-ups; otherwise the start is
  returned, the rejection recorded in the history and the message, and the run is not
  converged).
* :func:`stationarity_check`: ``converged`` is True only if the solution is stationary:
  the largest cosine between the residual and a fitted column is at most
  :data:`GTOL_CHECK` (MINPACK's gtol measure, applied to every method).
* :func:`assemble_result`: the :class:`~dbbcal.identification.result.CalibrationResult`,
  with the rigid gauge fixed for an applied default fit.
"""

from __future__ import annotations

import numpy as np

from dbbcal.identification.gauge import fix_gauge, predict_full
from dbbcal.identification.identifiability import EPS
from dbbcal.identification.result import CalibrationResult, IterationRecord, rms

__all__ = ["GTOL_CHECK", "assemble_result", "not_worse_than_start", "stationarity_check"]

GTOL_CHECK = 1e-5
"""Largest cosine between the residual and a fitted column at a solution LM reports as
converged (see :func:`stationarity_check`). Measured: 1e-13 to 4e-9 at converged fits of
well-determined columns; up to 1.6e-6 along a weak fitted combination (singular value 1 %
of the largest), where a step's cost reduction (cosine^2, 2e-12 relative) is at the
precision of the set-up fits the reduced cost is made of, so neither LM nor a Gauss-Newton
step can lower it; a solver stopped away from a minimum leaves 1e-2 or more."""


def not_worse_than_start(obs, method: str, x0, n0, r0, x, nuis, records, n_fitted: int,
                         progress=None):
    """Keep ``(x, nuis)`` unless its weighted residual norm exceeds the start's.

    The cost minimised is the weighted residual norm, compared here with the same function
    at the start ``(x0, n0)`` (residual ``r0``). With one sigma for every reading (the
    default) its order is that of the reported RMS.

    Returns ``(x, nuis, r_end, why)``: ``why`` is "" when the solution is kept, else the
    reason it was rejected (a record is appended to ``records``; ``x, nuis`` are then the
    start).
    """
    before = rms(r0 / obs.weights)
    r_end = obs.residuals(x, nuis)
    norm0 = float(np.linalg.norm(r0))
    norm_end = float(np.linalg.norm(r_end))
    if np.isfinite(norm_end) and norm_end <= norm0:
        return x, nuis, r_end, ""
    why = (f"rejected: the solution's residual norm {norm_end:.6g} exceeds the start's "
           f"{norm0:.6g} (RMS {rms(r_end / obs.weights):.6g} mm against "
           f"{before:.6g} mm); returned the start")
    records.append(IterationRecord(len(records) + 1, False, why, norm0, norm_end,
                                   float("nan"), int(n_fitted), 0.0, before))
    if progress:
        progress(f"{method} iteration {len(records)}: {why}", len(records), None)
    return x0.copy(), n0.copy(), r0, why


def stationarity_check(obs, jk_fit: np.ndarray, jn_fit: np.ndarray, r: np.ndarray,
                       length_scale_mm: float, prior=None, basis=None, x=None) -> str:
    """"" if ``r`` is orthogonal to the fitted columns to :data:`GTOL_CHECK`, else why not.

    The first-order check of the least-squares problem solved (MINPACK's gtol measure): at
    a minimum the residual is orthogonal to every fitted column, kinematic ``jk_fit`` and
    nuisance ``jn_fit`` (with the set-up parameters eliminated, the nuisance part is the
    inner fit's own condition and the kinematic part the reduced gradient, which is
    exact). Measured at converged solutions: 1e-13 to 4e-9; a step-size stop (xtol) away
    from a minimum leaves far more, so the threshold separates the two with margin.
    With a ``prior`` (:class:`~dbbcal.identification.priors.PriorRows` of a MAP fit with
    ``basis`` at ``x``) its rows are part of the problem: they join the residual and the
    columns.
    """
    cols = np.hstack([jk_fit, jn_fit])
    if prior is not None:
        jp = -prior.jacobian(basis)                  # d "predicted" / dz, as jk_fit
        cols = np.vstack([cols, np.hstack([jp, np.zeros((jp.shape[0], jn_fit.shape[1]))])])
        r = np.concatenate([r, prior.residual(x)])
    nr = float(np.linalg.norm(r))
    cn = np.linalg.norm(cols, axis=0)
    cn[cn == 0] = 1.0
    # a residual at the rounding level of the positions (eps L_c per reading, 1e3
    # for what accumulates along the chain) has no direction worth testing
    floor = 1e3 * EPS * length_scale_mm * float(np.linalg.norm(obs.weights))
    cosine = float(np.abs(cols.T @ r / cn).max() / nr) if nr > floor else 0.0
    if cosine > GTOL_CHECK:
        return (f"not a stationary point: the residual's largest cosine with a fitted "
                f"column is {cosine:.3g} > {GTOL_CHECK:g}")
    return ""


def assemble_result(obs, method: str, x0, n0, r0, x, nuis, r_end, unc, fit_n, records,
                    ident, converged: bool, message: str, combination_fit=None,
                    gauge: bool = True) -> CalibrationResult:
    """The :class:`CalibrationResult` of a solution ``(x, nuis)`` with residual ``r_end``
    and uncertainty ``unc`` (:class:`~dbbcal.identification.covariance.Uncertainty`); an
    applied default fit (``combination_fit``) gets the rigid motion the bar cannot see removed
    (DBB readings unchanged) when ``gauge``; the residuals reported are then those of the
    gauged model and set-ups, the model that is written."""
    nfitted = np.zeros(n0.size, bool)
    nfitted[fit_n] = True
    res_after = r_end / obs.weights              # the same function as "before"
    res_before = r0 / obs.weights
    full, ext_values = obs.split(x)
    fit = combination_fit
    if fit is not None and gauge and fit.applied:
        ext = np.asarray(x)[obs.n_robot:]
        full, nuis, fit.gauge = fix_gauge(obs, full, nuis, max_std_mm=fit.max_std_mm,
                                            ext=ext if obs.extensions else None,
                                            sampling=fit.domain_sampling)
        x = full[obs.columns].copy()
        if obs.extensions:
            x = np.concatenate([x, ext])
        # the residuals reported are those of the model written (base frame and set-ups
        # after the gauge): DBB readings are unchanged to rounding, position and line
        # readings by the free directions' own sensitivity (readings_change_rms_mm)
        res_after = obs.measured - predict_full(obs, full, nuis,
                                                ext if obs.extensions else None)
    names = [b.name for b in obs.blocks]
    rb = obs.block_residuals(res_before)
    ra = obs.block_residuals(res_after)
    calibrated = obs.robot.with_params(full)
    for e in obs.extensions:                     # fitted tool points go with the model
        if getattr(e, "name", "") == "tool_points":
            off = ext_values[e.name].reshape(-1, 3)
            calibrated = calibrated.with_tool_points(
                {**calibrated.tool_points, **{n: e.nominal[i] + off[i]
                                              for i, n in enumerate(e.point_names)}})
    units = {n: ("mm" if obs.robot.is_length[obs.robot.param_index[n]] else "rad")
             for n in obs.param_names[:obs.n_robot]}
    family_names: list[str] = []
    for e in obs.extensions:
        units.update(zip(e.names, getattr(e, "units", ("",) * len(e.names)), strict=True))
        if getattr(e, "group", "") == "family":
            family_names += list(e.names)
    return CalibrationResult(
        method=method, nominal=obs.robot, calibrated=calibrated, param_units=units,
        param_names=list(obs.param_names), nominal_values=x0, identified_values=x,
        std=unc.std, fitted=unc.fitted, correlation_names=unc.correlation_names,
        correlation=unc.correlation, nuisance_names=list(obs.nuisance_names),
        nuisance_values=nuis, nuisance_std=unc.nuisance_std, nuisance_fitted=nfitted,
        residual_rms_before_mm=rms(res_before), residual_rms_after_mm=rms(res_after),
        residuals_after=res_after, iterations=records, identifiability=ident,
        converged=converged, message=message, block_names=names,
        block_rms_after_mm={n: rms(ra[n]) for n in names},
        block_rms_before_mm={n: rms(rb[n]) for n in names},
        block_setups=obs.setup_of_block(), combination_fit=fit, extension_values=ext_values,
        family_param_names=tuple(family_names))
