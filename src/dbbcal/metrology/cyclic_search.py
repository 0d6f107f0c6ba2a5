"""The orders of cyclic (transmission) errors found in a circle's residual: lines of a
periodogram against each joint's angle.

A cyclic error of joint j reads ``s_j (a sin(h q_j) + b cos(h q_j))`` on the bar (``s_j``
the reading's change per radian of the joint; h the order per joint revolution, e.g.
twice the gear ratio for the wave generator of a strain-wave gear), and its orders are not
known beforehand. They are searched for in the residual r of the fit without them:

1. for every joint that moves and every integer order h from two periods over the joint's
   travel on the circle (lower orders make a static shape on one circle, which the static
   terms take) up to a quarter period per sample step, and at most
   :data:`MAX_CYCLIC_ORDER`, the sum of squares ``ss(j, h)`` the pair explains in r (with
   the pair's own Gram matrix: a periodogram against the joint angle);
   (densely sampled runs are thinned for this search, keeping a quarter period per step
   at the highest order, and the highest point is then measured on every sample);
2. the largest ``ss`` of all joints is a line when it stands :data:`LINE_RATIO` times
   above the median of its joint's periodogram (a line, not a broad residual) and passes
   the F test ``(ss / 2) / ((|r|^2 - ss) / (N - p - 2))`` at a false-alarm probability of
   1e-3 over all the orders tried (Bonferroni);
3. with the line in the fit, every line found so far is moved to the best order within
   one resolution width (``2 pi / travel`` orders) of it, the others held (a line first
   found beside an unmodelled neighbour sits a little off its order), and the search
   repeats, up to :data:`MAX_CYCLIC_LINES` lines (3 per joint);
4. last, each line is dropped again unless its own pair passes the same F test with all
   the others in the fit, and the lines left are moved as in 3 (twice more at most, until
   nothing changes): a line found early beside lines not yet found can be made redundant
   by them.

Joints whose angles move together (a wrist that keeps the tool vertical follows the arm)
see each other's lines at scaled orders; the true one explains more than its alias, which
disappears once the true line is in the fit.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.special import fdtri

__all__ = ["LINE_RATIO", "MAX_CYCLIC_LINES", "MAX_CYCLIC_ORDER", "SharedExponentials",
           "find_cyclic_lines"]

MAX_CYCLIC_ORDER = 500
"""Highest order searched, per joint revolution (strain-wave gears: 2N for gear ratios N up
to 250)."""
LINE_RATIO = 10.0
"""A line explains at least this many times the median of its joint's periodogram."""
MAX_CYCLIC_LINES = 8
"""At most this many lines over all joints, 3 per joint."""

FALSE_ALARM = 1e-3
"""False-alarm probability of a line, over all the orders tried."""
KEPT_ELEMENTS = 2**22
"""At most this many complex exponentials (samples x orders: 64 MB) are kept per search."""


CHUNK = 256
"""Orders per block of a periodogram (each block's powers start from a fresh exponential)."""


@dataclass(frozen=True)
class _OrderBlock:
    """What a periodogram's block of orders ``h`` needs besides the residual: ``z`` (N, k)
    ``exp(i h q)`` and the pairs' Gram matrices ``[[a, bb], [bb, c]]`` with their
    determinants ``det``, ``ok`` where they are not singular (``all_ok``: everywhere)."""

    z: np.ndarray
    a: np.ndarray
    c: np.ndarray
    bb: np.ndarray
    det: np.ndarray
    ok: np.ndarray
    all_ok: bool


