"""What each error source contributes to a circle test, ranked: one joint least-squares fit
of the effects' radial signatures.

Every candidate effect is a :class:`EffectTerm`: its radial signature, the (N, k) change of
the bar reading per unit of each of its k parameters (a joint's lost motion, a
harmonic of the bar angle, ...), built by :mod:`dbbcal.metrology.circle_signatures`.
:func:`rank_effects` fits all terms at once to the radial deviation d (N,) (bar reading
minus nominal, mm):

1. the columns are scaled to unit norm and factored by QR with column pivoting
   (``scipy.linalg.qr``); a term whose signature lies (numerically) within the others'
   is not determined by these data: its *independence*, the norm of the part of a unit
   column orthogonal to every other column (``1 / sqrt((R^-1 R^-T)_kk)``), is below
   :data:`MIN_INDEPENDENCE`. The least independent such term is left out and the fit
   repeated, and the report names the terms its signature lies within;
2. the coefficients are the least-squares solution of the kept columns, by the same QR;
3. each term's **contribution** is its columns times its coefficients, and its size the
   RMS of that contribution, in um. Because every term is fitted with the others, a
   signature two effects share is given to one of them, or split between them, never
   counted twice (fitting them one at a time would give the shared part to each). The
   contributions add up to the fitted profile; their RMS values do not add (the
   contributions are not orthogonal), and the peak-to-valley G of the circle is no sum of
   them either;
4. each term's **unique** part is the RMS it explains beyond all the others together:
   ``sqrt((SS without it - SS with it) / N)``, i.e. ``sqrt(x^T M^-1 x / N)`` with M its
   block of ``(A^T A)^-1``. When the unique part is much smaller than the contribution the
   term shares its signature with others and the report says with which;
5. parameter standard errors are ``s * sqrt(diag((A^T A)^-1))`` with ``s`` the residual
   RMS (degrees of freedom N - p): they treat what the model leaves as white noise, which
   it rarely is, so they are a lower bound. A term is *significant* when
   ``x^T M^-1 x / s^2`` exceeds the chi-square quantile of :data:`SIGNIFICANCE` (0.999)
   with k degrees of freedom. It is *found* when it is significant and its unique part is at
   least half the residual RMS (:data:`FOUND_FRACTION`): less could be the misfit of the
   other terms (what the model does not describe exactly) rather than this effect, and the
   residual measures that misfit. (On the virtual cell, the terms that take up another
   effect's misfit explain alone at most 0.4 times the residual.)

Items are ranked by their contribution's RMS (largest first). Nuisance terms (the
centre-ball offset, the set-up) are fitted but not ranked.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import qr
from scipy.special import chdtri

from dbbcal.errors import InputError
from dbbcal.reprs import compact_repr

__all__ = ["MIN_INDEPENDENCE", "SIGNIFICANCE", "EffectRanking", "EffectTerm", "RankedItem",
           "rank_effects", "ranked"]

MIN_INDEPENDENCE = 1e-3
"""Smallest independence of a kept column: below it the column's coefficient is at least
1e3 times more sensitive to the data than with an orthogonal signature (a variance
inflation of 1e6), and the term is reported as not determined."""
SIGNIFICANCE = 0.999
"""Confidence of the chi-square test that calls a term significant."""
FOUND_FRACTION = 0.5
"""A term is found when what it explains alone is at least this fraction of the residual
RMS (module docstring, step 5)."""


@dataclass(frozen=True)
class EffectTerm:
    """One candidate effect and its radial signature.

    Attributes
    ----------
    key:
        Unique id, e.g. ``"lost_motion:2"``.
    effect:
        What it is, as the list names it (``"lost motion"``, ``"squareness"``, ...).
    columns:
        (N, k) change of the bar reading (mm) per unit of each parameter.
    params:
        (name, unit, factor) per reported value: the value in ``unit`` is ``factor`` times
        the coefficient (e.g. a joint angle coefficient in rad shown in arcmin), or times
        ``param_map @ coefficients`` when a map is given.
    how:
        How the term was found (its model and where its signature comes from).
    joint:
        1-based joint, or None for an effect of the circle as a whole.
    nuisance:
        Fitted but not ranked (the centre-ball offset).
    """

    key: str
    effect: str
    columns: np.ndarray
    params: tuple[tuple[str, str, float], ...]
    how: str
    joint: int | None = None
    nuisance: bool = False
    param_map: np.ndarray | None = None
    """(values, k): reported values from the k coefficients (e.g. per-joint lags from
    contrasts that sum to zero); None: one value per coefficient."""
    summary: Callable | None = field(default=None, compare=False)
    """``summary(values) -> str``: the item in a few words (values as in RankedItem)."""
    offset: np.ndarray | None = None
    """(N,) a fixed part of the term's contribution (mm), not fitted: the term is then the
    linearisation ``offset + columns @ p`` of a model not linear in p (lost motion)."""


@dataclass(frozen=True)
class RankedItem:
    """One effect of the ranked list (sizes in um).

    ``rms_um``: RMS of its fitted contribution; ``unique_rms_um``: what it explains
    beyond all others; ``values``: (name, value, standard error, unit) per parameter;
    ``shares_with``: effects whose signatures overlap its own (their names), when the
    unique part is less than half the contribution; ``significant``: the chi-square
    test of the module docstring.
    """

    __repr__ = compact_repr

    key: str
    effect: str
    joint: int | None
    rms_um: float
    unique_rms_um: float
    values: tuple[tuple[str, float, float, str], ...]
    significant: bool
    how: str
    shares_with: tuple[str, ...] = ()
    summary: str = ""
    status: str = "found"
    """``"found"``, or why the item is not counted as found (``"not significant"``, a
    lost motion of negative width, ...)."""
    joints: tuple[int, ...] = ()
    """The joints of a group item (one effect of several joints told apart from the others
    only together); () otherwise."""

    @property
    def label(self) -> str:
        if self.joints:
            return f"{self.effect}, joints {', '.join(map(str, self.joints))} together"
        return self.effect if self.joint is None else f"{self.effect}, joint {self.joint}"

    def to_dict(self) -> dict:
        return {"effect": self.effect, "joint": self.joint, "key": self.key,
                "rms_um": self.rms_um, "unique_rms_um": self.unique_rms_um,
                "parameters": [{"name": n, "value": v, "std": s, "unit": u}
                               for n, v, s, u in self.values],
                "significant": self.significant, "how": self.how,
                "shares_with": list(self.shares_with), "summary": self.summary,
                "status": self.status, "joints": list(self.joints)}


@dataclass(frozen=True)
class EffectRanking:
    """The ranked list of one circle or set-up.

    ``items`` the found ones largest first, then those not found (``status``);
    ``not_determined`` ``[(label, why)]``; ``residual_rms_um``
    what the fit leaves; ``deviation_rms_um`` the RMS of the deviation with the nuisance
    terms (centre offset) removed, the figure the items share out; ``samples``; ``method``
    how the sizes were computed; ``notes``.
    """

    __repr__ = compact_repr

    items: list[RankedItem]
    not_determined: list[tuple[str, str]]
    residual_rms_um: float
    deviation_rms_um: float
    samples: int
    method: str
    notes: list[str] = field(default_factory=list)

    @property
    def found(self) -> list[RankedItem]:
        """The items found, largest first."""
        return [it for it in self.items if it.status == "found"]

    def item(self, key: str) -> RankedItem:
        for it in self.items:
            if it.key == key:
                return it
        raise KeyError(key)

    def to_dict(self) -> dict:
        return {"items": [it.to_dict() for it in self.items],
                "not_determined": [{"effect": e, "why": w} for e, w in self.not_determined],
                "residual_rms_um": self.residual_rms_um,
                "deviation_rms_um": self.deviation_rms_um, "samples": self.samples,
                "method": self.method, "notes": list(self.notes)}


METHOD = ("all effects fitted together by linear least squares (QR of the column-normalised "
          "signatures): a signature two effects share is counted once; size = RMS of each "
          "effect's fitted contribution (these do not add, and G is no sum of them); "
          "'alone' = what it explains beyond all the others")


def _groups(items, kept, a, x, cov, owner, s2, resid_rms, n) -> list[RankedItem]:
    """Group items: per effect, the joints' items that are significant but not found alone
    (their unique part within the residual) and share their signatures with each other
    (joints that reverse or turn together), told apart from the rest only together. A
    group is found when what the joints explain together beyond all the others is at least
    the residual RMS; its members then say so."""
    pending = {it.label: it for it in items if it.joint is not None and it.significant
               and it.status.startswith("what it explains alone")}
    out, seen = [], set()
    for label, it in pending.items():
        if label in seen:
            continue
        group, todo = [], [label]
        while todo:
            cur = todo.pop()
            if cur in seen or cur not in pending or pending[cur].effect != it.effect:
                continue
            seen.add(cur)
            group.append(pending[cur])
            todo += list(pending[cur].shares_with)
        if len(group) < 2:
            continue
        group.sort(key=lambda g: g.joint)
        keys = {g.key for g in group}
        sel = np.isin(owner, [k for k, t in enumerate(kept) if t.key in keys])
        xk = x[sel]
        ss_unique = float(xk @ np.linalg.solve(cov[np.ix_(sel, sel)], xk))
        offsets = sum((t.offset for t in kept if t.key in keys and t.offset is not None),
                      np.zeros(n))
        contrib = a[:, sel] @ xk + offsets
        unique = math.sqrt(max(ss_unique, 0.0) / n)
        significant = bool(s2 == 0 or ss_unique / s2 > chdtri(sel.sum(), 1 - SIGNIFICANCE))
        if not (significant and unique >= FOUND_FRACTION * resid_rms):
            continue
        prefix = group[0].key.split(":")[0]
        out.append(RankedItem(
            f"{prefix}:" + "+".join(str(g.joint) for g in group), it.effect, None,
            1e3 * float(np.sqrt(np.mean(contrib**2))), 1e3 * unique,
            tuple(v for g in group for v in g.values), True,
            group[0].how + "; these joints' signatures are alike on this circle, so they "
            "are told apart from the other effects only together",
            summary="; ".join(f"joint {g.joint}: {g.summary}" for g in group),
            joints=tuple(g.joint for g in group)))
    return out


def ranked(items: list[RankedItem]) -> list[RankedItem]:
    """Found items by size (largest first), then the others by size."""
    return sorted(items, key=lambda it: (it.status != "found", -it.rms_um))


def _independence(r: np.ndarray) -> np.ndarray:
    """Per column of the R factor of unit columns: 1 / sqrt(diag(R^-1 R^-T))."""
    rinv = np.linalg.solve(r, np.eye(r.shape[0]))
    return 1.0 / np.sqrt(np.einsum("ij,ij->i", rinv, rinv))


def _factor(a: np.ndarray):
    """Pivoted QR of the unit-norm columns of ``a``: (q, r, perm, norms)."""
    norms = np.linalg.norm(a, axis=0)
    q, r, perm = qr(a / norms, mode="economic", pivoting=True)
    return q, r, perm, norms


def _prune(terms: list[EffectTerm]) -> tuple[list[EffectTerm], list[tuple[str, str]], tuple]:
    """Leave out terms without a signature, then, one at a time, the least independent
    non-nuisance term below :data:`MIN_INDEPENDENCE` (module docstring, step 1). Returns
    the terms kept, those dropped [(label, why)] and the kept terms' ``(a, owner)`` of
    :func:`_stack` with their :func:`_factor` (None when none is kept)."""
    dropped = []
    factored = None
    kept = []
    for t in terms:
        if not np.any(np.abs(t.columns) > 0):
            dropped.append((_label(t), "no signature on the bar: it does not move the ball "
                            "radially on these samples"))
        else:
            kept.append(t)
    while kept:
        a, owner = _stack(kept)
        factored = (a, owner, *_factor(a))
        r, perm = factored[3], factored[4]
        diag = np.abs(np.diag(r))
        singular = np.flatnonzero(diag <= 1e-12 * diag.max())
        worst, worst_ind = None, MIN_INDEPENDENCE
        if singular.size:
            # exactly dependent columns (pivoting puts them last): leave out the term of
            # the last such column that is not a nuisance
            for i in singular[::-1]:
                k = int(owner[perm[i]])
                if not kept[k].nuisance:
                    worst, worst_ind = k, 0.0
                    break
            if worst is None:
                raise InputError("rank_effects: the nuisance terms are dependent on these "
                                 "samples (too few, or all at one angle).")
        else:
            ind = np.empty(a.shape[1])
            ind[perm] = _independence(r)
            for k, t in enumerate(kept):
                v = float(ind[owner == k].min())
                if not t.nuisance and v < worst_ind:
                    worst, worst_ind = k, v
        if worst is None:
            break
        factored = None
        term = kept.pop(worst)
        within = "; ".join(_overlapping(term, kept)) or "the others"
        dropped.append((_label(term), f"not determined by these data: its signature lies "
                        f"within that of {within} (independence {worst_ind:.1e})"))
    return kept, dropped, factored


def _overlapping(term: EffectTerm, others: list[EffectTerm], stacked=None) -> list[str]:
    """The (at most 3) other terms that reproduce most of ``term``'s signature: the
    largest coefficient norms of its unit columns regressed on theirs. ``stacked``:
    their ``(a, owner)`` of :func:`_stack` when known (the same values)."""
    a, owner = _stack(others) if stacked is None else stacked
    coef, *_ = np.linalg.lstsq(a / np.linalg.norm(a, axis=0), term.columns, rcond=None)
    weight = np.array([np.linalg.norm(coef[owner == k]) for k in range(len(others))])
    top = [others[k] for k in np.argsort(weight)[::-1][:3] if weight[k] > 0.1 * weight.max()]
    return [_label(t) for t in top]


SURE_FACTOR = 1e3
""":func:`_shares_from_covariance` decides only where its weights are this many times
``kappa_F^2 eps`` apart (``kappa_F = ||R||_F ||R^-1||_F`` of the unit columns, an upper
bound of their condition number): the weights differ from the regression's by at most
1 % of ``kappa_F^2 eps`` on the example and designed campaigns (measured), so this leaves
a factor of 1e5."""


def _shares_from_covariance(k: int, others: list[EffectTerm], owner: np.ndarray,
                            cov_s: np.ndarray, norms: np.ndarray, sure: float
                            ) -> list[str] | None:
    """:func:`_overlapping` of the kept term ``k`` from the fit's covariance of the unit
    columns ``cov_s`` (p, p) instead of a regression per term: the coefficients of a
    block T on the others O are ``-M_OT M_TT^-1`` for M the inverse Gram matrix, which
    the fit has. They carry up to ``kappa^2 eps`` of rounding more than the regression's,
    so the names are given only when every comparison that makes them (the order of the
    first three weights, the next one, the cut at a tenth of the largest) is apart by
    more than ``sure`` times the largest weight; else None (the caller regresses)."""
    sel = owner == k
    rest = ~sel
    m_tt = cov_s[np.ix_(sel, sel)]
    coef = -np.linalg.solve(m_tt, cov_s[np.ix_(sel, rest)]).T * norms[sel]
    rows = np.sum(coef * coef, axis=1)
    starts = np.flatnonzero(np.r_[True, np.diff(owner[rest]) != 0])
    weight = np.sqrt(np.add.reduceat(rows, starts))
    order = np.argsort(weight)[::-1]
    top = weight[order]
    if top.size == 0 or not top[0] > 0:
        return None
    margin = 2.0 * sure * top[0]
    out = []
    for i in range(min(3, top.size)):
        if abs(top[i] - 0.1 * top[0]) <= margin:
            return None
        if top[i] < 0.1 * top[0]:
            break
        if i + 1 < top.size and top[i] - top[i + 1] <= margin:
            return None
        out.append(_label(others[order[i]]))
    return out


def _label(t: EffectTerm) -> str:
    return t.effect if t.joint is None else f"{t.effect}, joint {t.joint}"


def _stack(terms: list[EffectTerm]) -> tuple[np.ndarray, np.ndarray]:
    a = np.column_stack([t.columns for t in terms])
    owner = np.concatenate([np.full(t.columns.shape[1], k) for k, t in enumerate(terms)])
    return a, owner


def rank_effects(deviation_mm, terms: list[EffectTerm], *,
                 notes: list[str] | None = None, describe: bool = True) -> EffectRanking:
    """Fit ``terms`` jointly to ``deviation_mm`` (N,) and rank them (module docstring).
    ``describe=False`` leaves out the names of overlapping terms (an inner loop's fit).

    Raises :class:`~dbbcal.errors.InputError` when a term's columns do not have N rows or
    the samples are too few for the terms.
    """
    d = np.asarray(deviation_mm, dtype=float).reshape(-1)
    n = d.size
    for t in terms:
        k = t.columns.shape[1] if t.param_map is None else t.param_map.shape[0]
        if (t.columns.ndim != 2 or t.columns.shape[0] != n or len(t.params) != k
                or (t.param_map is not None and t.param_map.shape[1] != t.columns.shape[1])):
            raise InputError(f"rank_effects: term {t.key} has columns {t.columns.shape} and "
                             f"{len(t.params)} parameters for {n} samples.")
    kept, dropped, factored = _prune(list(terms))
    if not kept:
        raise InputError("rank_effects: no effect has a signature on these samples.")
    offsets = {t.key: np.zeros(n) if t.offset is None else np.asarray(t.offset, float)
               for t in kept}
    d = d - sum(offsets.values())
    a, owner, q, r, perm, norms = factored
    p = a.shape[1]
    if n <= p:
        raise InputError(f"rank_effects: {n} samples cannot determine {p} terms; fewer "
                         "effects (a lower harmonic order) are needed.")
    xs = np.empty(p)
    xs[perm] = np.linalg.solve(r, q.T @ d)
    x = xs / norms
    resid = d - a @ x
    dof = n - p
    s2 = float(resid @ resid) / dof
    rinv = np.linalg.solve(r, np.eye(p))
    cov_s = np.empty((p, p))
    cov_s[np.ix_(perm, perm)] = rinv @ rinv.T          # (As^T As)^-1, scaled columns
    cov = cov_s / np.outer(norms, norms)
    sure = SURE_FACTOR * p * float(np.trace(cov_s)) * np.finfo(float).eps
    resid_rms = math.sqrt(float(resid @ resid) / n)
    nuis = np.concatenate([np.full(t.columns.shape[1], t.nuisance) for t in kept])
    dev_free = d + sum(offsets.values()) - a[:, nuis] @ x[nuis]
    items = []
    for k, t in enumerate(kept):
        if t.nuisance:
            continue
        sel = owner == k
        xk = x[sel]
        contrib = a[:, sel] @ xk + offsets[t.key]
        m = cov[np.ix_(sel, sel)]
        ss_unique = float(xk @ np.linalg.solve(m, xk))
        g = np.eye(xk.size) if t.param_map is None else t.param_map
        vk, vcov = g @ xk, g @ m @ g.T
        values = tuple((name, float(xv * f), float(math.sqrt(max(s2 * cv, 0.0)) * abs(f)), u)
                       for (name, u, f), xv, cv in zip(t.params, vk, np.diag(vcov), strict=True))
        rms = float(np.sqrt(np.mean(contrib**2)))
        unique = math.sqrt(max(ss_unique, 0.0) / n)
        shares = ()
        if describe and unique < 0.5 * rms:
            others = [o for o in kept if o is not t]
            shares = _shares_from_covariance(k, others, owner, cov_s, norms, sure)
            if shares is None and others:   # too close to call: the regression itself
                rest = ~sel                 # the others' columns, stacked in their order
                shares = _overlapping(t, others, (a[:, rest], owner[rest] - (owner[rest] > k)))
            shares = tuple(shares or ())
        significant = bool(s2 == 0 or ss_unique / s2 > chdtri(sel.sum(), 1 - SIGNIFICANCE))
        status = "found"
        if not significant:
            status = "not significant"
        elif unique < FOUND_FRACTION * resid_rms:
            status = "what it explains alone is within what the fit leaves"
        items.append(RankedItem(t.key, t.effect, t.joint, 1e3 * rms, 1e3 * unique, values,
                                significant, t.how, shares,
                                t.summary(values) if t.summary else "", status))
    items = ranked(items + _groups(items, kept, a, x, cov, owner, s2, resid_rms, n))
    return EffectRanking(items, dropped, 1e3 * math.sqrt(float(resid @ resid) / n),
                         1e3 * float(np.sqrt(np.mean(dev_free**2))), n, METHOD,
                         list(notes or []))
