"""Experiment design on the ball-bar Jacobian: generic rank, plan rank, D-optimal choice.

**Information of a set-up.** The circles of one set-up share one unknown centre ball, so
what a set-up tells about the robot is its reading gradients with the centre columns
projected out. For candidate rows ``R_c`` (robot, scaled, noise-weighted) and centre rows
``N_c`` the projected information is the Schur complement
``M_s = sum A_c - (sum B_c) (sum C_c)^+ (sum B_c)^T`` with ``A = R^T R``, ``B = R^T N``,
``C = N^T N`` summed over the set-up's circles (the pseudo-inverse drops a centre direction
the set-up does not see, such as the height of a single horizontal circle, with eigenvalue
tolerance 1e-12 relative: singular values 1e-6 below the largest). Set-ups add.

**Generic rank.** ``max_rank`` is the numerical rank (relative tolerance 1e-8, the
structural rule) of the same projected, column-scaled Jacobian for 48 set-ups of 24
seeded random joint vectors inside the limits, each with a random centre: what distance
data can determine at all for this robot, tool and set of parameters (a rank of a
generic point is the largest any design reaches). The span ``V`` of its row space is the
coordinate system of the D-criterion.

**D-optimal choice.** The criterion is ``log det(V^T M V + delta I)`` over the plan's
information ``M``; ``delta`` (1e-9 of the largest candidate eigenvalue) keeps it finite
while the plan is still rank deficient, so that each new combination counts as a large
gain. Greedy: add, one at a time, the circle with the largest gain per cost
(``circle_cost`` at a pivot already placed, ``pivot_cost + circle_cost`` for a new one,
at most ``max_setups`` pivots and ``max_circles`` circles), stopping when the gain per
cost falls below 1e-3; then exchange: replace any chosen circle by any other (the same
limits, the cost not increased) while the criterion improves.
"""

from __future__ import annotations

import numpy as np

from dbbcal.identification.identifiability import analyse_jacobian
from dbbcal.kinematics.jacobian import position_jacobian

__all__ = [
    "analyse_plan",
    "generic_rank",
    "select",
    "setup_information",
]

RANK_RTOL = 1e-8
"""Relative singular-value tolerance of the structural rank (issue 10's rule)."""
_EIG_RTOL = 1e-12


def _project_out(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """``rows`` with the span of the (non-negligible) columns of ``cols`` removed."""
    u, s, _ = np.linalg.svd(cols, full_matrices=False)
    keep = s > RANK_RTOL * 1e2 * s[0] if s.size and s[0] > 0 else np.zeros(0, bool)
    q = u[:, keep]
    return rows - q @ (q.T @ rows)


def generic_rank(model, columns, reach_mm: float, *, setups: int = 48, poses: int = 24,
                 seed: int = 0) -> tuple[int, np.ndarray, np.ndarray]:
    """``(max_rank, V (P, max_rank), singular values)`` of the generic projected Jacobian.

    See the module docstring; ``columns`` are the considered parameter indices, ``reach_mm``
    divides the angle columns.
    """
    cols = np.asarray(columns, int)
    rng = np.random.default_rng([int(seed), 0xD5])
    lo = np.where(np.isfinite(model.limits[:, 0]), model.limits[:, 0], -np.pi)
    hi = np.where(np.isfinite(model.limits[:, 1]), model.limits[:, 1], np.pi)
    scale = np.where(model.is_length[cols], 1.0, 1.0 / reach_mm)
    blocks = []
    for _ in range(setups):
        q = rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi), (poses, model.n_joints))
        p, jac = position_jacobian(model, q, columns=cols)
        c = p.mean(axis=1) + rng.normal(0.0, 0.3 * reach_mm, 3)
        d = p - c[:, None]
        e = d / np.linalg.norm(d, axis=0)
        rows = np.einsum("ik,ipk->kp", e, jac) * scale
        blocks.append(_project_out(rows, -e.T))
    j = np.vstack(blocks)
    _, s, vt = np.linalg.svd(j, full_matrices=False)
    r = int(np.sum(s > RANK_RTOL * s[0]))
    return r, vt[:r].T, s


def setup_information(cands) -> np.ndarray:
    """Projected information (P, P) of the circles ``cands`` sharing one centre."""
    a = sum(c.info[0] for c in cands)
    b = sum(c.info[1] for c in cands)
    cc = sum(c.info[2] for c in cands)
    lam, ev = np.linalg.eigh(cc)
    keep = lam > _EIG_RTOL * max(lam[-1], 1e-300)
    bv = b @ ev[:, keep]
    return a - (bv / lam[keep]) @ bv.T