class _Exponentials:
    """``exp(i h q)`` of one joint's samples ``q`` (N,) for the orders h of its range
    ``orders`` (sorted), each order computed at most once: an element depends on its
    sample and order only, so the (N, k) block of any orders gathered from here has the
    bits of the direct product ``exp(1j * q[:, None] * h[None, :])``. ``kept`` counts
    the elements computed; :meth:`of` stores no more once ``budget`` is reached."""

    def __init__(self, q: np.ndarray, orders: np.ndarray) -> None:
        self.q, self.orders = q, orders
        self.rows = np.empty((orders.size, q.size), complex)   # order-major: rows touched
        self.done = np.zeros(orders.size, bool)
        self.kept = 0

    def of(self, h: np.ndarray, budget: int) -> np.ndarray:
        """(N, k) ``exp(i h q)`` (C order) for the orders ``h`` (k,)."""
        pos = np.searchsorted(self.orders, h).clip(max=self.orders.size - 1)
        todo = np.unique(pos[~self.done[pos]])
        if (not np.array_equal(self.orders[pos], h)
                or self.kept + todo.size * self.q.size > budget):
            return np.exp(1j * self.q[:, None] * h[None, :])
        if todo.size:
            self.rows[todo] = np.exp(1j * self.q[None, :] * self.orders[todo][:, None])
            self.done[todo] = True
            self.kept += todo.size * self.q.size
        return np.ascontiguousarray(self.rows[pos].T)


class SharedExponentials:
    """The blocks ``exp(i h q)`` (N, k) of :func:`_order_blocks` of each run's own samples,
    per joint and block of orders, kept across the searches of one set-up's diagnoses
    (at most :data:`KEPT_ELEMENTS` elements): a search of several runs (the set-up's CCW
    and CW runs together) stacks the blocks its runs' own searches computed. Each element
    depends on its sample and order only (the powers of evenly spaced orders run along
    the orders, sample by sample), so a stacked block is the bits of the block of the
    stacked samples. Keys are the runs' identities: it holds the runs it has blocks of."""

    def __init__(self) -> None:
        self._z: dict = {}
        self._runs: dict = {}
        self.kept = 0

    def block(self, runs, j: int, h: np.ndarray, make: Callable[[], np.ndarray]
              ) -> np.ndarray:
        """Joint j's (0-based) block of orders ``h`` of ``runs``' samples in turn:
        stacked from those kept, else ``make()`` (kept when of one run)."""
        keys = [(id(r), j, h.tobytes()) for r in runs]
        parts = [self._z.get(k) for k in keys]
        if all(p is not None for p in parts):
            return parts[0] if len(parts) == 1 else np.vstack(parts)
        z = make()
        if len(runs) == 1 and self.kept + z.size <= KEPT_ELEMENTS:
            self._z[keys[0]] = z
            self._runs[id(runs[0])] = runs[0]
            self.kept += z.size
        return z


def _order_blocks(q: np.ndarray, s: np.ndarray, orders: np.ndarray,
                  direct: Callable[[np.ndarray], np.ndarray] | None = None,
                  known: Callable | None = None) -> list[_OrderBlock]:
    """The blocks of :data:`CHUNK` orders of :func:`_scan_joint`, which depend on the joint
    angles ``q``, the sensitivities ``s`` and the orders only (not on the residual).

    With ``z = exp(i h q)``, ``sum s^2 z^2`` gives the pair's Gram matrix
    (``sin^2 = (1 - cos 2x) / 2``, ...). Orders evenly spaced by d are powers
    ``z_h = z_h0 * exp(i d q)^k`` (a cumulative product, no sine per order); others are
    taken directly, by ``direct(h)`` when given (the same values, e.g.
    :meth:`_Exponentials.of`). ``known(h, make)``, when given, gives a block's ``z``
    (:meth:`SharedExponentials.block`; ``make()`` computes it as above)."""
    s2 = s * s
    total = float(s2.sum())
    # np.allclose's tolerances, without its overhead (called once per periodogram)
    even = orders.size > 2 and bool(np.all(np.abs(np.diff(orders) - (orders[1] - orders[0]))
                                           <= 1e-8 + 1e-5 * abs(orders[1] - orders[0])))
    blocks = []
    for start in range(0, orders.size, CHUNK):
        h = orders[start:start + CHUNK]

        def make(h=h) -> np.ndarray:
            if even:
                z = np.empty((q.size, h.size), complex)
                z[:, 0] = np.exp(1j * h[0] * q)
                z[:, 1:] = np.exp(1j * (h[1] - h[0]) * q)[:, None]
                return np.cumprod(z, axis=1)
            if direct is not None:
                return direct(h)
            return np.exp(1j * q[:, None] * h[None, :])

        z = make() if known is None else known(h, make)
        w = s2 @ (z * z)                 # sum s^2 cos 2hq + i sum s^2 sin 2hq
        a = 0.5 * (total - w.real)       # sum (s sin)^2
        c = 0.5 * (total + w.real)       # sum (s cos)^2
        bb = 0.5 * w.imag                # sum s^2 sin cos
        det = a * c - bb * bb
        ok = det > 1e-12 * a * c
        blocks.append(_OrderBlock(z, a, c, bb, det, ok, bool(ok.all())))
    return blocks


