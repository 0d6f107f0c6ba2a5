"""The selection: which candidate the data support, by cross-validation (issue 20).

:func:`select` is what the default fit (:mod:`dbbcal.identification.default_fit`) runs
after the noise estimate, and what the parameter families build on:

1. **Candidates to the structural rank.** The nested candidates are 0 (nominal), 1, ...,
   r combinations of the basis (:mod:`dbbcal.identification.combinations`), r its
   structural rank. The noise rule orders them (by standard error at the noise of the
   data) and labels them (within ``max_std_mm`` or not); it does not end the list.
2. **Folds that can judge** (:mod:`dbbcal.identification.cv_folds`): leave one set-up out
   when the campaign has at least 8 set-ups and leaving any one out keeps the rank of
   every candidate; otherwise folds blocked within set-ups.
3. **The one-standard-error rule.** Fold f's error of candidate k is its held-out sum of
   squares ``S_fk`` (mm^2: the fold's linearised refit evaluated on the nonlinear model,
   :mod:`~dbbcal.identification.cross_validation`); the CV error is
   ``CV_k = sum_f S_fk / n`` (n held-out readings, reported as its root, the held-out
   RMS). With ``b`` the candidate of lowest CV error
   and ``d_f = S_fk - S_fb`` the paired per-fold differences, the standard error of
   ``CV_k - CV_b`` is ``sqrt(F) std(d_f) / n`` (F folds, ``std`` with ``F - 1``
   degrees of freedom). The chosen candidate is the smallest k with
   ``CV_k <= CV_b + SE_k``. Fewer than 8 folds: nothing is chosen (the rule needs them).
4. **Families** (``group="family"`` extensions), in the order given: each family's
   combinations beyond the chosen geometry and the families accepted before it
   (:class:`~dbbcal.identification.families.trial.FamilyBlocks`: nested candidates over
   several tool orientations, one block within ``max_std_mm`` at one) are judged on the
   same folds by the rule of step 3 beside the model without it; it is accepted when the
   rule takes one of them (the smaller model is kept when it is within one standard
   error of the larger). When one was accepted, those refused are tried once
   more in the same order. Then the geometric candidates are chosen again by the rule of
   step 3 with the accepted families' columns in every candidate
   (``trust.cross_validation.geometry_given_families``): what the families explain was
   misfit when the geometry was chosen without them, and a geometric combination that
   only stood in for a family is no longer supported.
5. **Fail closed**: the chosen model is applied only if its held-out error is below the
   nominal model's (candidate 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dbbcal.identification.combinations import _setup_rows
from dbbcal.identification.cross_validation import FoldSolver, nonlinear_fold_errors
from dbbcal.identification.cv_folds import (
    MIN_FOLDS,
    blocked_folds,
    leave_setups_out,
    pose_units,
)

__all__ = ["RULE", "Selection", "choose_folds", "one_se_rule", "select"]

RULE = ("the smallest candidate whose cross-validated error is within one standard error "
        "of the lowest; the standard error is that of the paired per-fold differences of "
        "the held-out sums of squares, sqrt(F) std(d_f) / n, over at least "
        f"{MIN_FOLDS} folds")


def one_se_rule(sse: np.ndarray, n: int) -> dict:
    """The rule of the module docstring on held-out sums of squares ``sse`` (F, C), mm^2,
    over ``n`` held-out readings: ``{"best", "chosen", "cv_mse", "se_mse", "within"}``."""
    n_f = sse.shape[0]
    cv = sse.sum(axis=0) / n
    best = int(np.argmin(cv))
    d = sse - sse[:, [best]]
    se = np.sqrt(n_f) * d.std(axis=0, ddof=1) / n if n_f > 1 else np.full(cv.size, np.inf)
    se[best] = 0.0
    within = cv <= cv[best] + se
    return {"best": best, "chosen": int(np.flatnonzero(within)[0]), "cv_mse": cv,
            "se_mse": se, "within": within}


def choose_folds(obs, lin, m_all: np.ndarray, rank_tol: float, tau_by_setup: dict):
    """``(plan, solver, solution)``: leave one set-up out when there are at least
    :data:`MIN_FOLDS` set-ups and no fold lowers a candidate's rank, else blocked folds
    (module docstring); ``solution`` the fold refits of every prefix of ``m_all``."""
    prefixes = list(range(m_all.shape[1] + 1))
    loso = leave_setups_out(obs)
    why = ""
    if len(loso.folds) >= MIN_FOLDS:
        solver = FoldSolver(lin, loso, rank_tol)
        sol = solver.solve(m_all, prefixes)
        low = sol["lowers_rank"]
        if not low.any():
            loso.reason += ", and leaving any one out keeps the rank of every candidate"
            return loso, solver, sol
        f, j = np.argwhere(low)[0]
        name = loso.folds[f].name
        what = name if name.startswith("poses fold ") else f"set-up {name!r}"
        why = (f"leaving {what} out lowers the rank of candidate "
               f"{prefixes[j]} (and of {int(low.any(axis=0).sum())} candidates in all)")
    elif pose_units(obs):
        why = f"{loso.reason}: {len(loso.folds)} folds, fewer than {MIN_FOLDS}"
    else:
        why = (f"the campaign has {len(loso.folds)} set-up(s) (those over the same poses "
               f"counted once), fewer than {MIN_FOLDS}")
    plan = blocked_folds(obs, tau_by_setup, reason=why + ": folds blocked within set-ups")
    solver = FoldSolver(lin, plan, rank_tol)
    return plan, solver, solver.solve(m_all, prefixes)


@dataclass
class Selection:
    """What :func:`select` found (module docstring). ``chosen`` the number of geometric
    combinations, ``families`` the accepted family names, ``columns`` (P, p) the physical
    directions of the chosen model (combinations then family parameters), ``fold_models``
    the fold solutions of the chosen model (considered-parameter vectors), ``cv`` the
    JSON record, ``held_out_residual`` (m,) every row's nonlinear held-out residual, mm."""

    chosen: int
    families: list[str]
    columns: np.ndarray
    applied: bool
    reason: str
    cv: dict = field(default_factory=dict)
    fold_models: list = field(default_factory=list, repr=False)
    held_out_residual: np.ndarray | None = field(default=None, repr=False)