class _Plan:
    """Chosen circles by pivot and the criterion (kept up to date)."""

    def __init__(self, cands, v, delta):
        self.cands = cands
        self.v = v
        self.delta = delta
        self.by_pivot: dict[int, list[int]] = {}
        self.m_setup: dict[int, np.ndarray] = {}
        self.m = np.zeros((v.shape[0], v.shape[0]))

    def logdet(self, m) -> float:
        r = self.v.T @ m @ self.v
        sign, val = np.linalg.slogdet(r + self.delta * np.eye(r.shape[0]))
        return float(val) if sign > 0 else -np.inf

    def with_added(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        k = self.cands[i].pivot
        members = [*self.by_pivot.get(k, []), i]
        ms = setup_information([self.cands[j] for j in members])
        return self.m - self.m_setup.get(k, 0.0) + ms, ms

    def with_removed(self, i: int) -> tuple[np.ndarray, np.ndarray | None]:
        k = self.cands[i].pivot
        members = [j for j in self.by_pivot[k] if j != i]
        ms = setup_information([self.cands[j] for j in members]) if members else None
        return self.m - self.m_setup[k] + (0.0 if ms is None else ms), ms

    def add(self, i: int) -> None:
        self.m, ms = self.with_added(i)
        k = self.cands[i].pivot
        self.by_pivot.setdefault(k, []).append(i)
        self.m_setup[k] = ms

    def remove(self, i: int) -> None:
        self.m, ms = self.with_removed(i)
        k = self.cands[i].pivot
        self.by_pivot[k].remove(i)
        if ms is None:
            del self.by_pivot[k]
            del self.m_setup[k]
        else:
            self.m_setup[k] = ms

    @property
    def chosen(self) -> list[int]:
        return [i for k in self.by_pivot for i in self.by_pivot[k]]

    def cost(self, pivot_cost, circle_cost) -> float:
        return len(self.by_pivot) * pivot_cost + len(self.chosen) * circle_cost


def select(cands, v: np.ndarray, *, max_setups: int, max_circles: int, pivot_cost: float,
           circle_cost: float, exchange_passes: int = 3, min_setups: int = 1) -> dict:
    """Greedy then exchange D-optimal choice (module docstring). When the greedy pass ends
    with fewer than ``min_setups`` pivots, the best circles at new pivots (by the
    criterion, whatever their cost) are added until there are; the exchange keeps at
    least that many.

    Returns ``{"chosen": [candidate indices, by pivot], "logdet": .., "history": [..]}``.
    """
    if not cands:
        return {"chosen": [], "logdet": -np.inf, "history": []}
    top = max(float(np.linalg.eigvalsh(v.T @ c.info[0] @ v)[-1]) for c in cands)
    plan = _Plan(cands, v, 1e-9 * top)
    cur = plan.logdet(plan.m)
    history = []
    need = min(min_setups, max_setups)
    cur = _greedy_add(plan, cands, cur, history, need=need, max_setups=max_setups,
                      max_circles=max_circles, pivot_cost=pivot_cost, circle_cost=circle_cost)
    cur = _add_fewest_setups(plan, cands, cur, history, need=need, max_circles=max_circles)
    floor = min(len(plan.by_pivot), min_setups)
    cur = _exchange(plan, cands, cur, history, floor=floor, max_setups=max_setups,
                    pivot_cost=pivot_cost, circle_cost=circle_cost, passes=exchange_passes)
    return {"chosen": plan.chosen, "logdet": cur, "history": history}


def _greedy_add(plan: _Plan, cands, cur: float, history: list, *, need: int, max_setups: int,
                max_circles: int, pivot_cost: float, circle_cost: float) -> float:
    """The greedy pass: add the candidate of the largest log-det gain per cost (a new
    pivot costing ``pivot_cost`` circles more) while it gains more than 1e-3, keeping room
    for a circle at each pivot still missing from the ``need`` fewest set-ups. Returns the
    plan's log-det."""
    while len(plan.chosen) + max(0, need - len(plan.by_pivot)) < max_circles:
        best, best_score, best_val = None, 1e-3, None
        taken = set(plan.chosen)
        for i, c in enumerate(cands):
            if i in taken:
                continue
            new_pivot = c.pivot not in plan.by_pivot
            if new_pivot and len(plan.by_pivot) >= max_setups:
                continue
            cost = circle_cost + (pivot_cost if new_pivot else 0.0)
            val = plan.logdet(plan.with_added(i)[0])
            score = (val - cur) / cost
            if score > best_score:
                best, best_score, best_val = i, score, val
        if best is None:
            break
        plan.add(best)
        cur = best_val
        history.append({"step": "add", "candidate": int(best), "logdet": cur})
    return cur


def _add_fewest_setups(plan: _Plan, cands, cur: float, history: list, *, need: int,
                       max_circles: int) -> float:
    """Add the best circle at a new pivot (by the log-det, whatever its cost) until the
    plan has ``need`` pivots or ``max_circles`` circles. Returns the plan's log-det."""
    while len(plan.by_pivot) < need and len(plan.chosen) < max_circles:
        best, best_val = None, -np.inf
        for i, c in enumerate(cands):
            if c.pivot in plan.by_pivot or i in plan.chosen:
                continue
            val = plan.logdet(plan.with_added(i)[0])
            if val > best_val:
                best, best_val = i, val
        if best is None:
            break
        plan.add(best)
        cur = best_val
        history.append({"step": "add (fewest set-ups)", "candidate": int(best), "logdet": cur})
    return cur


def _exchange(plan: _Plan, cands, cur: float, history: list, *, floor: int, max_setups: int,
              pivot_cost: float, circle_cost: float, passes: int) -> float:
    """Up to ``passes`` exchange passes: each chosen circle is swapped for the candidate
    that raises the log-det most (by more than 1e-9 relative) at no higher cost, keeping
    at least ``floor`` pivots; stops after a pass without a swap. Returns the log-det."""
    for _ in range(passes):
        improved = False
        for i in list(plan.chosen):
            base_cost = plan.cost(pivot_cost, circle_cost)
            plan.remove(i)
            best, best_val = i, plan.logdet(plan.with_added(i)[0])
            taken = set(plan.chosen)
            for j, c in enumerate(cands):
                if j in taken or j == i:
                    continue
                new_pivot = c.pivot not in plan.by_pivot
                if new_pivot and len(plan.by_pivot) >= max_setups:
                    continue
                if len(plan.by_pivot) + new_pivot < floor:
                    continue
                cost = plan.cost(pivot_cost, circle_cost) + circle_cost + (
                    pivot_cost if new_pivot else 0.0)
                if cost > base_cost + 1e-12:
                    continue
                val = plan.logdet(plan.with_added(j)[0])
                if val > best_val + 1e-9 * max(1.0, abs(best_val)):
                    best, best_val = j, val
            plan.add(best)
            if best != i:
                improved = True
                cur = best_val
                history.append({"step": "exchange", "out": int(i), "in": int(best),
                                "logdet": cur})
        if not improved:
            break
    return cur


def plan_jacobian(groups) -> tuple[np.ndarray, np.ndarray, list]:
    """Stacked rows of a plan: ``(jk (m, P), jn (m, 3 S), nuisance groups)`` for
    ``groups`` = list of lists of candidates (one list per set-up), in the candidates'
    (scaled, weighted) units."""
    rows, nrows, groups_out = [], [], []
    m = 0
    s = len(groups)
    for k, cands in enumerate(groups):
        r = np.vstack([c.rows for c in cands])
        n = np.vstack([c.centre_rows for c in cands])
        block = np.zeros((r.shape[0], 3 * s))
        block[:, 3 * k:3 * k + 3] = n
        rows.append(r)
        nrows.append(block)
        groups_out.append((slice(m, m + r.shape[0]), np.arange(3 * k, 3 * k + 3)))
        m += r.shape[0]
    return np.vstack(rows), np.vstack(nrows), groups_out


def analyse_plan(model, columns, groups, reach_mm: float, noise_mm: float,
                 max_std_mm: float, weight: float, names=None):
    """Identifiability of a plan, as the trust analysis computes it.

    ``groups``: candidates per set-up; ``weight`` the factor ``sqrt(readings per pose) /
    noise_mm`` the candidate rows carry. Returns ``(structural, at_noise)``, two
    :class:`~dbbcal.identification.identifiability.IdentifiabilityResult` (rank tolerance
    1e-8 relative; the second with the noise rule ``noise_mm / s_i <= max_std_mm``),
    computed on the physical (unscaled, unit-noise) Jacobian with the readings' count.
    """
    cols = np.asarray(columns, int)
    jk, jn, ng = plan_jacobian(groups)
    scale = np.where(model.is_length[cols], 1.0, 1.0 / reach_mm)
    # back to mm per unit (times sqrt(readings per pose), the count of the readings)
    jk = jk / scale * noise_mm
    jn = jn * noise_mm
    mult = weight * noise_mm
    pnames = [model.param_names[i] for i in cols] if names is None else names
    nnames = [f"S{k + 1}:{a}" for k in range(len(groups)) for a in ("cx", "cy", "cz")]
    ref = float(mult * np.sqrt(jk.shape[0]))
    common = dict(rtol=RANK_RTOL, column_ref=ref, nuisance_groups=(ng, np.zeros(0, int)))
    a = analyse_jacobian(jk, jn, pnames, nnames, model.is_length[cols], reach_mm, **common)
    b = analyse_jacobian(jk, jn, pnames, nnames, model.is_length[cols], reach_mm,
                         noise_mm=noise_mm, max_std_mm=max_std_mm, **common)
    return a, b