def _scan_blocks(blocks: list[_OrderBlock], s: np.ndarray, resid: np.ndarray) -> np.ndarray:
    """:func:`_scan_joint` from its :func:`_order_blocks`."""
    rs = resid * s
    parts = []
    for b in blocks:
        g = rs @ b.z                     # cos part + i sin part
        g1, g2 = g.imag, g.real
        a, c, bb = b.a, b.c, b.bb
        if b.all_ok:                     # (the same elements as through the mask)
            parts.append((c * g1 * g1 - 2 * bb * g1 * g2 + a * g2 * g2) / b.det)
            continue
        ss = np.zeros(g.size)
        ok = b.ok
        ss[ok] = (c * g1 * g1 - 2 * bb * g1 * g2 + a * g2 * g2)[ok] / b.det[ok]
        parts.append(ss)
    if len(parts) == 1:
        return parts[0]
    return np.concatenate(parts) if parts else np.zeros(0)


def _scan_joint(q: np.ndarray, s: np.ndarray, resid: np.ndarray, orders: np.ndarray
                ) -> np.ndarray:
    """Sum of squares of ``resid`` explained by ``s sin(h q), s cos(h q)`` per order h
    (the pair's own Gram matrix; ``resid`` is orthogonal to the fitted terms already).

    With ``z = exp(i h q)``: ``g = sum r s z`` gives the pair's products with the residual
    (:func:`_order_blocks` the rest)."""
    return _scan_blocks(_order_blocks(q, s, orders), s, resid)


def _travel_and_step(runs, j: int) -> tuple[float, float]:
    travel = max(float(np.ptp(r.joints_rad[:, j])) for r in runs)
    step = max(float(np.abs(np.diff(r.joints_rad[:, j])).max()) for r in runs)
    return travel, step


def _order_range(runs, j: int) -> np.ndarray:
    travel, step = _travel_and_step(runs, j)
    if travel <= 0 or step <= 0:
        return np.zeros(0)
    lo = math.ceil(2 * 2 * math.pi / travel)
    hi = min(MAX_CYCLIC_ORDER, math.floor(math.pi / 2 / step))
    return np.arange(lo, hi + 1, dtype=float)


def _threshold(tried: int, dof: int) -> float:
    return float(fdtri(2, dof, 1 - FALSE_ALARM / max(tried, 1)))