def _curve(sol: dict, rule: dict, labels: list[str], lowers: np.ndarray) -> list[dict]:
    out = []
    for j, label in enumerate(labels):
        fold_rms = np.sqrt(sol["sse"][:, j] / np.maximum(sol["readings"], 1))
        out.append({"candidate": j, "label": label,
                    "cv_rms_mm": float(np.sqrt(rule["cv_mse"][j])),
                    "cv_mse_mm2": float(rule["cv_mse"][j]),
                    "se_of_difference_to_best_mm2": float(rule["se_mse"][j]),
                    "within_one_se_of_best": bool(rule["within"][j]),
                    "fold_rms_mm": [float(x) for x in fold_rms],
                    "fold_spread_mm": {"min": float(fold_rms.min()),
                                       "max": float(fold_rms.max()),
                                       "std": float(fold_rms.std(ddof=1))
                                       if fold_rms.size > 1 else 0.0},
                    "folds_lowering_rank": [int(f) + 1 for f in np.flatnonzero(lowers[:, j])]})
    return out


def _family_trials(obs, solver, families, base, n, x0, fold_args) -> tuple[list, list, list]:
    """Families tried in order on top of the chosen combinations (module docstring):
    ``(accepted names, records, the accepted model's (columns, candidate, sse))``."""
    accepted, records = [], []
    cols, cand, cur_sse = base
    pending = list(families.names)
    for attempt in (1, 2):
        refused = []
        for name in pending:
            c_f, phys, info = families.block(name, cand)
            rec = {"family": name, "attempt": attempt, "accepted": False,
                   "combinations_fitted": 0,
                   "cv_rms_without_mm": float(np.sqrt(cur_sse.sum() / n)),
                   "cv_rms_with_mm": None, "se_of_difference_mm2": None,
                   "cv_mse_gain_mm2": None, "folds_lowering_rank": [], **info}
            records.append(rec)
            if c_f.shape[1] == 0:
                refused.append(name)
                continue
            j, sse = _judge_family(obs, solver, families, rec, (cols, cand, cur_sse), c_f,
                                   phys, n, x0, fold_args)
            if j:
                accepted.append(name)
                cols, cand = np.hstack([cols, phys[:, :j]]), np.hstack([cand, c_f[:, :j]])
                cur_sse = sse
                families.accepted(name, cols, cand)
            else:
                refused.append(name)
        # what the accepted families explain no longer counts as noise: those refused
        # are tried once more, in the same order
        if not families.retry or not refused or len(refused) == len(pending):
            break
        pending = refused
    return accepted, records, [cols, cand, cur_sse]


