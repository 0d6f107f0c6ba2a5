"""The held-out yardstick of the selection and non-geometric issues (20, 22).

How good is a calibrated model, against what any geometric model could reach on this
robot? :func:`yardstick_poses` draws, once per campaign volume and seed:

* **held-out poses**: ``n_held`` (60) static poses at uniform random points of the
  campaign's volume, the tool tilted from vertical by up to ``tilt_deg`` (25 deg,
  uniform in a disc of directions), joints by the nominal IK
  (:func:`~dbbcal.design.plan.validation_poses`);
* **fit poses**: ``n_fit`` (150) other poses drawn the same way.

A model is scored (:func:`rigid_scores`) by the RMS over the held-out poses of
``p_model(q) - p_true(q)``, ``p_true`` where the robot's tool ball is at rest at ``q``
(its true geometry and its static non-geometric effects): absolute, and after the best
rigid motion of the model's points onto the true ones (Kabsch,
:func:`~dbbcal.identification.gauge.best_rigid`), the figure a ball bar can be held to.

The **best geometric model** (:func:`best_geometric_model`) is the oracle a perfect
tracker would give: every geometric parameter (joint parameters, base and tool frame)
that static positions identify, fitted by nonlinear least squares to the noise-free
true positions of the fit poses on the true robot, its non-geometric effects on. What it
leaves on the held-out poses is what no geometric model can remove there. It is fitted
here, on its own (scipy's Levenberg-Marquardt on the combinations of the parameters the
positions determine), not with the identification it is a yardstick for.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from dbbcal.design.plan import validation_poses
from dbbcal.design.setup_geometry import Volume
from dbbcal.errors import ComputationError
from dbbcal.identification.gauge import best_rigid
from dbbcal.kinematics.model import RobotModel

__all__ = ["BestGeometric", "Yardstick", "best_geometric_model", "draw_scores",
           "rigid_scores", "score_models", "static_positions", "summarise_domain",
           "summarise_yardstick", "yardstick_poses"]

RANK_RTOL = 1e-8
"""Singular values of the scaled position Jacobian below this fraction of the largest
are taken as structurally zero (the tolerance of the design's structural rank); on the
EPSON preset the identifiable ones lie above 1e-3 of the largest and the others below
1e-12, so the split does not depend on it."""

SEED_OFFSET = 0x5A17
"""Added to the seed for the poses' generator, so that they differ from the design's own
validation poses (which use the seed itself)."""


@dataclass(frozen=True)
class Yardstick:
    """Held-out and fit poses of a campaign's volume (module docstring).

    ``held_q`` (n_held, n) and ``fit_q`` (n_fit, n) joint angles, rad; ``volume`` the box
    (:class:`~dbbcal.design.setup_geometry.Volume`), ``tilt_deg``, ``seed``.
    """

    held_q: np.ndarray = field(repr=False)
    fit_q: np.ndarray = field(repr=False)
    volume: Volume
    tilt_deg: float
    seed: int

    def summary(self) -> str:
        return (f"{self.held_q.shape[0]} held-out and {self.fit_q.shape[0]} fit poses in "
                f"{self.volume.to_list()} mm, tool tilted up to {self.tilt_deg:g} deg, "
                f"seed {self.seed}")


def yardstick_poses(model, volume, seed: int = 0, n_held: int = 60, n_fit: int = 150,
                    tilt_deg: float = 25.0) -> Yardstick:
    """Draw the held-out and fit poses (module docstring) for the nominal ``model``.

    Twice the poses needed are drawn (points the nominal IK does not reach are dropped);
    the first ``n_held`` reached are held out, the next ``n_fit`` are for the fit.

    Raises
    ------
    ComputationError
        When fewer than ``n_held + n_fit`` of them are reachable.
    """
    want = int(n_held) + int(n_fit)
    q, _ = validation_poses(model, volume, 2 * want, float(tilt_deg), int(seed) + SEED_OFFSET)
    if q.shape[0] < want:
        raise ComputationError(f"held-out yardstick: only {q.shape[0]} of {2 * want} poses "
                               f"of the volume {volume.to_list()} mm are reachable with the "
                               f"tool tilted up to {tilt_deg:g} deg; {want} are needed.")
    return Yardstick(q[:n_held].copy(), q[n_held:want].copy(), volume, float(tilt_deg),
                     int(seed))


def rigid_scores(p_model: np.ndarray, p_true: np.ndarray) -> tuple[float, float]:
    """``(absolute RMS, RMS after the best rigid motion)`` of ``p_model - p_true``, mm,
    over (M, 3) point sets."""
    e = p_model - p_true
    absolute = float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
    r, t = best_rigid(p_model.T, p_true.T)
    f = p_model @ r.T + t - p_true
    return absolute, float(np.sqrt(np.mean(np.sum(f * f, axis=1))))


@dataclass(frozen=True)
class BestGeometric:
    """The best geometric model of a robot (module docstring).

    ``model`` the fitted model; ``rank`` the number of parameter combinations the fit
    poses determine, of ``n_params``; ``fit_rms_mm`` the RMS position residual at the fit
    poses (what the geometry cannot explain there); ``nfev`` the evaluations used.
    """

    model: RobotModel = field(repr=False)
    rank: int
    n_params: int
    fit_rms_mm: float
    nfev: int

    def summary(self) -> str:
        return (f"best geometric model: {self.rank} of {self.n_params} parameter "
                f"combinations, residual {self.fit_rms_mm * 1e3:.2f} um RMS at the fit "
                f"poses ({self.nfev} evaluations)")


def best_geometric_model(nominal, fit_q: np.ndarray, true_positions_mm: np.ndarray
                         ) -> BestGeometric:
    """Fit every identifiable geometric parameter to static positions (module docstring).

    Parameters
    ----------
    nominal:
        The nominal :class:`~dbbcal.kinematics.model.RobotModel` (the starting point).
    fit_q:
        (M, n) joint angles of the fit poses, rad.
    true_positions_mm:
        (M, 3) where the robot's tool ball is at rest there, mm (noise-free).

    The variables are the combinations ``z`` of ``x = x0 + D V_r z``: ``D`` is 1 for
    lengths and ``1 / L_c`` for angles (``L_c`` the RMS distance of the fit positions
    from the base origin), ``V_r`` the right singular vectors of the scaled position
    Jacobian at the nominal above :data:`RANK_RTOL`. The residual is solved by
    ``scipy.optimize.least_squares(method="lm")`` with the exact Jacobian.
    """
    q = np.asarray(fit_q, float)
    target = np.asarray(true_positions_mm, float).reshape(-1)
    x0 = nominal.params.copy()
    reach = float(np.sqrt(np.mean(np.sum(np.asarray(true_positions_mm) ** 2, axis=1))))
    scale = np.where(nominal.is_length, 1.0, 1.0 / reach)
    jac0 = nominal.param_jacobian(q).reshape(-1, x0.size) * scale
    _, s, vt = np.linalg.svd(jac0, full_matrices=False)
    rank = int(np.sum(s > RANK_RTOL * s[0]))
    basis = scale[:, None] * vt[:rank].T                          # (P, r): D V_r

    def residual(z):
        return nominal.with_params(x0 + basis @ z).fk_positions(q).reshape(-1) - target

    def jacobian(z):
        return nominal.with_params(x0 + basis @ z).param_jacobian(q).reshape(-1, x0.size) \
            @ basis

    sol = least_squares(residual, np.zeros(rank), jac=jacobian, method="lm",
                        xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=200)
    if not np.all(np.isfinite(sol.x)):
        raise ComputationError("best geometric model: the fit did not stay finite.")
    model = nominal.with_params(x0 + basis @ sol.x)
    fit_rms = float(np.sqrt(np.mean(sol.fun.reshape(-1, 3) ** 2) * 3))
    return BestGeometric(model, rank, int(x0.size), fit_rms, int(sol.nfev))


def static_positions(model, robot, q: np.ndarray) -> np.ndarray:
    """(M, 3) the tool positions ``model`` predicts at the static poses ``q`` of
    ``robot``: a :class:`~dbbcal.RobotModel` at the joints, a
    :class:`~dbbcal.compensation.calibrated_robot.CalibratedRobot` (parameter families) with
    the poses approached as the robot approaches them (its lost motion's flank)."""
    if hasattr(model, "families") and model.families:
        return model.fk_positions(q, robot.static_approach(q.shape[0]))
    return model.fk_positions(q)


def score_models(models: dict, robot, yardstick: Yardstick, with_best: bool = True
                 ) -> dict:
    """Scores of ``models`` (``{name: RobotModel}``) on the yardstick's held-out poses
    against ``robot`` (a :class:`~dbbcal.simulate.robot.VirtualRobot`, at the state it is
    in now: a cell with a clock is scored at its present time).

    Returns ``{"scores": {name: (absolute, after rigid) mm}, "best_geometric":
    BestGeometric}``; with ``with_best`` the best geometric model is fitted to the fit
    poses and scored as ``"best_geometric"``.
    """
    p_true = robot.static_position(yardstick.held_q)
    out: dict = {"scores": {}}
    for name, m in models.items():
        out["scores"][name] = rigid_scores(static_positions(m, robot, yardstick.held_q),
                                           p_true)
    if with_best:
        best = best_geometric_model(robot.nominal, yardstick.fit_q,
                                    robot.static_position(yardstick.fit_q))
        out["best_geometric"] = best
        out["scores"]["best_geometric"] = rigid_scores(
            best.model.fk_positions(yardstick.held_q), p_true)
    return out


def draw_scores(models: dict, robot, yardstick) -> dict:
    """``{"scores": {model: (abs, rigid)}, "best_rank", "best_fit_rms_mm"}`` on the
    yardstick's held-out poses, the oracle left out (its robot has no effects), the
    best geometric model fitted to this draw's robot (at its present clock)."""
    r = score_models({k: m for k, m in models.items() if k != "oracle"}, robot, yardstick)
    return {"scores": r["scores"], "best_rank": int(r["best_geometric"].rank),
            "best_fit_rms_mm": float(r["best_geometric"].fit_rms_mm)}


def summarise_yardstick(draws: list[dict]) -> dict:
    """The yardstick's figures: per draw ``{draw, fitted, model: (abs, rigid)}`` and the
    mean over the draws of each model's scores, mm; the best geometric model's ranks."""
    names = list(draws[0]["yardstick"]["scores"])
    per = [{"draw": d["draw"], "fitted": d["fitted"],
            **{m: list(d["yardstick"]["scores"][m]) for m in names}} for d in draws]
    mean = {m: {"abs_mean_mm": float(np.mean([p[m][0] for p in per])),
                "rigid_mean_mm": float(np.mean([p[m][1] for p in per]))} for m in names}
    return {"per_draw": per, "mean": mean,
            "best_rank": sorted({int(d["yardstick"]["best_rank"]) for d in draws})}


def summarise_domain(draws: list[dict]) -> dict:
    """Mean absolute RMS error over the validity domain's sampling (the gauge's poses),
    nominal and calibrated, mm, and the draws where it grew."""
    dom = [d for d in draws if "domain_abs_mm" in d]
    return {"nominal_mean_mm": float(np.mean([d["domain_abs_mm"]["nominal"] for d in dom])),
            "calibrated_mean_mm": float(np.mean([d["domain_abs_mm"]["calibrated"]
                                                 for d in dom])),
            "grew_in_draws": [d["draw"] for d in dom if d["domain_abs_mm"]["calibrated"]
                              > d["domain_abs_mm"]["nominal"]]}
