"""The ranked list's "shares its signature with" names from the fit's covariance
(:func:`effect_ranking._shares_from_covariance`) are those of the regression per term
(:func:`effect_ranking._overlapping`), and it declines to name them when two weights are
too close to call (the caller then regresses)."""

from __future__ import annotations

import numpy as np

from dbbcal.metrology.effect_ranking import (
    EffectTerm,
    _factor,
    _overlapping,
    _shares_from_covariance,
    _stack,
)


def _term(k: int, cols) -> EffectTerm:
    cols = np.asarray(cols, float).reshape(len(cols), -1)
    return EffectTerm(f"t{k}", f"effect {k}", cols,
                      tuple((f"p{i}", "um", 1.0) for i in range(cols.shape[1])), "test")


def _covariance(terms):
    a, owner = _stack(terms)
    _, r, perm, norms = _factor(a)
    rinv = np.linalg.solve(r, np.eye(a.shape[1]))
    cov_s = np.empty((a.shape[1], a.shape[1]))
    cov_s[np.ix_(perm, perm)] = rinv @ rinv.T
    sure = 1e3 * a.shape[1] * float(np.trace(cov_s)) * np.finfo(float).eps
    return owner, cov_s, norms, sure


def test_the_names_are_the_regressions_names():
    rng = np.random.default_rng(11)
    n = 400
    x = np.linspace(0.0, 2 * np.pi, n)
    base = [np.column_stack([np.cos(x), np.sin(x)]), np.ones(n), np.cos(2 * x), x ** 2,
            np.exp(-x), rng.normal(size=(n, 2))]
    decided = 0
    for trial in range(20):
        mix = rng.normal(size=len(base)) * (rng.random(len(base)) < 0.6)
        shared = sum(m * np.atleast_2d(b.T).T[:, 0] for m, b in zip(mix, base, strict=True))
        cols = [b * rng.uniform(0.1, 50.0) for b in base]
        cols.append(shared + 0.05 * rng.normal(size=n))        # lies mostly within the others
        terms = [_term(k, c) for k, c in enumerate(cols)]
        owner, cov_s, norms, sure = _covariance(terms)
        for k, t in enumerate(terms):
            others = [o for o in terms if o is not t]
            got = _shares_from_covariance(k, others, owner, cov_s, norms, sure)
            if got is not None:
                decided += 1
                assert got == _overlapping(t, others), (trial, k)
    assert decided > 100


def test_too_close_to_call_is_left_to_the_regression():
    n = 300
    x = np.linspace(0.0, 2 * np.pi, n)
    twin = np.cos(3 * x)
    terms = [_term(0, np.ones(n)), _term(1, twin), _term(2, twin + 1e-3 * np.sin(5 * x)),
             _term(3, twin + 1e-3 * np.sin(7 * x)), _term(4, np.cos(x))]
    owner, cov_s, norms, sure = _covariance(terms)
    # terms 2 and 3 explain term 1 alike (their differences from it are orthogonal twins)
    assert _shares_from_covariance(1, [terms[0], *terms[2:]], owner, cov_s, norms,
                                   sure) is None
    assert _shares_from_covariance(1, [terms[0], *terms[2:]], owner, cov_s, norms,
                                   0.0) is not None
