"""The hull simplification keeps a heap of the vertices' distances; it must drop the
vertices the plain rule drops (nearest its chord first, the first of equals, all distances
recomputed after each drop), on circles' hulls, random hulls and grids (ties)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from dbbcal.campaign.convex_polygon import simplify_convex_polygon


def _plain_rule(poly: np.ndarray, tol: float) -> np.ndarray:
    poly = poly.copy()
    while len(poly) > 3:
        prev, nxt = np.roll(poly, 1, axis=0), np.roll(poly, -1, axis=0)
        chord = nxt - prev
        cross = chord[:, 0] * (poly[:, 1] - prev[:, 1]) - chord[:, 1] * (poly[:, 0] - prev[:, 0])
        dev = np.abs(cross) / np.maximum(np.linalg.norm(chord, axis=1), 1e-300)
        k = int(np.argmin(dev))
        if dev[k] > tol:
            break
        poly = np.delete(poly, k, axis=0)
    return poly


def _points(kind: str, rng) -> np.ndarray:
    if kind == "circle":
        t = np.sort(rng.uniform(0, 2 * np.pi, rng.integers(5, 2000)))
        r = 150 + rng.normal(0, 0.05, t.size)
        return np.c_[rng.uniform(-300, 300) + r * np.cos(t), 500 + r * np.sin(t)]
    if kind == "random":
        return rng.normal(size=(rng.integers(5, 400), 2)) * rng.uniform(0.1, 100)
    g = np.arange(rng.integers(2, 12)) * rng.choice([0.25, 0.5, 1.0])
    return np.array([(a, b) for a in g for b in g], float)


@pytest.mark.parametrize("kind", ["circle", "random", "grid"])
def test_heap_drops_what_the_plain_rule_drops(kind):
    rng = np.random.default_rng({"circle": 1, "random": 2, "grid": 3}[kind])
    for _ in range(40):
        pts = np.unique(_points(kind, rng), axis=0)
        if len(pts) < 3 or np.linalg.matrix_rank(pts - pts[0]) < 2:
            continue
        poly = pts[ConvexHull(pts).vertices]
        for tol in (0.01, 0.5, 5.0):
            assert np.array_equal(simplify_convex_polygon(poly, tol), _plain_rule(poly, tol))
