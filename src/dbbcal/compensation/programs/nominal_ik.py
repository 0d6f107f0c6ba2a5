"""The joints with which the controller's own (nominal) model reaches a Cartesian target.

A controller turns a Cartesian target into joints with its nominal model: in the branch
its configuration data name (ABB ``robconf``, KUKA Status/Turn, EPSON flags), or, without
such data, the solution nearest the joints it comes from (URScript ``movej`` of a pose;
a KRL or SPEL+ point written without Status/flags). :func:`solve_in_configuration` does
the same with dbbcal's inverse kinematics:

* with configuration data: every solution found from :data:`STARTS` seeded starts in the
  joint box, and its whole turns of each joint within the limits, is classified by the
  language's configuration function; the one solution of the wanted class is taken
  (none: the target is refused; two distinct ones: the nearest the previous target's
  joints, or refused when there is none);
* without: the solution the damped Newton iteration reaches from the previous target's
  joints (the nearest in practice).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable

import numpy as np

from dbbcal.kinematics.ik import solve_ik_detailed

__all__ = ["DISTINCT_RAD", "STARTS", "choose_configuration", "configuration_search",
           "search_by_tool", "solve_in_configuration"]

STARTS = 96
"""Seeded random starts per target with configuration data (a six-axis arm has up to 8
solutions in one turn of each joint; 96 starts find all of them in the tests)."""

DISTINCT_RAD = 1e-6
"""Solutions closer than this (largest joint difference, rad) are the same solution."""

ConfigSets = Callable[[np.ndarray], list]
"""``config_sets(q (M, n)) -> [tuple of frozensets per component]`` (per pose: the
component values that match within tolerance)."""


def _matches(sets: tuple, wanted: tuple) -> bool:
    return all(w is None or w in s for s, w in zip(sets, wanted, strict=True))


def _turns(model, q: np.ndarray, max_count: int = 512) -> np.ndarray:
    """``q`` (n,) and its copies with whole turns added to revolute joints within the
    limits (at most ``max_count``)."""
    lo, hi = model.limits[:, 0], model.limits[:, 1]
    options = []
    for j, v in enumerate(q):
        if model.prismatic[j]:
            options.append([v])
            continue
        vals = [v + 2.0 * np.pi * k for k in range(-2, 3)]
        options.append([x for x in vals if lo[j] - 1e-12 <= x <= hi[j] + 1e-12] or [v])
    out = []
    for combo in itertools.product(*options):
        out.append(combo)
        if len(out) >= max_count:
            break
    return np.array(out)


def _distinct(qs: list[np.ndarray]) -> list[np.ndarray]:
    out: list[np.ndarray] = []
    for q in qs:
        if not any(np.max(np.abs(q - p)) < DISTINCT_RAD for p in out):
            out.append(q)
    return out


def solve_in_configuration(model, targets: np.ndarray, wanted: list, config_sets: ConfigSets,
                           previous: list, describe: Callable[[tuple], str] = str,
                           seed: int = 0) -> tuple[np.ndarray, list[str]]:
    """Nominal joints (N, n) rad for pose ``targets`` (N, 4, 4) and why not ("" when found).

    ``wanted[i]`` is the configuration tuple target i carries (None components match
    anything) or None; ``previous[i]`` the joints (n,) of the target before it in the
    program, or None. Rows not found are NaN.
    """
    n_t = targets.shape[0]
    q_out = np.full((n_t, model.n_joints), np.nan)
    reasons = [""] * n_t
    with_cfg = [i for i in range(n_t) if wanted[i] is not None]
    if with_cfg:
        _solve_with_configuration(model, targets, wanted, config_sets, previous, describe,
                                  seed, with_cfg, q_out, reasons)
    for i in range(n_t):
        if wanted[i] is not None:
            continue
        if previous[i] is None:
            reasons[i] = ("no configuration data and no joint position before it to choose "
                          "the controller's solution; give the configuration or move to a "
                          "joint target first")
            continue
        r = solve_ik_detailed(model, targets[i:i + 1], previous[i][None], restarts=0)
        if r.converged[0]:
            q_out[i] = r.q[0]
        else:
            reasons[i] = f"the nominal model does not reach it ({r.reasons[0]})"
    return q_out, reasons


def configuration_search(model, targets: np.ndarray, seed: int = 0) -> list[list[np.ndarray]]:
    """Every converged solution (n,) rad of each pose target (N, 4, 4), from :data:`STARTS`
    seeded starts in the joint box: the same starts for every target (the first draws of
    ``numpy.random.default_rng(seed)``), so a target's solutions do not depend on the
    others solved with it. The targets are solved in one batch."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(model.limits[:, 0]), model.limits[:, 0], -np.pi)
    hi = np.where(np.isfinite(model.limits[:, 1]), model.limits[:, 1], np.pi)
    lo, hi = np.maximum(lo, -np.pi), np.minimum(hi, np.pi)
    starts = rng.uniform(lo, hi, (STARTS, model.n_joints))
    n_t = targets.shape[0]
    res = solve_ik_detailed(model, np.repeat(targets, STARTS, axis=0), np.tile(starts, (n_t, 1)),
                            restarts=0, diagnose=False)
    out = []
    for k in range(n_t):
        block = slice(k * STARTS, (k + 1) * STARTS)
        out.append([res.q[block][m] for m in np.flatnonzero(res.converged[block])])
    return out


