"""Identification: the entry points :func:`identify` and :func:`calibrate_campaign`.

Both solvers work on an :class:`~dbbcal.identification.observations.ObservationModel`:
residuals ``S = measured - predicted`` and the model Jacobian ``J`` (``J eta = S``).
:func:`identify` is the orchestrator; each job has its module:

* what is fitted and how (one frozen :class:`~dbbcal.identification.config.CalibrationConfig`,
  validated once): the identifiability analysis at the nominal model
  (:mod:`~dbbcal.identification.identifiability`);
* the solvers: the paper's iterative least squares
  (:mod:`~dbbcal.identification.paper_least_squares`), Levenberg-Marquardt over the identifiable
  parameters (:mod:`~dbbcal.identification.levenberg_marquardt`), and the default rule, LM over the
  combinations the data determine, chosen by cross-validation
  (:mod:`~dbbcal.identification.default_fit`);
* the checks every answer goes through (never worse than the start, stationarity) and the
  result assembly (:mod:`~dbbcal.identification.solver_output`);
* the uncertainty at the solution (:mod:`~dbbcal.identification.covariance`);
* the result type (:mod:`~dbbcal.identification.result`: :class:`CalibrationResult`,
  :class:`IterationRecord`, re-exported here).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from dbbcal.errors import ComputationError, InputError
from dbbcal.identification import full_rate
from dbbcal.identification.blocks import DbbBlock, blocks_from_campaign
from dbbcal.identification.combinations import DEFAULT_MAX_STD_MM
from dbbcal.identification.config import CalibrationConfig
from dbbcal.identification.covariance import solution_uncertainty
from dbbcal.identification.default_fit import fit_combinations
from dbbcal.identification.families.extension import family_extensions_for
from dbbcal.identification.families.trial import fitted_families, keep_accepted, split_families
from dbbcal.identification.identifiability import EPS, characteristic_length, identifiability
from dbbcal.identification.jumps import screen_jumps
from dbbcal.identification.kind_weights import first_pass_sigmas, group_sigmas, is_mixed
from dbbcal.identification.levenberg_marquardt import column_bounds, solve_lm
from dbbcal.identification.observations import ObservationModel
from dbbcal.identification.paper_least_squares import paper_iterations
from dbbcal.identification.result import CalibrationResult, IterationRecord, rms
from dbbcal.identification.solver_output import (
    GTOL_CHECK,
    assemble_result,
    not_worse_than_start,
    stationarity_check,
)
from dbbcal.identification.thermal import correct_thermal, detect_thermal
from dbbcal.identification.tool_points import ToolPointOffsets
from dbbcal.progress import Progress

if TYPE_CHECKING:
    from dbbcal.identification.default_fit import CombinationFit

__all__ = [
    "GTOL_CHECK",
    "CalibrationConfig",
    "CalibrationResult",
    "IterationRecord",
    "calibrate_campaign",
    "campaign_columns",
    "campaign_extensions",
    "identify",
]


@dataclass
class _Solution:
    """What a solver hands back to :func:`identify`."""

    x: np.ndarray
    nuisance: np.ndarray
    basis: np.ndarray
    converged: bool = True
    message: str = ""
    last_jac: dict = field(default_factory=dict)
    use_trf: bool = False
    combination_fit: CombinationFit | None = None


def _column_scale(obs, length_scale_mm: float) -> np.ndarray:
    """Column scale factors of [kinematic, nuisance]: 1/L_c for angles, 1 for lengths,
    one over the mm-equivalent of a unit for the extensions' parameters."""
    return np.concatenate([1.0 / obs.unit_mm(length_scale_mm),
                           np.ones(len(obs.nuisance_names))])


