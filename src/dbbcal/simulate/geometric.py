"""Geometric errors of a virtual robot: the true kinematic parameters.

The true robot is the nominal model with parameter errors added,
``true = nominal.perturbed(errors)``. Errors are given explicitly (``{name: delta}``,
mm and rad) or drawn at a length level and an angle level:

* ``"normal"``: every selected parameter gets an independent N(0, level^2) error;
* ``"uniform"``: uniform in [-level, +level];
* ``"constant"``: every length gets +length_mm and every angle +angle_rad, as the
  paper's simulations of Tables 2-3 do.

Only the joint parameters (``params[:n_kinematic]``, the 24 of the EPSON) are drawn by
default; base and tool parameters can be added with ``include_frames=True``.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from dbbcal.errors import InputError
from dbbcal.kinematics.model import RobotModel

__all__ = ["DISTRIBUTIONS", "draw_geometric_errors", "true_model"]

DISTRIBUTIONS = ("normal", "uniform", "constant")


def draw_geometric_errors(
    model: RobotModel,
    length_mm: float,
    angle_rad: float,
    rng: np.random.Generator | None = None,
    *,
    distribution: str = "normal",
    include_frames: bool = False,
    exclude: tuple[str, ...] = (),
) -> dict[str, float]:
    """Parameter errors ``{name: delta}`` (mm for lengths, rad for angles).

    Parameters
    ----------
    model:
        The nominal model (its ``param_names`` and ``is_length`` say which is which).
    length_mm, angle_rad:
        Level of the length and the angle errors (a standard deviation for
        ``"normal"``, a half-width for ``"uniform"``, the value for ``"constant"``).
    rng:
        Seeded generator (``numpy.random.default_rng(seed)``); required unless
        ``distribution == "constant"``.
    distribution:
        ``"normal"``, ``"uniform"`` or ``"constant"`` (see the module docstring).
    include_frames:
        Also perturb the base and tool parameters (default: joint parameters only).
    exclude:
        Parameter names left without error.
    """
    if distribution not in DISTRIBUTIONS:
        raise InputError(f"distribution {distribution!r}: use one of {', '.join(DISTRIBUTIONS)}.")
    for label, v in (("length_mm", length_mm), ("angle_rad", angle_rad)):
        if not (np.isfinite(v) and v >= 0):
            raise InputError(f"geometric error level {label} must be >= 0; got {v!r}.")
    unknown = [n for n in exclude if n not in model.param_index]
    if unknown:
        raise InputError(f"exclude: unknown parameter(s) {unknown}; known: "
                         f"{', '.join(model.param_names)}.")
    n = len(model.param_names) if include_frames else model.n_kinematic
    names = [nm for nm in model.param_names[:n] if nm not in exclude]
    idx = np.array([model.param_index[nm] for nm in names], dtype=int)
    level = np.where(model.is_length[idx], float(length_mm), float(angle_rad))
    if distribution == "constant":
        values = level
    else:
        if rng is None:
            raise InputError("draw_geometric_errors: pass rng=numpy.random.default_rng(seed) "
                             f"for a {distribution!r} draw.")
        if distribution == "normal":
            values = rng.normal(0.0, 1.0, size=idx.size) * level
        else:
            values = rng.uniform(-1.0, 1.0, size=idx.size) * level
    return {nm: float(v) for nm, v in zip(names, values, strict=True)}


def true_model(nominal: RobotModel, errors: Mapping[str, float] | None) -> RobotModel:
    """The true robot: ``nominal`` with ``errors`` (``{name: delta}``) added."""
    if not errors:
        return nominal
    unknown = [n for n in errors if n not in nominal.param_index]
    if unknown:
        raise InputError(f"geometric errors: unknown parameter(s) {unknown}; known: "
                         f"{', '.join(nominal.param_names)}.")
    return nominal.perturbed(dict(errors))
