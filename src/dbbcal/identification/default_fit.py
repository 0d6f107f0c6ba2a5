"""The default fit: combinations the data determine, chosen by cross-validation, gauge fixed.

:func:`fit_combinations` is what ``identify(obs, rule="auto")`` (the default of
``dbbcal calibrate``) runs:

1. **Candidates.** The combination basis at the nominal model of the robot's parameters
   and the "geometric" extensions' (:mod:`dbbcal.identification.combinations`; parameter
   families are not in it). With the noise at the bar's specification
   (:func:`dbbcal.identification.noise.bar_spec_mm`) the leading ``k0`` combinations have a
   standard error below the tolerance; they are fitted (LM, variable projection).
2. **Noise from the data.** The post-fit residual of every set-up, with its
   autocorrelation along the circle (:mod:`dbbcal.identification.noise`), gives the
   effective noise; the standard errors are recomputed with it. They order the
   combinations (smallest first) and label them (below the tolerance or not, ``k1`` of
   them); the nested candidates are 0 (nominal), 1, ..., r, the structural rank. The
   fit along the ``k1`` labelled within the tolerance is the point the cross-validation
   is linearised at.
3. **Selection by cross-validation** (:mod:`dbbcal.identification.selection`): folds that
   can judge (leave one set-up out, or blocked within set-ups), the smallest candidate
   within one standard error of the lowest held-out error, then the parameter families
   one by one by the same rule; the chosen model is checked fold by fold on the nonlinear
   model and is applied only if it lowers the held-out error. The selection is run again
   linearised at the chosen model's fit until its choice is the one it was linearised at
   (at most :data:`SELECTION_PASSES` passes).
4. **Gauge.** A bar never sees a rigid motion of the whole cell, so the fitted model is
   mapped rigidly (through the base frame, with the centre balls) so that its best-fit
   rigid displacement against the nominal over a stated sampling of the validity domain
   is zero (:mod:`dbbcal.identification.gauge`): absolute placement is not what DBB data
   determine, and compensation then does not move programs by what the bar cannot see.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from dbbcal.campaign.validity_domain import PLANE_AXES, PlaneCoverage, ValidityDomain, plane_hull
from dbbcal.errors import ComputationError
from dbbcal.identification.blocks import AxisBlock, DbbBlock
from dbbcal.identification.combinations import (
    combination_basis,
    combination_std,
    combination_std_hac,
    full_rank_residual,
)
from dbbcal.identification.cross_validation import linearise
from dbbcal.identification.cv_folds import MIN_FOLDS
from dbbcal.identification.domain_sampling import domain_sampling
from dbbcal.identification.families.trial import (
    NESTED_MIN_TILT_DEG,
    FamilyBlocks,
    tool_axis_tilt_deg,
)
from dbbcal.identification.levenberg_marquardt import solve_lm
from dbbcal.identification.noise import setup_noise
from dbbcal.identification.priors import PriorRows, prior_basis, prior_noise_mm
from dbbcal.identification.selection import select
from dbbcal.identification.uncertainty import combination_std_random
from dbbcal.kinematics.transforms import matrix_to_rpy
from dbbcal.reprs import compact_repr

if TYPE_CHECKING:
    from dbbcal.identification.combinations import CombinationBasis
    from dbbcal.identification.domain_sampling import DomainSampling
    from dbbcal.identification.priors import PriorRows

__all__ = ["MIN_FOLDS", "RECORDED_ORIENTATIONS", "SELECTION_PASSES", "CombinationFit",
           "domain_summary", "fit_combinations", "validity_domain_of_readings"]

SELECTION_PASSES = 3
"""Most passes of the selection (module docstring, step 3): each linearised at the fit of
the candidate the pass before chose, until the choice is the one linearised at. The
fold refits are one Gauss-Newton step from the linearisation point, exact to first order
in the distance from it; linearised at the chosen candidate's own fit they are its
Gauss-Newton refits from its solution (the first pass's point, the fit along the
combinations labelled within the tolerance, may be one combination when the noise of the
data is large: on the public total-station data 1 of 20, where the first pass's fold
refits put the 20th combination at 14.1 mm held out and the second, linearised at the
19 chosen, at 1.891 mm). ``trust.cross_validation.passes`` records every pass."""


@dataclass
class CombinationFit:
    """What the default fit did and why (see the module docstring)."""

    __repr__ = compact_repr

    x: np.ndarray
    nuisance: np.ndarray
    converged: bool
    message: str
    last_jac: dict
    basis_matrix: np.ndarray
    basis: CombinationBasis
    names: list[str]
    k_spec: int
    k_noise: int
    k: int
    std_noise: np.ndarray
    std_spec: np.ndarray
    noise: list
    max_std_mm: float
    applied: bool
    reason: str
    cv: dict = field(default_factory=dict)
    gauge: dict = field(default_factory=dict)
    full_params: np.ndarray | None = None
    covariance: np.ndarray | None = None
    prior_rows: PriorRows | None = None
    """The :class:`~dbbcal.identification.priors.PriorRows` of the final fit, or None."""
    priors: dict | None = None
    """What the priors were (file, sigmas, the noise scale used), for results.json."""

    def set_covariance(self, cz: np.ndarray) -> None:
        self.covariance = np.asarray(cz, float)

    def combinations(self) -> list[dict]:
        """The candidate combinations: singular value, standard errors, fitted or not,
        value (mm-equivalent at L_c) and loadings in parameter names."""
        out = []
        z = self.z if self.z is not None else np.zeros(0)
        for i in range(self.basis.rank):
            d = {"index": i + 1, "singular_value": float(self.basis.s[i]),
                 "std_spec_mm": float(self.std_spec[i]),
                 "std_noise_mm": float(self.std_noise[i]),
                 "within_max_std_at_noise": bool(self.std_noise[i] < self.max_std_mm),
                 "fitted": i < self.k,
                 "loadings": self.basis.loadings(i, self.names)}
            if self.std_random is not None:
                d["std_random_mm"] = float(self.std_random[i])
            if i < self.k:
                d["value_mm"] = float(z[i])
                # std_mm: the scatter over repeated measurements (random part of the
                # residual): covers the effective combination; std_cluster_mm: with what
                # the model cannot explain, set-ups as clusters
                d["std_mm"] = float(self.std_random[i]) if self.std_random is not None \
                    else float("nan")
                if self.covariance is not None:
                    d["std_cluster_mm"] = float(np.sqrt(max(self.covariance[i, i], 0.0)))
            out.append(d)
        return out

    z: np.ndarray | None = None
    std_random: np.ndarray | None = None
    random_error: dict = field(default_factory=dict)
    domain: ValidityDomain | None = None
    """What the fitted readings covered (:func:`validity_domain_of_readings`)."""
    held_out: dict = field(default_factory=dict)
    """{block name: (rows,) residual mm} of every block under the cross-validation folds
    that held its readings out (the chosen model; the set-ups' centres fitted on the
    folds' training readings)."""
    held_out_poses: dict = field(default_factory=dict)
    """``{pose block: (rows,) residual mm}`` under the folds that held each pose out (the
    chosen model; the stations fitted on the folds' training poses)."""
    families: list = field(default_factory=list)
    """The parameter families the cross-validation accepted (their names)."""
    domain_sampling: DomainSampling | None = None
    """The :class:`~dbbcal.identification.domain_sampling.DomainSampling` of the validity
    domain the gauge is fixed on."""

    def to_json_dict(self) -> dict:
        return {
            "rule": ("the combinations of the scaled, set-up-projected Jacobian, ordered "
                     "by their standard error at the noise of the data (post-fit residual "
                     "with its autocorrelation along each circle, floored at the bar's "
                     "specification 0.7 um + 0.3 % of the reading) and labelled by whether "
                     "it is below max_std_mm; nested candidates to the structural rank; the "
                     "candidate chosen by cross-validation, the smallest within one "
                     "standard error of the lowest held-out error; the free part has the "
                     "minimum L_c-scaled norm"),
            "max_std_mm": self.max_std_mm,
            "length_scale_mm": float(self.basis.length_scale_mm),
            "candidates": int(self.basis.rank),
            "candidates_at_spec": int(self.k_spec),
            "candidates_at_noise": int(self.k_noise),
            "fitted_combinations": int(self.k),
            "families": list(self.families),
            "applied": bool(self.applied),
            "reason": self.reason,
            "combinations": self.combinations(),
            "noise_by_setup": {n.name: n.to_json_dict() for n in self.noise},
            "random_error": self.random_error,
            "cross_validation": self.cv,
            "gauge": self.gauge,
            "validity_domain": domain_summary(self.domain),
            "priors": self.priors,
        }


def _leading(std: np.ndarray, tol: float) -> int:
    bad = np.flatnonzero(~(std < tol))
    return int(bad[0]) if bad.size else int(std.size)


def _labels(k_max: int) -> list[str]:
    return ["nominal"] + [f"{k} combination{'s' if k > 1 else ''}" for k in
                          range(1, k_max + 1)]


def fit_combinations(obs, x0, n0, fit_n, scale, length_scale_mm, rtol_fn, *, max_std_mm,
                     records, record_cls, rms, loss="linear", f_scale=1.0, max_nfev=None,
                     progress=None, cross_validate=True, force_k=None,
                     priors=None) -> CombinationFit:
    """The default fit (module docstring; the gauge is fixed by the caller after the
    covariance, :func:`dbbcal.identification.gauge.fix_gauge`). Raises ComputationError when
    not even the bar's specification determines any combination to within
    ``max_std_mm``.

    ``priors`` (a :class:`~dbbcal.identification.priors.Priors`): the fits after the noise
    estimate are MAP fits with the prior rows, their free part fixed by the prior-weighted
    norm (:mod:`dbbcal.identification.priors`); the first fit (at the bar's specification,
    which gives the noise) and the cross-validation's refits are without them.
    """
    n_x = x0.size
    _, jk0, jn0 = obs.jacobians(x0, n0)
    groups, _ = obs.nuisance_groups()
    kinds = obs.extension_groups()
    geo = kinds["geometric"]
    rtol = rtol_fn((jk0.shape[0], n_x + jn0.shape[1]))
    cb = combination_basis(jk0[:, geo], jn0, groups, fit_n, scale[geo], rtol,
                           length_scale_mm).embedded(geo, scale[:n_x])
    del jk0, jn0                 # (m, P) and (m, K): not kept through the fits below
    spec = setup_noise(obs, np.zeros(obs.n_rows))
    std_spec = combination_std(cb, obs, {n.name: n.sigma_eff for n in spec})
    k_spec = _leading(std_spec, max_std_mm) if force_k is None else min(int(force_k),
                                                                        cb.rank)
    if force_k is not None:
        cross_validate = False
    if k_spec == 0:
        raise ComputationError(
            f"no combination of parameters is determined to within {max_std_mm:g} mm by "
            f"these data even at the bar's specification (best standard error "
            f"{std_spec[0] if std_spec.size else float('inf'):.3g} mm at L_c "
            f"{length_scale_mm:.6g} mm): add set-ups (dbbcal identifiability).")

    prior = {"sigma": None, "rows": None}

    def fit(directions):
        """LM along the scaled ``directions`` (P, p): x = x0 + D directions z."""
        pr = None
        if prior["sigma"] is None:
            b = directions * scale[:n_x, None]
        else:
            b, offset = prior_basis(directions, scale[:n_x], prior["sigma"], x0, prior["mu"])
            pr = PriorRows(sigma=prior["sigma"], mu=prior["mu"], noise_mm=prior["noise"],
                           offset=offset)
        prior["rows"] = pr
        return b, solve_lm(obs, x0, n0, b, fit_n, records, record_cls=record_cls, rms=rms,
                           loss=loss, f_scale=f_scale, max_nfev=max_nfev, progress=progress,
                           prior=pr)

    b, sol = fit(cb.v[:, :k_spec])
    res = (obs.measured - obs.predict(sol[0], sol[1]))
    noise = setup_noise(obs, res)
    std_noise = combination_std_hac(cb, obs, full_rank_residual(cb, obs, res))
    # the noise rule orders the candidates (standard error at the noise of the data) and
    # labels them (within max_std_mm or not); they run to the structural rank
    fitted_set = set(range(k_spec))
    order = np.argsort(std_noise, kind="stable") if force_k is None else np.arange(cb.rank)
    cb, std_spec, std_noise = cb.permuted(order), std_spec[order], std_noise[order]
    within = std_noise < max_std_mm
    k_noise = int(within.sum()) if force_k is None else k_spec
    k_top = cb.rank if force_k is None else k_spec
    reason = (f"{k_spec} combination(s) below {max_std_mm:g} mm at the bar's specification, "
              f"{k_noise} at the noise of the data, {cb.rank} candidates (the structural "
              "rank)")
    priors_json = None
    if priors is not None:
        sigma, delta = priors.for_model(obs.robot, obs.param_names)
        prior.update(sigma=sigma, mu=x0 + delta, noise=prior_noise_mm(obs, noise))
        priors_json = dict(priors.to_json_dict(), noise_mm=prior["noise"],
                           rule="MAP: whitened prior rows noise_mm * (mu - x) / sigma; the "
                                "free part has the minimum prior-weighted norm")
        reason += "; MAP with the priors of " + priors.source
    lin_at = np.flatnonzero(within) if force_k is None and k_noise else np.arange(k_spec)
    same = set(order[lin_at].tolist()) == fitted_set and priors is None
    if not same:
        sol[4].clear()          # the first fit's last Jacobians: not alive beside these
        b, sol = fit(cb.v[:, lin_at])
    k_lin = int(lin_at.size)
    tf = CombinationFit(x=sol[0], nuisance=sol[1], converged=sol[2], message=sol[3],
                  last_jac=sol[4], basis_matrix=b, basis=cb, names=list(obs.param_names),
                  k_spec=k_spec, k_noise=k_noise, k=k_lin, std_noise=std_noise,
                  std_spec=std_spec, noise=noise, max_std_mm=float(max_std_mm),
                  applied=k_lin > 0, reason=reason, prior_rows=prior["rows"],
                  priors=priors_json)
    refit = None
    if cross_validate:
        passes, fitted = [], (lin_at, [])
        for _ in range(SELECTION_PASSES):
            tf.reason = reason
            refit = _select(obs, tf, x0, n0, fit_n, scale[:n_x], rtol, noise, *fitted)
            passes.append({"linearised_at_combinations": int(fitted[0].size),
                           "linearised_at_families": list(fitted[1]),
                           "chosen": int(tf.k), "families": list(tf.families)})
            if refit is None:
                break
            tf.last_jac.clear()     # replaced below: not alive beside the refit's
            b, sol = fit(refit)
            tf.x, tf.nuisance, tf.converged, tf.message, tf.last_jac = sol[:5]
            tf.basis_matrix, tf.prior_rows = b, prior["rows"]
            refit = None
            chosen = (np.arange(tf.k), list(tf.families))
            if not tf.applied or (tf.k == fitted[0].size and
                                  set(fitted[0].tolist()) == set(range(tf.k)) and
                                  chosen[1] == fitted[1]):
                break
            fitted = chosen
        tf.cv["passes"] = passes
    elif k_top == 0:
        tf.reason += "; nothing to apply"
    elif set(range(k_lin)) != set(lin_at.tolist()):      # the labelled ones, as a prefix
        refit = cb.v[:, :k_lin]
    if refit is not None:
        tf.last_jac.clear()
        b, sol = fit(refit)
        tf.x, tf.nuisance, tf.converged, tf.message, tf.last_jac = sol[:5]
        tf.basis_matrix, tf.prior_rows = b, prior["rows"]
    if not tf.applied:
        tf.x = x0.copy()
        tf.nuisance, failed = obs.fit_local_nuisance(x0, n0, _free(n0, fit_n),
                                                     return_status=True)
        tf.converged = not failed
        tf.message = ("not applied: the nominal model with every set-up fitted"
                      + ("" if not failed else f"; the set-up fit did not converge for "
                         f"{failed[0][0]}"))
        tf.basis_matrix = cb.physical(0)
        tf.k = 0
        tf.families = []
        tf.last_jac = {}
        tf.prior_rows = None
    if tf.k:
        tf.z = cb.v[:, :tf.k].T @ ((tf.x - x0) / scale[:n_x])
    tf.domain = validity_domain_of_readings(obs)
    tf.domain_sampling = domain_sampling(obs.robot, obs.q, tf.domain,
                                         max_orientations=RECORDED_ORIENTATIONS)
    tf.std_random, tf.random_error = combination_std_random(
        cb, obs, obs.measured - obs.predict(tf.x, tf.nuisance))
    return tf


def _select(obs, tf: CombinationFit, x0, n0, fit_n, scale, rtol: float, noise, lin_at,
            fitted_families=()):
    """The selection (:func:`dbbcal.identification.selection.select`) on ``tf``,
    linearised at its fit (along the combinations ``lin_at`` and the families
    ``fitted_families``): records its curve, folds, families and held-out residuals, sets
    ``k``, ``applied`` and the reason; returns the scaled directions to refit along
    (None: ``tf`` already holds that fit)."""
    cb = tf.basis
    lin = linearise(obs, x0, n0, fit_n, scale, tf.x, tf.nuisance)
    families = None
    if any(e.group == "family" for e in obs.extensions):
        tilt = tool_axis_tilt_deg(obs.robot, obs.q)
        families = FamilyBlocks(obs, lin, x_hat=tf.x, n_hat=tf.nuisance, scale=scale,
                                length_scale_mm=cb.length_scale_mm, max_std_mm=tf.max_std_mm,
                                nested=tilt >= NESTED_MIN_TILT_DEG)
    sel = select(obs, lin, cb, x0=x0, n0=n0, n_hat=tf.nuisance, free=lin.free,
                 rank_tol=rtol * float(cb.s[0]) if cb.rank else 0.0,
                 tau_by_setup={n.name: n.tau for n in noise}, labels=_labels(cb.rank),
                 families=families)
    if sel.held_out_residual is not None:
        circles = {b.name for b in obs.blocks
                   if not isinstance(b, AxisBlock) and b.kind != "pose"}
        by_block = obs.block_residuals(sel.held_out_residual)
        tf.held_out = {name: e for name, e in by_block.items()
                       if name in circles and e.size and np.all(np.isfinite(e))}
        tf.held_out_poses = {b.name: by_block[b.name] for b in obs.blocks
                             if b.kind == "pose" and by_block[b.name].size
                             and np.all(np.isfinite(by_block[b.name]))}
    tf.cv = sel.cv
    tf.families = list(sel.families)
    tf.k = sel.chosen
    tf.applied = bool(sel.applied)
    tf.reason += "; " + sel.reason
    prefix = set(range(sel.chosen)) == set(lin_at.tolist())
    if sel.columns.shape[1] and (not prefix or sel.families or fitted_families):
        return sel.columns / scale[:, None]
    return None


def _free(n0, fit_n):
    free = np.zeros(n0.size, bool)
    free[np.asarray(fit_n, int)] = True
    return free


PLANE_OF_NORMAL = {2: "xy", 0: "yz", 1: "zx"}
"""Circle-plane kind of a DBB block's ``plane_normal`` axis index."""

RECORDED_ORIENTATIONS = 20
"""The distinct tool orientations results.json lists (``tool_rpy_deg``, with their count
``tool_orientations``) and the gauge's poses sample: the first 20 in lexicographic order."""

DOMAIN_NOTE = ("the model is validated (cross-validation) only on these planes, heights "
               "and tool orientations; elsewhere it is an extrapolation")


def validity_domain_of_readings(obs) -> ValidityDomain:
    """What the readings of a fit covered, so that a program can be checked against it:
    per circle-plane kind the range of the circle centres' coordinate along the plane's
    normal (the "height") and the hull of the tool positions in the plane, the tool
    orientations (roll, pitch, yaw of the nominal model, deg, rounded to 1 deg, of up to
    2000 readings spread evenly), the bar lengths, the joint range (deg; mm for a
    prismatic joint) and the box of every reading's tool position (``positions_mm``). A
    calibration is validated only inside it."""

    frames = obs.robot.fk(obs.q)
    p = frames[:, :3, 3]
    heights: dict[str, tuple[float, float]] = {}
    points: dict[str, list[np.ndarray]] = {}
    bars: set[float] = set()
    for b, ps in zip(obs.blocks, obs._pose_slices, strict=True):
        if isinstance(b, DbbBlock):
            plane = PLANE_OF_NORMAL[b.plane_normal]
            h = float(b.centre_mm[b.plane_normal])
            lo, hi = heights.get(plane, (h, h))
            heights[plane] = (min(lo, h), max(hi, h))
            points.setdefault(plane, []).append(p[ps])
            if b.bar_length_mm:
                bars.add(float(b.bar_length_mm))
    planes = []
    for plane, (lo, hi) in heights.items():
        u, v, _ = PLANE_AXES[plane]
        uv = np.vstack(points[plane])[:, [u, v]]
        planes.append(PlaneCoverage(plane, (lo, hi), plane_hull(uv), len(points[plane])))
    rpy = np.degrees(np.array([matrix_to_rpy(f) for f in frames[::max(1, len(frames) // 2000)]]))
    rpy = np.round(rpy)
    rpy[rpy <= -180.0] += 360.0                 # -180 and 180 deg are one angle
    uniq = np.unique(rpy, axis=0)
    prismatic = tuple(bool(x) for x in obs.robot.prismatic)
    q = np.where(np.array(prismatic, bool), obs.q, np.degrees(obs.q))
    return ValidityDomain(
        planes=tuple(planes), tool_rpy_deg=tuple(tuple(float(x) for x in r) for r in uniq),
        bar_lengths_mm=tuple(sorted(bars)),
        joint_range=tuple((float(a), float(b)) for a, b in zip(q.min(axis=0), q.max(axis=0),
                                                              strict=True)),
        prismatic=prismatic,
        positions_mm=(tuple(float(x) for x in p.min(axis=0)),
                      tuple(float(x) for x in p.max(axis=0))))


def domain_summary(domain: ValidityDomain | None) -> dict:
    """results.json ``trust.validity_domain`` of the fit's ``domain``: ``planes`` ({kind:
    {"normal_coordinate_mm": [lo, hi]}}), ``tool_rpy_deg`` (the first
    :data:`RECORDED_ORIENTATIONS`), ``tool_orientations`` (how many), ``positions_mm``
    ({"min", "max"}) and ``note``; {} before the fit recorded one."""
    if domain is None:
        return {}
    lo, hi = domain.positions_mm
    return {"planes": {c.plane: {"normal_coordinate_mm": [c.height_mm[0], c.height_mm[1]]}
                       for c in domain.planes},
            "tool_rpy_deg": [list(r) for r in domain.tool_rpy_deg[:RECORDED_ORIENTATIONS]],
            "tool_orientations": len(domain.tool_rpy_deg),
            "positions_mm": {"min": list(lo), "max": list(hi)},
            "note": DOMAIN_NOTE}