class _Search:
    """The state of one search: the runs, the data and the terms without lines."""

    def __init__(self, runs, d: np.ndarray, terms_for: Callable[[dict], list],
                 lines_for: Callable[[dict], list] | None = None,
                 shared: SharedExponentials | None = None) -> None:
        self.runs, self.d, self.terms_for, self.shared = runs, d, terms_for, shared
        self.lines_for = lines_for or (lambda found: [
            t for t in terms_for(found) if t.key.startswith("cyclic:")])
        self.q = np.vstack([r.joints_rad for r in runs])
        self.s = np.vstack([r.sensitivity_mm_per_rad for r in runs])
        self.orders = {j: o for j in range(self.q.shape[1]) if np.any(self.s[:, j])
                       for o in [_order_range(runs, j)] if o.size >= 3}
        self.tried = sum(o.size for o in self.orders.values())
        self._base = None
        self._residuals: dict = {}
        self._blocks: dict = {}
        self._exponentials: dict = {}
        self._kept = 0
        self.widths = {j: math.ceil(2 * math.pi / _travel_and_step(runs, j)[0])
                       for j in self.orders}
        """Resolution width of each joint's periodogram, orders (2 pi / its travel)."""
        self.strides = {}
        """Every how many samples a periodogram is taken (the highest order still a
        quarter period or more per step: densely sampled runs are thinned for the search,
        the line found is then measured on every sample)."""
        for j, o in self.orders.items():
            step = max(_travel_and_step([r], j)[1] for r in runs)
            self.strides[j] = max(1, math.floor(math.pi / 2 / (float(o[-1]) * step)))

    def scan(self, j: int, stride: int, resid: np.ndarray, orders: np.ndarray) -> np.ndarray:
        """:func:`_scan_joint` of joint j (0-based) on every ``stride``-th sample
        (``resid`` taken on those samples already). The parts that do not depend on the
        residual (:func:`_order_blocks`) are kept per joint, stride and orders, and the
        exponentials of orders not evenly spaced per joint, stride and order
        (:class:`_Exponentials`), up to :data:`KEPT_ELEMENTS` in all: the search scans
        the same orders again with the residual of other lines."""
        sub = slice(None, None, stride)
        q, s = self.q[sub, j], self.s[sub, j]
        key = (j, stride, orders.tobytes())
        blocks = self._blocks.get(key)
        if blocks is None:
            table = self._exponentials.get((j, stride))
            if table is None:
                table = self._exponentials[j, stride] = _Exponentials(q, self.orders[j])
            known = None
            if self.shared is not None and stride == 1:
                def known(h, make, j=j):
                    return self.shared.block(self.runs, j, h, make)
            blocks = _order_blocks(q, s, orders, self._direct(table), known)
            if self._kept + q.size * orders.size <= KEPT_ELEMENTS:
                self._blocks[key] = blocks
                self._kept += q.size * orders.size
        return _scan_blocks(blocks, s, resid)

    def _direct(self, table: _Exponentials) -> Callable[[np.ndarray], np.ndarray]:
        """``table``'s exponentials, its elements counted in the search's budget."""
        def of(h: np.ndarray) -> np.ndarray:
            before = table.kept
            z = table.of(h, KEPT_ELEMENTS - self._kept)
            self._kept += table.kept - before
            return z
        return of

    def residual(self, found: dict) -> tuple[np.ndarray, int]:
        """The residual of the fit with the lines ``found`` and the number of columns:
        the base terms (those without lines) are factored once, a line's columns are
        projected off them. Kept per set of lines (the search asks for the same set
        again: a line refined or dropped and put back); the array is read-only."""
        key = tuple(sorted((j, tuple(sorted(h))) for j, h in found.items()))
        hit = self._residuals.get(key)
        if hit is None:
            hit = self._residuals[key] = self._residual(found)
            hit[0].flags.writeable = False
        return hit

    def _residual(self, found: dict) -> tuple[np.ndarray, int]:
        if self._base is None:
            terms = self.terms_for({})
            fixed = sum((t.offset for t in terms if t.offset is not None), np.zeros(self.d.size))
            q = np.linalg.qr(np.column_stack([t.columns for t in terms]))[0]
            r = self.d - fixed
            self._base = (q, r - q @ (q.T @ r))
        q, r = self._base
        lines = [t.columns for t in self.lines_for(found)]
        if not lines:
            return r, q.shape[1]
        a = np.column_stack(lines)
        a = a - q @ (q.T @ a)
        ql = np.linalg.qr(a)[0]
        return r - ql @ (ql.T @ r), q.shape[1] + a.shape[1]

    def best_line(self, found: dict) -> tuple[int, float, float] | None:
        """The strongest line of the residual with ``found`` in the fit, if it is one. Each
        periodogram is taken every quarter of a resolution width first (a line is a
        resolution width wide) and then at every order around its highest point."""
        resid, p = self.residual(found)
        best = None
        for j, orders in self.orders.items():
            have = found.get(j + 1, [])
            if len(have) >= 3:
                continue
            orders = orders[~np.isin(orders, have)]
            if orders.size < 3:
                continue
            step = max(1, self.widths[j] // 4)
            coarse = orders[::step]
            ss = self.scan(j, self.strides[j], resid[::self.strides[j]], coarse)
            k = int(np.argmax(ss))
            near = orders[np.abs(orders - coarse[k]) < step]
            ss_near = self.scan(j, 1, resid, near)
            ss = ss * (float(ss_near.max()) / max(float(ss[k]), 1e-300))  # to full scale
            m = int(np.argmax(ss_near))
            if (ss_near[m] >= LINE_RATIO * float(np.median(ss))
                    and (best is None or ss_near[m] > best[2])):
                best = (j + 1, float(near[m]), float(ss_near[m]))
        if best is None:
            return None
        rss, dof = float(resid @ resid), resid.size - p - 2
        if dof <= 0 or rss <= best[2]:
            return None
        if (best[2] / 2) / ((rss - best[2]) / dof) < _threshold(self.tried, dof):
            return None
        return best

    def refine(self, found: dict) -> dict:
        """Each line moved to the best order within one resolution width, others held."""
        out = {j: list(h) for j, h in found.items()}
        for j in sorted(out):
            for m, h in enumerate(list(out[j])):
                others = {k: [x for i, x in enumerate(v) if (k, i) != (j, m)]
                          for k, v in out.items()}
                others = {k: v for k, v in others.items() if v}
                resid, _ = self.residual(others)
                width = self.widths[j - 1]
                cand = self.orders[j - 1]
                cand = cand[(np.abs(cand - h) <= width) & ~np.isin(cand, others.get(j, []))]
                if cand.size:
                    ss = self.scan(j - 1, 1, resid, cand)
                    out[j][m] = float(cand[int(np.argmax(ss))])
        return out

    def prune(self, found: dict) -> dict:
        """Backward elimination: drop the line with the smallest F (its pair's gain with
        all the other lines in) while that F fails the test; at most
        :data:`MAX_CYCLIC_LINES` lines and 3 per joint are kept (the strongest)."""
        out = {j: list(h) for j, h in found.items() if h}
        while out:
            full, p = self.residual(out)
            rss, dof = float(full @ full), full.size - p
            worst = None
            for j, h in ((j, h) for j, v in out.items() for h in v):
                without = {k: [x for x in v if (k, x) != (j, h)] for k, v in out.items()}
                without = {k: v for k, v in without.items() if v}
                part, _ = self.residual(without)
                f_val = (float(part @ part) - rss) / 2 / (rss / dof) if dof > 0 else 0.0
                if worst is None or f_val < worst[0]:
                    worst = (f_val, j, h, without)
            count = sum(map(len, out.values()))
            too_many = count > MAX_CYCLIC_LINES or any(len(v) > 3 for v in out.values())
            if dof > 0 and worst[0] >= _threshold(self.tried, dof) and not too_many:
                break
            out = worst[3]
        return out


def find_cyclic_lines(runs, d: np.ndarray, terms_for: Callable[[dict], list],
                      lines_for: Callable[[dict], list] | None = None,
                      shared: SharedExponentials | None = None) -> dict[int, list[float]]:
    """The cyclic orders found, ``{joint (1-based): [orders per revolution]}`` (module
    docstring); ``terms_for(lines)`` gives every term of the fit with those lines,
    ``lines_for(lines)`` the cyclic terms among them alone, in the same order (default:
    picked from ``terms_for``'s by their ``cyclic:`` keys); ``shared``: the exponentials
    of the runs kept across one set-up's searches (:class:`SharedExponentials`)."""
    search = _Search(runs, np.asarray(d, float), terms_for, lines_for, shared)
    if not search.orders:
        return {}
    found: dict[int, list[float]] = {}
    for _ in range(MAX_CYCLIC_LINES):
        line = search.best_line(found)
        if line is None:
            break
        found.setdefault(line[0], []).append(line[1])
        found = search.refine(found)
    for _ in range(3):  # drop what the lines found later made redundant, settle the rest
        settled = search.refine(search.prune(found)) if found else {}
        if settled == found:
            break
        found = settled
    return search.prune(found) if found else {}
