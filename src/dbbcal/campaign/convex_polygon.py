"""Simplifying a convex polygon (the validity domain's hull of a circle's points)."""

from __future__ import annotations

import heapq
import math

import numpy as np

__all__ = ["simplify_convex_polygon"]


def simplify_convex_polygon(poly: np.ndarray, tol: float) -> np.ndarray:
    """Drop vertices of a convex polygon while each lies within ``tol`` of the chord of its
    neighbours (the polygon only shrinks, by at most ``tol``): the vertex nearest its chord
    first (the first of equals), then again with its neighbours' distances updated.

    A heap of the distances (dropping a vertex changes only its two neighbours'), so a
    hull of thousands of vertices (a full-rate circle) costs V log V, not V^2."""
    pts = [(float(u), float(v)) for u, v in poly]
    n = len(pts)
    prev = [(i - 1) % n for i in range(n)]
    nxt = [(i + 1) % n for i in range(n)]

    def deviation(i: int) -> float:
        (pu, pv), (au, av), (bu, bv) = pts[i], pts[prev[i]], pts[nxt[i]]
        cu, cv = bu - au, bv - av
        return abs(cu * (pv - av) - cv * (pu - au)) / max(math.sqrt(cu * cu + cv * cv), 1e-300)

    dev = [deviation(i) for i in range(n)]
    heap = [(d, i) for i, d in enumerate(dev)]
    heapq.heapify(heap)
    alive = [True] * n
    left = n
    while left > 3:
        d, k = heapq.heappop(heap)
        if not alive[k] or d != dev[k]:
            continue                        # an entry from before a neighbour was dropped
        if d > tol:
            break
        alive[k] = False
        left -= 1
        a, b = prev[k], nxt[k]
        nxt[a], prev[b] = b, a
        for j in (a, b):
            dev[j] = deviation(j)
            heapq.heappush(heap, (dev[j], j))
    return poly[np.flatnonzero(alive)]
