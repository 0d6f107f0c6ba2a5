"""The families' side of the selection: each family one block candidate on top of the
chosen geometry, judged by the selection's own cross-validation.

The selection (:func:`dbbcal.identification.selection.select`) chooses the geometric
combinations, then tries the parameter families one by one on the same fold plan, with
the same held-out errors on the nonlinear model and the same one-standard-error rule. What
it asks of the families is :class:`FamilyBlocks`:

1. **The candidates of a family.** As the geometry's
   (:mod:`dbbcal.identification.combinations`): the family's columns of the linearised
   problem (scaled to mm of tool displacement at L_c: one unit = its RMS joint offset
   times L_c), projected off every set-up's fitted nuisance and off the current model's
   columns (what the geometry and the families accepted before already make is no
   evidence of this one), give ``U S V^T``; singular values below :data:`FAMILY_RTOL` of
   the largest column are dropped; the standard error of combination i is the
   geometry's, with the current model's residual (the linearised least-squares fit of
   the chosen candidate) and its correlation along each circle
   (:func:`~dbbcal.identification.combinations.combination_std_hac`). Which candidates
   are judged depends on the campaign's domain:

   a. **Readings at one tool orientation** (the tool axis tilts by less than
      :data:`NESTED_MIN_TILT_DEG` over the readings, :func:`tool_axis_tilt_deg`, e.g.
      the paper's 30 planes, or a SCARA whose tool turns only about its own axis): one
      block, the leading combinations whose standard error is below ``max_std_mm``
      (the geometry's tolerance), the family's free part held at zero (the minimum
      scaled norm); a family none of whose combinations is determined that well is not
      tried.
   b. **Readings over several tool orientations** (the tool axis tilted by more: a
      designed campaign, 30 deg; a tracker's poses over the joint space): every
      combination independent of the model, ordered by standard error (best
      determined first), as nested candidates 1, ..., r; the tolerance labels
      them and does not end the list (a real arm's misfit puts the noise of its data,
      and with it every standard error, above the tolerance: section 8.1 of
      docs/method.md).

   The reason for the two: cross-validation judges a model inside the campaign's domain
   only. At one tool orientation and one height, a family's combinations beyond the
   tolerance are fitted to what the planes show and extrapolate badly: judged as in b,
   ``benchmarks/trust.py`` (the paper's 30 planes) has every class outside the planes'
   height and orientation worse than with a (random 3-D after a rigid fit 109.3 ->
   112.3 um with the command log, 144.4 -> 198.3 um with the motor log), while on the
   designed campaigns of ``benchmarks/design.py`` (several orientations) b lowers the
   held-out yardstick on both cells and on the public tracker data of
   ``benchmarks/real_tracker.py`` it halves the default's error (docs/method.md 4.4).
2. **The rule** is the selection's: the candidates 0 (without the family), 1, ..., r are
   judged by the one-standard-error rule on the paired per-fold differences (a: the
   block is the one candidate beside 0); the smallest within one standard error of the
   lowest is taken, and the family is accepted when that is not 0 and its gain is more
   than :data:`MIN_GAIN_MM2`. The accepted combinations stay in the model for the
   families tried after it.
3. **A second attempt.** When a family was accepted, the families refused are tried once
   more, in the same order: what the accepted ones explain no longer counts as noise in
   their standard errors nor as misfit in their folds.
4. **The lost motion follows the compliance.** Once the compliance is accepted, its
   fitted values set the torque the lost motion's gravity-loaded flanks follow (before:
   equal weights of its mass points; on a net-torque term only when every value of the
   joint is positive: a compliance times a mass is not negative, and an effective split
   that makes one negative would turn the torque's sign); the lost motion's columns are
   evaluated again with them.
5. **The friction levels of the net-torque flanks.** Before the lost motion's
   candidates are formed, each net-torque term's friction level
   (:func:`~dbbcal.identification.families.bases.net_flank_state`) is chosen from
   :data:`FRICTION_GRID`: 0 (the load's flank everywhere), the quantiles of the
   joint's torque estimate's magnitude over the samples, and ``inf`` (the motion's
   flank everywhere, the term as without the net law), by the linearised least-squares
   fit of the readings on the current model's columns and the family's (projected off
   the set-ups' nuisance), joint after joint, twice over. Only a level whose flank
   state takes both signs on at least
   :data:`~dbbcal.identification.families.choose.MIN_FLANK_SHARE` of the samples each
   is eligible (:func:`eligible_friction_levels`; the rule the chooser applies to every
   lost-motion term: a flank that never changes is a joint offset, which the geometry
   holds, not lost motion); so ``inf`` is eligible where the joint's motion term would
   be, and 0 where its torque changes sign. A level is kept only when it lowers that
   fit's residual sum of squares by more than :data:`FRICTION_MIN_GAIN` of it against
   ``inf`` (ties and near-ties go to the motion's flank; where that is not eligible,
   against 0, the load's flank). The levels are chosen on all the readings, not within
   the folds: the folds then judge the family's widths at those levels, by the rule of
   step 2, as any other candidate.

:func:`split_families` and :func:`keep_accepted` are the identification's: the geometry's
identifiability is analysed without the families, and the model that is reported and
written keeps only the accepted ones (a campaign whose families are all refused gives
the geometric model).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from dbbcal.identification.combinations import CombinationBasis, combination_std_hac
from dbbcal.identification.families.bases import net_flank_state
from dbbcal.identification.families.choose import both_flanks
from dbbcal.identification.families.extension import model_context
from dbbcal.identification.families.spec import FittedFamily
from dbbcal.identification.observations import ObservationModel

__all__ = [
    "FAMILY_RTOL",
    "FRICTION_GRID",
    "FRICTION_MIN_GAIN",
    "MIN_GAIN_MM2",
    "NESTED_MIN_TILT_DEG",
    "FamilyBlocks",
    "eligible_friction_levels",
    "family_extensions",
    "fitted_families",
    "keep_accepted",
    "split_families",
    "tool_axis_tilt_deg",
]

MIN_GAIN_MM2 = 1e-8
"""A gain in held-out mean squared error below (0.1 um)^2 is no evidence whatever its
standard error: a tenth of the bar's accuracy (0.7 um), far below any effect worth a
family, far above the rounding of noise-free data (1e-15 mm^2)."""
NESTED_MIN_TILT_DEG = 5.0
"""A family's combinations are judged as nested candidates, whatever their standard
errors, when the tool axis tilts by at least this much over the readings
(:func:`tool_axis_tilt_deg`); below, only its leading combinations within ``max_std_mm``,
as one block (module docstring, step 1). Circles at one planned orientation keep it to
well under a degree; campaigns planned at several tilt it by tens of degrees."""
FAMILY_RTOL = 1e-3
"""A family combination counts when its singular value (its columns projected off the
current model's) is at least this fraction of the largest column of the model, both in
mm-equivalent scaling: below, the geometry already makes the same reading pattern to
within 0.1 % (or the terms move the tool point by nothing measurable here, e.g. a joint
offset about an axis through the tool point)."""


FRICTION_GRID = tuple(np.round(np.arange(0.025, 1.0, 0.05), 3))
"""Quantiles of a net-torque joint's torque estimate's magnitude over the samples tried as
its friction level, beside 0 and ``inf`` (step 5): a level between two samples' torques
is the same column on the samples, so a grid of the samples' own torques loses nothing
but resolution, a twentieth of them (the share of the samples on the load's flank to
within 2.5 %)."""
FRICTION_MIN_GAIN = 1e-3
"""A finite friction level is kept when it lowers the linearised fit's residual sum of
squares by more than this fraction (0.1 %) against the motion's flank (step 5): below,
the choice is rounding or noise of a pattern the motion's flank already makes."""


def tool_axis_tilt_deg(robot, q) -> float:
    """The largest angle (deg) between the tool's z axis at the first of joints ``q``
    (N, n) rad and at any of up to 2000 of them spread evenly (the nominal model's
    ``robot``): 0 for readings at one tool orientation; at least half the spread of the
    tool axis over the readings."""
    q = np.asarray(q, float)
    z = robot.fk(q[::max(1, q.shape[0] // 2000)])[:, :3, 2]
    if not z.shape[0]:
        return 0.0
    angle = np.arctan2(np.linalg.norm(np.cross(z, z[0]), axis=1), z @ z[0])  # no arccos
    return float(np.degrees(angle.max()))


def eligible_friction_levels(context, joint: int, transition_rad: float, torque,
                             levels) -> np.ndarray:
    """(G,) bool: which friction ``levels`` (G,) of net-torque joint ``joint`` (1-based)
    may be chosen (module docstring, step 5): those whose flank state
    (:func:`~dbbcal.identification.families.bases.net_flank_state`, ``torque`` (N,) the
    joint's torque estimate, ``context`` the samples') is on each flank on at least
    :data:`~dbbcal.identification.families.choose.MIN_FLANK_SHARE` of the samples
    (:func:`~dbbcal.identification.families.choose.both_flanks`). ``inf`` gives the
    motion's flank: eligible where the motion term is."""
    return np.array([both_flanks(net_flank_state(context, joint, transition_rad, torque,
                                                 float(f))) for f in levels], bool)


def family_extensions(obs) -> list:
    """The extensions of ``obs`` of group ``"family"``, in their order."""
    return [e for e in getattr(obs, "extensions", ()) if e.group == "family"]


def split_families(obs, rule: str, priors: bool = False):
    """``(model without the families, model with them or None)``: with the default rule,
    no priors and family extensions, the observation model without them and ``obs``
    itself (the selection tries the families on top of the geometry); with priors the
    model without them and None (a MAP fit has no prior for a family); otherwise ``obs``
    and None (the other rules fit every parameter they are given, extensions included)."""
    fams = family_extensions(obs)
    if not fams or rule != "auto":
        return obs, None
    geo = _model_with(obs, [e for e in obs.extensions if e.group != "family"])
    return geo, None if priors else obs


def _model_with(obs, extensions):
    return ObservationModel(obs.robot, obs.blocks, columns=obs.columns,
                            bar_offset=obs.bar_offset, extensions=tuple(extensions))


def _orth(m: np.ndarray, tol: float = 1e-10) -> np.ndarray:
    """Orthonormal columns spanning ``m`` (singular values below ``tol`` of the largest
    dropped)."""
    u, s, _ = np.linalg.svd(m, full_matrices=False)
    return u[:, s > tol * s[0]] if s.size and s[0] > 0 else u[:, :0]


class FamilyBlocks:
    """What the selection asks of the families (module docstring).

    Parameters
    ----------
    obs:
        The observation model with the family extensions.
    lin:
        The selection's :class:`~dbbcal.identification.cross_validation.Linearised`
        problem at ``(x_hat, n_hat)``, its columns scaled by ``scale`` (P,).
    length_scale_mm, max_std_mm:
        L_c and the geometry's tolerance on a combination's standard error (mm).
    nested:
        Every combination of a family as nested candidates (step 1b: the readings tilt
        the tool axis by :data:`NESTED_MIN_TILT_DEG` or more), else the block within
        ``max_std_mm`` (step 1a).
    """

    retry = True
    min_gain_mm2 = MIN_GAIN_MM2

    def __init__(self, obs, lin, *, x_hat, n_hat, scale, length_scale_mm: float,
                 max_std_mm: float, nested: bool = False) -> None:
        self.obs, self.lin = obs, lin
        self.nested = bool(nested)
        self.x_hat, self.n_hat = x_hat, n_hat
        self.scale = np.asarray(scale, float)
        self.lc, self.max_std = float(length_scale_mm), float(max_std_mm)
        self.ext = {e.name: (e, np.arange(sl.start, sl.stop)) for e, sl in
                    zip(obs.extensions, obs._ext_slices, strict=True) if e.group == "family"}
        self.names = list(self.ext)
        self._bases = [_orth(lin.jn[np.ix_(rows, cols)]) for rows, cols in lin.groups
                       if cols.size]
        self._rows = [rows for rows, cols in lin.groups if cols.size]
        self._an = self._project(lin.a)
        self._rn = self._project(lin.rho[:, None])[:, 0]

    def _project(self, c: np.ndarray) -> np.ndarray:
        """``c`` (m, p) with every set-up's fitted nuisance projected out of its rows."""
        out = np.array(c, float)
        for rows, q in zip(self._rows, self._bases, strict=True):
            out[rows] -= q @ (q.T @ out[rows])
        return out

    def block(self, name: str, cand: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
        """The block of family ``name`` on top of the current candidate columns ``cand``
        (m, p) of the linearised problem: ``(columns (m, k), physical directions (P, k),
        record)`` (module docstring, step 1)."""
        if name == "lost_motion" and self.ext[name][0].spec.net_joints:
            self._choose_friction(cand)
        ext, idx = self.ext[name]
        fam = self._an[:, idx]
        cur = self._project(cand)
        q0 = _orth(cur, 1e-12) if cur.shape[1] else cur[:, :0]
        mf = fam - q0 @ (q0.T @ fam)
        big = max(float(np.linalg.norm(fam, axis=0).max(initial=0.0)),
                  float(np.linalg.norm(cur, axis=0).max(initial=0.0)))
        u, sv, vt = np.linalg.svd(mf, full_matrices=False)
        r = int(np.sum(sv > FAMILY_RTOL * big)) if big > 0 else 0
        v = vt[:r].T.copy()
        for i in range(r):                        # the geometry's deterministic sign
            if v[np.argmax(np.abs(v[:, i])), i] < 0:
                v[:, i] *= -1.0
                u[:, i] *= -1.0
        cb = CombinationBasis(scale=np.ones(idx.size), s=sv[:r].copy(), v=v,
                              u=u[:, :r].copy(), length_scale_mm=self.lc)
        z = np.linalg.lstsq(cur, self._rn, rcond=None)[0] if cur.shape[1] else np.zeros(0)
        residual_mm = (self._rn - cur @ z) / self.lin.w
        std = combination_std_hac(cb, self.obs, residual_mm) if r else np.zeros(0)
        within = int(np.sum(std < self.max_std))
        if self.nested:                           # step 1b: every combination, nested
            order = np.argsort(std, kind="stable")
            std, v = std[order], v[:, order]
            k = r
        else:                                     # step 1a: the leading ones within
            bad = np.flatnonzero(~(std < self.max_std))
            k = int(bad[0]) if bad.size else r
        phys = np.zeros((self.scale.size, k))
        phys[idx] = self.scale[idx, None] * v[:, :k]
        rec = {"terms": list(ext.names), "candidates": "nested" if self.nested else "block",
               "combinations": k, "combination_std_mm": [float(s) for s in std],
               "combinations_within_max_std": within}
        tol = f"{1e3 * self.max_std:g} um"
        if k == 0 and self.nested:
            rec["reason"] = (f"no combination of its {idx.size} terms is independent of what "
                             "the model already explains")
        elif k == 0:
            rec["reason"] = (f"no combination of its {idx.size} terms is determined to within "
                             f"{tol} beyond what the model already explains ({r} independent "
                             "of it)")
        elif self.nested:
            rec["reason"] = (f"its {r} combination(s) independent of the model tried as "
                             f"nested candidates, the best determined first ({within} with a "
                             f"standard error below {tol})")
        else:
            rec["reason"] = f"{k} of {r} combination(s) of its {idx.size} terms tried"
        return self.lin.a[:, idx] @ v[:, :k], phys, rec

    def _rebind_lost_motion(self, spec) -> np.ndarray:
        """Bind the lost motion to ``spec``; its columns of the linearised problem, scaled
        (m, k) (and ``lin.a`` and the projected columns updated)."""
        lm, idx = self.ext["lost_motion"]
        lm.with_spec(spec, self.obs)
        _, jk, _ = self.obs.jacobians(self.x_hat, self.n_hat)
        self.lin.a[:, idx] = jk[:, idx] * self.scale[idx]
        self._an[:, idx] = self._project(self.lin.a[:, idx])
        return self._an[:, idx]

    def _choose_friction(self, cand: np.ndarray) -> None:
        """The net-torque terms' friction levels (module docstring, step 5)."""
        lm, idx = self.ext["lost_motion"]
        spec = lm.spec
        net = list(spec.net_joints)
        first = len(spec.joints) + len(spec.torque_joints)
        torques = spec.torques(self.obs.robot, self.obs.q)
        grid = {j: [0.0, *np.quantile(np.abs(torques[j]), FRICTION_GRID), np.inf]
                for j in net}
        context = model_context(self.obs)
        eligible = {j: eligible_friction_levels(context, j, spec.transition_rad,
                                                torques[j], grid[j]) for j in net}
        cols = []                                 # per grid level: (m, k) columns
        for g in range(len(FRICTION_GRID) + 2):
            cols.append(self._rebind_lost_motion(spec.with_friction(
                {j: grid[j][g] for j in net})))
        cur = self._project(cand)
        motion = len(FRICTION_GRID) + 1           # inf: the motion's flank
        ref = {j: motion if eligible[j][motion] or not eligible[j][0] else 0 for j in net}
        choice = dict(ref)

        def level(c: int) -> int:                 # the grid level of column c now
            return choice[net[c - first]] if first <= c < first + len(net) else 0

        for _ in range(2):
            for i, j in enumerate(net):
                k = first + i
                others = [cols[level(c)][:, c] for c in range(len(idx)) if c != k]
                fixed = _orth(np.column_stack([cur, *others]), 1e-12)
                rho = self._rn - fixed @ (fixed.T @ self._rn)
                rss = np.full(len(cols), np.inf)
                for g in np.flatnonzero(eligible[j]):
                    c = cols[g][:, k] - fixed @ (fixed.T @ cols[g][:, k])
                    cc = float(c @ c)
                    rss[g] = float(rho @ rho) - (float(c @ rho) ** 2 / cc if cc > 0 else 0.0)
                best = int(np.argmin(rss))
                r0 = ref[j]
                if not np.isfinite(rss[best]) or (
                        rss[r0] - rss[best] <= FRICTION_MIN_GAIN * rss[r0]):
                    best = r0
                choice[j] = best
        self._rebind_lost_motion(spec.with_friction({j: grid[j][choice[j]] for j in net}))

    def accepted(self, name: str, cols: np.ndarray, cand: np.ndarray) -> None:
        """Family ``name`` was accepted; ``cols`` (P, p) and ``cand`` (m, p) the model's
        physical directions and columns with it (module docstring, step 4)."""
        if name != "compliance" or "lost_motion" not in self.ext:
            return
        z = np.linalg.lstsq(self._project(cand), self._rn, rcond=None)[0]
        ext, idx = self.ext[name]
        values = (cols @ z)[idx] + self.obs.x0()[idx]
        lm, lm_idx = self.ext["lost_motion"]
        if not _follow_compliance(self.obs, ext, lm, values):
            return
        _, jk, _ = self.obs.jacobians(self.x_hat, self.n_hat)
        self.lin.a[:, lm_idx] = jk[:, lm_idx] * self.scale[lm_idx]
        self._an[:, lm_idx] = self._project(self.lin.a[:, lm_idx])


def _follow_compliance(obs, compliance, lost_motion, values) -> bool:
    """Give the lost motion's gravity-loaded flanks the fitted compliance's torque (a
    joint whose fitted deflection pattern is zero, or, on a net-torque term, one with a
    value that is not positive, keeps its equal weights); False when no flank follows a
    torque."""
    spec = lost_motion.spec
    if not (spec.torque_joints or spec.net_joints):
        return False
    w = dict(zip(compliance.spec.pairs, values[:len(compliance.spec.pairs)], strict=True))
    tp = {}
    for j in (*spec.torque_joints, *spec.net_joints):
        pw = spec.torque_points[j]
        fitted = tuple((p, float(w.get((j, p), 0.0))) for p, _ in pw)
        usable = (all(v > 0.0 for _, v in fitted) if j in spec.net_joints
                  else any(v != 0.0 for _, v in fitted))
        tp[j] = fitted if usable else pw
    lost_motion.with_spec(replace(spec, torque_points=tp), obs)
    return True


def keep_accepted(obs, fit):
    """The observation model with only the families the selection accepted
    (``fit.families``), and ``fit`` restricted to its parameters (the fitted values,
    the basis, the combinations' loadings, the last Jacobian's point): the families
    refused are no part of the result or of the model file. Returns the model (``obs``
    itself when every family was accepted)."""

    keep = [e for e in obs.extensions if e.group != "family" or e.name in fit.families]
    if len(keep) == len(obs.extensions):
        return obs
    final = _model_with(obs, keep)
    names = list(obs.param_names)
    idx = np.array([names.index(n) for n in final.param_names], int)
    fit.x = fit.x[idx]
    fit.basis_matrix = fit.basis_matrix[idx]
    fit.basis = replace(fit.basis, scale=fit.basis.scale[idx], v=fit.basis.v[idx])
    fit.names = list(final.param_names)
    if fit.last_jac:
        fit.last_jac = dict(fit.last_jac, x=fit.last_jac["x"][idx])
    return final


def fitted_families(obs, result) -> list:
    """The :class:`~dbbcal.identification.families.spec.FittedFamily` of every family
    extension of ``obs`` at ``result`` (values and standard errors in the family's units)."""
    out = []
    names = list(result.param_names)
    fitted = _combinations_fitted(result)
    for e in family_extensions(obs):
        if not hasattr(e, "spec"):
            continue                        # a family of the caller's own (no model table)
        i = np.array([names.index(n) for n in e.names], int)
        out.append(FittedFamily(spec=e.spec, values=np.asarray(result.identified_values)[i],
                                std=np.asarray(result.std)[i],
                                combinations_fitted=fitted.get(e.name)))
    return out


def _combinations_fitted(result) -> dict[str, int]:
    """``{family: combinations fitted}`` of the accepted families, from the selection's
    records (the last accepted attempt of each); {} without them."""
    cf = getattr(result, "combination_fit", None)
    records = (getattr(cf, "cv", None) or {}).get("families") or []
    return {r["family"]: int(r["combinations_fitted"]) for r in records
            if r.get("accepted") and "combinations_fitted" in r}