def _judge_family(obs, solver, families, rec, base, c_f, phys, n, x0, fold_args
                  ) -> tuple[int, np.ndarray]:
    """The candidates 0 (without the family) and 1, ..., r (nested) or r (the block) of a
    family's columns ``c_f`` on top of ``base`` judged by the rule of step 3: ``(the
    number of its combinations accepted (0: refused), the fold errors (F,) of the
    candidate recorded)``; fills the trial's record ``rec``."""
    cols, cand, cur_sse = base
    r, p0 = c_f.shape[1], cand.shape[1]
    new_cand, new_cols = np.hstack([cand, c_f]), np.hstack([cols, phys])
    ks = list(range(1, r + 1)) if families.nested else [r]
    lin = solver.solve(new_cand, [p0 + k for k in ks])
    models = [[x0 + new_cols[:, :p0 + k] @ zj for k, zj in zip(ks, zf, strict=True)]
              for zf in lin["z"]]
    sse = nonlinear_fold_errors(obs, solver.plan, *fold_args, models)["sse"]
    rule = one_se_rule(np.column_stack([cur_sse, sse]), n)
    cv = rule["cv_mse"]
    c = int(rule["chosen"]) or 1 + int(np.argmin(cv[1:]))  # refused: the best shown
    j = ks[c - 1]
    gain = float(cv[0] - cv[c])
    ok = rule["chosen"] > 0 and gain > families.min_gain_mm2
    rec.update(accepted=bool(ok), combinations_fitted=j if ok else 0,
               cv_rms_with_mm=float(np.sqrt(cv[c])),
               candidates_combinations=[0, *ks],
               cv_rms_by_combinations_mm=[float(np.sqrt(v)) for v in cv],
               within_one_se_of_best=[bool(w) for w in rule["within"]],
               se_of_difference_mm2=float(max(rule["se_mse"][0], rule["se_mse"][c])),
               cv_mse_gain_mm2=gain,
               folds_lowering_rank=[int(f) + 1 for f in
                                    np.flatnonzero(lin["lowers_rank"][:, c - 1])])
    rec["reason"] += (f"; held-out RMS {1e3 * rec['cv_rms_without_mm']:.4g} -> "
                      f"{1e3 * rec['cv_rms_with_mm']:.4g} um with {j} of {r}, gain "
                      f"{gain:.3g} mm^2 {'more' if ok else 'not more'} than one standard "
                      f"error ({rec['se_of_difference_mm2']:.3g} mm^2)")
    return (j if ok else 0), sse[:, c - 1]


def _geometry_given_families(obs, solver, basis, m_all, base, k, x0, fold_args, n):
    """The geometric candidates chosen again with the accepted families' columns in
    every candidate (module docstring, step 4): ``{"k", "base", "record"}``."""
    n_geo = k
    fam_cand, fam_phys = base[1][:, n_geo:], base[0][:, n_geo:]
    c = np.hstack([fam_cand, m_all])
    nf = fam_cand.shape[1]
    prefixes = [nf + j for j in range(m_all.shape[1] + 1)]
    lin = solver.solve(c, prefixes)
    models = []
    for zf in lin["z"]:
        row = []
        for j, z in enumerate(zf):
            cols = np.hstack([fam_phys, basis.physical(j)])
            row.append(x0 + cols @ z)
        models.append(row)
    sse = nonlinear_fold_errors(obs, solver.plan, *fold_args, models)["sse"]
    rule = one_se_rule(sse, n)
    j = rule["chosen"]
    record = {"chosen": int(j), "best": int(rule["best"]), "before": int(k),
              "cv_rms_mm": [float(np.sqrt(v)) for v in rule["cv_mse"]],
              "within_one_se_of_best": [bool(w) for w in rule["within"]]}
    new_base = [np.hstack([basis.physical(j), fam_phys]),
                np.hstack([m_all[:, :j], fam_cand]), sse[:, j]]
    return {"k": int(j), "base": new_base, "record": record}