def choose_configuration(model, found: list[np.ndarray], wanted: tuple, config_sets: ConfigSets,
                         previous: np.ndarray | None, describe: Callable[[tuple], str] = str
                         ) -> tuple[np.ndarray | None, str]:
    """The solution (n,) rad among ``found`` (:func:`configuration_search`) in the
    configuration ``wanted``, and why not ("" when chosen; module docstring)."""
    if not found:
        return None, "the nominal model does not reach it"
    cands = np.concatenate([_turns(model, q) for q in _distinct(found)])
    sets = config_sets(cands)
    good = _distinct([cands[m] for m in range(len(cands)) if _matches(sets[m], wanted)])
    if len(good) == 1:
        return good[0], ""
    if not good:
        return None, f"no solution of the nominal model has its configuration {describe(wanted)}"
    if previous is not None:
        return min(good, key=lambda q: float(np.max(np.abs(q - previous)))), ""
    return None, (f"its configuration {describe(wanted)} leaves {len(good)} solutions of the "
                  "nominal model and no joint position before it chooses one")


def _solve_with_configuration(model, targets, wanted, config_sets, previous, describe, seed,
                              rows, q_out, reasons) -> None:
    found = configuration_search(model, targets[rows], seed)
    for k, i in enumerate(rows):
        q, why = choose_configuration(model, found[k], wanted[i], config_sets, previous[i],
                                      describe)
        if q is not None:
            q_out[i] = q
        reasons[i] = why


def search_by_tool(nominal, requests: list[tuple[int, np.ndarray, np.ndarray]],
                   with_tool: Callable, seed: int = 0) -> dict[int, list[np.ndarray]]:
    """:func:`configuration_search` of many targets, one batch per tool:
    ``requests`` are ``(key, tool matrix (4, 4), pose target (4, 4))``, ``with_tool(nominal,
    tool)`` the model with that tool; returns ``{key: solutions}``."""
    by_tool: dict[bytes, list] = {}
    for key, tool, target in requests:
        by_tool.setdefault(np.asarray(tool, float).tobytes(), []).append((key, tool, target))
    out: dict[int, list[np.ndarray]] = {}
    for group in by_tool.values():
        found = configuration_search(with_tool(nominal, group[0][1]),
                                     np.stack([t for _, _, t in group]), seed)
        out.update({key: f for (key, _, _), f in zip(group, found, strict=True)})
    return out