def identify(obs, method: str | None = None, *, config: CalibrationConfig | None = None,
             progress: Progress | None = None, **changes) -> CalibrationResult:
    """Identify the parameters of ``obs`` (an ObservationModel).

    Parameters
    ----------
    method:
        ``"lm"`` (Levenberg-Marquardt, default) or ``"paper"``; overrides
        ``config.method``.
    config:
        A :class:`~dbbcal.identification.config.CalibrationConfig` (every option, its
        documentation); default the defaults. The fields that choose the observations
        (``columns``, ``include_base_tool``, ``bar_offset``, ``sigma_*``) are
        :func:`calibrate_campaign`'s: here ``obs`` is already made.
    progress:
        Optional :data:`dbbcal.progress.Progress`: one line of text per iteration
        (``total`` None).
    changes:
        Fields of :class:`CalibrationConfig` changed from ``config`` (``rule``, ``eps``,
        ``iterations``, ``loss``, ``bounds``, ``noise_mm``, ``max_std_mm``, ...); an
        unknown name is an :class:`~dbbcal.errors.InputError`.

    Raises
    ------
    ComputationError
        Nothing identifiable (rank 0, or no combination within the tolerance), or a
        solver failure.
    """
    opts = CalibrationConfig.build(config, method=method, **changes)
    method, rule = opts.method, opts.effective_rule
    # the geometry's identifiability without the families: the selection tries them as
    # block candidates on top of the geometry it chose (#22)
    obs, with_families = split_families(obs, rule, priors=opts.priors is not None)
    x0 = obs.x0()
    n0 = obs.nuisance0.copy()
    lc = opts.length_scale_mm
    if lc is None:
        lc = characteristic_length(obs.positions_at(x0).T)
    columns = rule == "columns"
    # the noise rule of rule "columns"; the paper's method takes max_std_mm only with it
    noise_rule = columns and (method == "lm" or opts.noise_mm is not None)
    ident = identifiability(obs, x0, n0, rtol=opts.rtol,
                            pose_precision_mm=opts.pose_precision_mm,
                            noise_mm=opts.noise_mm if columns else None,
                            max_std_mm=opts.max_std_mm if noise_rule else None,
                            length_scale_mm=lc)
    if ident.rank == 0:
        raise ComputationError("nothing is identifiable from these data: every kinematic "
                               "column is zero or explained by the set-up parameters.")
    fit_k = np.array([obs.param_names.index(n) for n in ident.identifiable], dtype=int)
    fit_n = np.array([obs.nuisance_names.index(n) for n in ident.nuisance_identifiable],
                     dtype=int)
    if with_families is not None:        # the robot's parameters come first in both
        obs = with_families
        x0 = obs.x0()
    r0 = obs.residuals(x0, n0)
    scale = _column_scale(obs, lc)

    def rtol_fn(shape):
        if opts.rtol is not None:
            return opts.rtol
        return max(max(shape) * EPS, opts.pose_precision_mm / lc)

    records: list[IterationRecord] = []
    solve = {"paper": _solve_paper, "columns": _solve_columns, "auto": _solve_auto}[
        "paper" if method == "paper" else rule]
    sol = solve(obs, opts, x0, n0, fit_k, fit_n, ident, scale, lc, rtol_fn, records,
                progress)
    if with_families is not None:
        obs = keep_accepted(obs, sol.combination_fit)       # only the accepted families stay
        x0 = obs.x0()
        t = sol.combination_fit
        sol = replace(sol, x=t.x, basis=t.basis_matrix, last_jac=t.last_jac)
    x, nuis, r_end, why = not_worse_than_start(obs, method, x0, n0, r0, sol.x,
                                               sol.nuisance, records,
                                               sol.basis.shape[1] + fit_n.size, progress)
    converged, message = sol.converged, sol.message
    if why:
        converged = False
        message = f"{message}; {why}" if message else why

    # uncertainty and stationarity at the solution, over the fitted variables
    lj = sol.last_jac
    if lj and np.array_equal(lj["x"], x) and np.array_equal(lj["nu"], nuis):
        r, jk_fit, jn = lj["r"], lj["jk"], lj["jn"]
    else:
        r, jk_all, jn = obs.jacobians(x, nuis)
        jk_fit = jk_all @ sol.basis
    if (method == "paper" or not sol.use_trf) and converged and sol.basis.shape[1]:
        # the paper's method is held to the same test: its iterations say what they did,
        # the test whether they arrived
        prior = None if sol.combination_fit is None else sol.combination_fit.prior_rows
        why = stationarity_check(obs, jk_fit, jn[:, fit_n], r, lc, prior=prior,
                                 basis=sol.basis, x=x)
        if why:
            converged = False
            message += f"; {why}"
    if method == "paper" and not records:
        converged = False
    unc = solution_uncertainty(obs, sol.basis, fit_k, fit_n, jk_fit, jn, r, rtol_fn,
                               combination_fit=sol.combination_fit)
    # the last Jacobians, (m, k) and (m, K), are not part of the result
    if sol.combination_fit is not None:
        sol.combination_fit.last_jac = {}
    sol.last_jac = {}
    del lj, jk_fit, jn
    full_rate.drop_kept(obs)
    result = assemble_result(obs, method, x0, n0, r0, x, nuis, r_end, unc, fit_n, records,
                             ident, converged, message, combination_fit=sol.combination_fit,
                             gauge=opts.gauge)
    if with_families is not None:
        result.families = fitted_families(obs, result)
    return result