def select(obs, lin, basis, *, x0, n0, n_hat, free, rank_tol: float, tau_by_setup: dict,
           labels: list[str], families=None) -> Selection:
    """Choose among the candidates (module docstring).

    ``lin`` the :class:`~dbbcal.identification.cross_validation.Linearised` problem,
    ``basis`` the ordered :class:`~dbbcal.identification.combinations.CombinationBasis`
    (all its r combinations are candidates), ``labels`` (r + 1) one per candidate,
    ``families`` what the parameter families give the trial (names in the order of trial,
    each family's block of candidate columns, what follows an acceptance:
    :class:`~dbbcal.identification.families.trial.FamilyBlocks`), or None.
    """
    m_all = lin.a @ basis.v
    plan, solver, sol = choose_folds(obs, lin, m_all, rank_tol, tau_by_setup)
    fold_args = (n_hat, free)
    models = [[x0 + basis.physical(k) @ zk for k, zk in enumerate(zf)] for zf in sol["z"]]
    nl = nonlinear_fold_errors(obs, plan, *fold_args, models)
    n = int(sol["readings"].sum())
    rule = one_se_rule(nl["sse"], n)
    sol = dict(sol, sse=nl["sse"])
    cv = {"rule": RULE, "folds": plan.to_json_dict(),
          "curve": _curve(sol, rule, labels, sol["lowers_rank"]),
          "best": rule["best"], "chosen": rule["chosen"],
          "candidates_rms_mm": {int(j): float(np.sqrt(v))
                                for j, v in enumerate(rule["cv_mse"])}}
    k = rule["chosen"]
    chosen_models = [m[k] for m in models]
    residual = [r[k] for r in nl["residual"]]
    base = [basis.physical(k), m_all[:, :k], nl["sse"][:, k]]
    accepted: list[str] = []
    if families is not None and families.names and len(plan.folds) >= MIN_FOLDS:
        accepted, cv["families"], base = _family_trials(obs, solver, families, base, n, x0,
                                                        fold_args)
        if accepted:
            regeo = _geometry_given_families(obs, solver, basis, m_all, base, k, x0,
                                             fold_args, n)
            cv["geometry_given_families"] = regeo["record"]
            k, base = regeo["k"], regeo["base"]
            zs = solver.solve(base[1], [base[1].shape[1]])["z"]
            chosen_models = [x0 + base[0] @ z[0] for z in zs]
            residual = [r[0] for r in nonlinear_fold_errors(
                obs, plan, *fold_args, [[m] for m in chosen_models])["residual"]]
    sel = Selection(k, accepted, base[0], False, "", cv, chosen_models)
    if len(plan.folds) < MIN_FOLDS:
        why = plan.reason or "too few held-out units"
        sel.reason = (f"only {len(plan.folds)} fold(s) can be formed ({why}); the rule "
                      f"needs {MIN_FOLDS}: no change is applied")
        return _record(sel, cv)
    if base[0].shape[1] == 0:
        sel.reason = ("no candidate lowers the cross-validated (held-out) error by more "
                      "than one standard error below the nominal model's: no change is "
                      "applied")
        return _record(sel, cv)
    after = np.full(obs.n_rows, np.nan)
    before = np.full(obs.n_rows, np.nan)
    for (idx, e), (_, e0) in zip(residual, (r[0] for r in nl["residual"]), strict=True):
        after[idx], before[idx] = e, e0
    sel.held_out_residual = after
    _held_out_record(obs, plan, {"after": after, "before": before}, cv)
    b_rms, a_rms = cv["held_out_rms_mm"]["before"], cv["held_out_rms_mm"]["after"]
    what = f"{k} combination(s)" + (f" and {', '.join(accepted)}" if accepted else "")
    if a_rms < b_rms:
        sel.applied = True
        sel.reason = (f"held-out RMS {1e3 * b_rms:.4g} -> {1e3 * a_rms:.4g} um with {what} "
                      f"({len(cv['setups_worse'])} of {len(cv['by_setup'])} set-ups worse; "
                      f"{len(plan.folds)} folds, {plan.kind})")
    else:
        sel.reason = (f"the cross-validated error is not lower than the nominal's "
                      f"({1e3 * b_rms:.4g} -> {1e3 * a_rms:.4g} um held out with {what}): "
                      "no change is applied")
    return _record(sel, cv)


def _record(sel: Selection, cv: dict) -> Selection:
    cv["applied"] = bool(sel.applied)
    cv["reason"] = sel.reason
    cv["chosen_families"] = list(sel.families)
    return sel


def _held_out_record(obs, plan, scores: dict, cv: dict) -> None:
    """``held_out_rms_mm``, ``by_setup`` and ``setups_worse`` of the nonlinear check."""
    a, b = scores["after"], scores["before"]
    ok = np.isfinite(a) & np.isfinite(b)
    by_setup = {}
    for name, rows in _setup_rows(obs):
        idx = np.arange(obs.n_rows)[rows]
        idx = idx[ok[idx]]
        if idx.size:
            by_setup[name] = {"before_mm": _rms(b[idx]), "after_mm": _rms(a[idx]),
                              "readings": int(idx.size)}
    cv["held_out_rms_mm"] = {"before": _rms(b[ok]), "after": _rms(a[ok])}
    cv["by_setup"] = by_setup
    cv["setups_worse"] = [n for n, d in by_setup.items() if d["after_mm"] > d["before_mm"]]
    cv["method"] = (f"{plan.kind}; fold refits linearised at the full solution; every "
                    "set-up's centre fitted on the fold's training readings (on its own "
                    "readings when the fold holds all of it out)")
    if pose_units(obs):
        cv["method"] += ("; pose data K-fold by pose (every point of a pose in one fold), "
                         "each station's placement fitted on the fold's training poses")


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e * e))) if e.size else 0.0