def _solve_paper(obs, opts, x0, n0, fit_k, fit_n, ident, scale, lc, rtol_fn, records,
                 progress) -> _Solution:
    """The paper's iterations (:mod:`dbbcal.identification.paper_least_squares`)."""
    reselect = opts.reselect
    if reselect is None:
        reselect = not any(isinstance(b, DbbBlock) for b in obs.blocks)
    x, nuis, recs = paper_iterations(
        obs, x0.copy(), n0.copy(), eps=opts.eps, n_iter=opts.iterations,
        max_halvings=opts.max_halvings, rtol_fn=rtol_fn, scale=scale, length_scale_mm=lc,
        log=progress, fixed=None if reselect else (fit_k, fit_n))
    records += recs
    message = f"{sum(r.accepted for r in recs)} of {len(recs)} iteration(s) accepted"
    return _Solution(x, nuis, np.eye(x0.size)[:, fit_k], message=message)


def _solve_columns(obs, opts, x0, n0, fit_k, fit_n, ident, scale, lc, rtol_fn, records,
                   progress) -> _Solution:
    """LM over the parameters the identifiability analysis calls identifiable."""
    lohi = None
    if opts.bounds:
        lohi = column_bounds(opts.bounds, obs.param_names, ident.identifiable, x0, fit_k,
                             fit_n.size)
    basis = np.eye(x0.size)[:, fit_k]
    x, nuis, converged, message, last_jac, use_trf = solve_lm(
        obs, x0, n0, basis, fit_n, records, record_cls=IterationRecord, rms=rms,
        sel=fit_k, loss=opts.loss, f_scale=opts.f_scale, lohi=lohi,
        max_nfev=opts.max_nfev, progress=progress)
    return _Solution(x, nuis, basis, converged, message, last_jac, use_trf)


def _solve_auto(obs, opts, x0, n0, fit_k, fit_n, ident, scale, lc, rtol_fn, records,
                progress) -> _Solution:
    """The default rule (:func:`dbbcal.identification.default_fit.fit_combinations`)."""

    fit = fit_combinations(
        obs, x0, n0, fit_n, scale, lc, rtol_fn,
        max_std_mm=DEFAULT_MAX_STD_MM if opts.max_std_mm is None else opts.max_std_mm,
        records=records, record_cls=IterationRecord, rms=rms, loss=opts.loss,
        f_scale=opts.f_scale, max_nfev=opts.max_nfev, progress=progress,
        cross_validate=opts.cross_validate, force_k=opts.n_combinations,
        priors=opts.resolved_priors())
    return _Solution(fit.x, fit.nuisance, fit.basis_matrix, fit.converged,
                     fit.message, fit.last_jac, False, fit)


def calibrate_campaign(campaign, method: str | None = None, *,
                       config: CalibrationConfig | None = None,
                       progress: Progress | None = None, extensions=(),
                       **changes) -> CalibrationResult:
    """Identify a campaign's robot: the library entry point of :func:`dbbcal.calibrate`
    (which adds the joint choice, the plausibility judgement and the per-circle outcomes;
    call that one unless you need the bare result).

    Parameters
    ----------
    campaign:
        A :class:`~dbbcal.campaign.Campaign` (joints resolved on demand).
    method:
        ``"lm"`` (default) or ``"paper"``; overrides ``config.method``.
    config, changes:
        The :class:`~dbbcal.identification.config.CalibrationConfig` and fields changed
        from it: what is considered (``include_base_tool``, ``columns``, ``bar_offset``),
        the weights of the kinds (``sigma_dbb_mm``, ``sigma_xy_mm``, ``sigma_axis_mm``)
        and every option of :func:`identify`. A campaign mixing pose data with circles
        or lines weights each kind by its own noise instead
        (:mod:`~dbbcal.identification.kind_weights`, ``result.kind_weights``).
    progress:
        Optional :data:`dbbcal.progress.Progress`: one line of text per iteration
        (``total`` None).
    extensions:
        :class:`~dbbcal.identification.extensions.ModelExtension` objects fitted with the
        robot's parameters (:mod:`dbbcal.identification.extensions`).
    """
    cfg = CalibrationConfig.build(config, method=method, **changes)
    campaign, jumps = screen_jumps(campaign)       # a slipped ball is reported, not fitted
    thermal = detect_thermal(campaign)             # reported; removed only on request
    if thermal is not None and cfg.thermal:
        campaign = correct_thermal(campaign, thermal)
    robot = campaign.robot
    cols = _config_columns(campaign, cfg)
    exts = campaign_extensions(campaign, extensions)
    families = cfg.family_options()

    def fit(sig):
        blocks = blocks_from_campaign(campaign, sigma_dbb_mm=sig["dbb"], sigma_xy_mm=sig["xyz"],
                                      sigma_axis_mm=sig["axis"],
                                      sigma_pose_mm={k[5:]: v for k, v in sig.items()
                                                     if k.startswith("pose:")})
        fitted = exts
        if families is not None:
            fitted = tuple(exts) + tuple(family_extensions_for(robot, blocks, families))
        o = ObservationModel(robot, blocks, columns=cols, bar_offset=cfg.bar_offset,
                             extensions=fitted)
        return o, identify(o, config=cfg, progress=progress)

    weights = None
    if is_mixed(campaign):                   # each kind weighted by its own noise
        sig = first_pass_sigmas(campaign)
        obs, result = fit(sig)
        measured = group_sigmas(obs, result.residuals_after)
        sig.update(measured)
        pos = measured.get("xyz", measured.get("xy"))     # one weight for position circles
        if pos is not None:
            sig["xyz"] = pos
        obs, result = fit(sig)
        weights = {g: float(sig[g]) for g in measured}
    else:
        obs, result = fit({"dbb": cfg.sigma_dbb_mm, "xyz": cfg.sigma_xy_mm,
                           "axis": cfg.sigma_axis_mm})
    result.jumps = jumps
    result.thermal = thermal
    result.kind_weights = weights
    return result


def _config_columns(campaign, cfg: CalibrationConfig) -> list[int]:
    """The robot parameter columns ``cfg`` names (``cfg.columns``; InputError for an
    unknown name), else the campaign's default (:func:`campaign_columns`)."""
    robot = campaign.robot
    if cfg.columns is None:
        return campaign_columns(campaign, cfg.include_base_tool)
    unknown = [c for c in cfg.columns if c not in robot.param_index]
    if unknown:
        raise InputError(f"unknown parameter {unknown[0]!r}; known: "
                         f"{', '.join(robot.param_names)}.")
    return [robot.param_index[c] for c in cfg.columns]


def campaign_columns(campaign, include_base_tool: bool = False) -> list[int]:
    """The robot parameters a campaign's identification considers: the joint parameters;
    with pose data in the base frame also the base's six (the data see the absolute
    placement: no gauge freedom); with ``include_base_tool`` every parameter."""
    robot = campaign.robot
    if include_base_tool:
        return list(range(robot.params.size))
    cols = list(range(robot.n_kinematic))
    if any(s.frame == "base" for s in getattr(campaign, "poses", ())):
        cols += list(range(robot.n_kinematic, robot.n_kinematic + 6))
    return cols


def campaign_extensions(campaign, extensions=()) -> tuple:
    """``extensions`` with, for a campaign with pose data, the offsets of its tool points
    first (:class:`~dbbcal.identification.tool_points.ToolPointOffsets`: the robot file's
    ``[tool]`` is held, the points are fitted)."""
    if not getattr(campaign, "poses", None):
        return tuple(extensions)

    if any(getattr(e, "name", "") == ToolPointOffsets.name for e in extensions):
        return tuple(extensions)
    return (ToolPointOffsets(campaign.tool_points), *extensions)
