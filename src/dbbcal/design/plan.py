"""Campaign design: the ball-bar set-ups that identify the most of a robot.

:func:`design_campaign` generates runnable candidate circles
(:mod:`~dbbcal.design.candidates`), computes the generic rank of distance data
for this robot and tool (``max_rank``), chooses set-ups and circles by the D-criterion
with a cost for moving the pivot (:mod:`~dbbcal.design.selection`), solves each
chosen circle's joint program at ``program_step_deg`` and checks it, analyses the plan's
identifiability as the calibration will (rank at tolerance 1e-8, rank under the noise
rule) and predicts its accuracy to first order (:func:`predict_linear`).
:func:`~dbbcal.design.plan_folder.write_design` writes the folder.

**Linear prediction.** With prior errors ``x ~ N(0, diag(prior^2))`` of the considered
parameters and unit-weight noise on the plan's projected, noise-weighted Jacobian ``J``,
the calibration fits the identifiable subset ``S`` (least squares), so the remaining
error is ``e = (I - E_S J_S^+ J) x - E_S J_S^+ eps`` with covariance
``K diag(prior^2) K^T + E_S (J_S^T J_S)^-1 E_S^T``. Its effect at the validation poses
(random points of the validation volume, tool tilted up to ``validation_tilt_deg`` from
vertical) is the RMS position error, absolute and after the best rigid motion of the
validation points (six columns projected out). First order, geometric errors of the
considered parameters only: the Monte Carlo on the virtual cell adds the rest.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from dbbcal.campaign import circle_joints
from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM
from dbbcal.design.candidates import (
    Candidate,
    DesignOptions,
    design_seeds,
    generate_candidates,
    reading_gradients,
)
from dbbcal.design.selection import _project_out, analyse_plan, generic_rank, select
from dbbcal.design.setup_geometry import arc_angles_deg, default_volume
from dbbcal.design.validation import add_validation_circles, with_reverse_runs
from dbbcal.errors import ComputationError, InputError
from dbbcal.kinematics.circle_paths import circle_points, tool_poses
from dbbcal.kinematics.ik import solve_ik_detailed
from dbbcal.kinematics.jacobian import position_jacobian
from dbbcal.kinematics.model import RobotModel

__all__ = ["DesignResult", "design_campaign", "predict_linear", "validation_poses"]


@dataclass
class DesignResult:
    """What :func:`design_campaign` planned and computed."""

    robot: RobotModel
    robot_ref: str
    options: DesignOptions
    columns: np.ndarray
    reach_mm: float
    setups: list[list[Candidate]]
    programs: list[list[tuple[np.ndarray, np.ndarray]]]
    rank: int
    rank_at_noise: int
    max_rank: int
    identifiable: list[str]
    unidentifiable: list[str]
    n_candidates: int
    predicted: dict
    paper_rank: int | None = None
    timings_s: dict = field(default_factory=dict)
    logdet: float = 0.0
    validation: dict = field(default_factory=dict)
    """The fold check of :mod:`dbbcal.design.validation` (and the circles it added)."""

    @property
    def considered(self) -> list[str]:
        return [self.robot.param_names[i] for i in self.columns]

    @property
    def n_circles(self) -> int:
        return sum(len(s) for s in self.setups)

    def cost(self) -> float:
        o = self.options
        return len(self.setups) * o.pivot_cost + self.n_circles * o.circle_cost


def _columns(model, consider: str) -> np.ndarray:
    nk = model.n_kinematic
    if consider == "joint":
        return np.arange(nk)
    if consider == "joint+tool":
        return np.r_[np.arange(nk), np.arange(nk + 6, nk + 12)]
    raise InputError(f"consider {consider!r}: use 'joint' or 'joint+tool'.")


def _reach(model) -> float:
    """Characteristic length R (mm): 95th percentile of the tool point's distance from the
    base origin over seeded random joint vectors inside the limits."""
    rng = np.random.default_rng(20261)
    lo = np.where(np.isfinite(model.limits[:, 0]), model.limits[:, 0], -np.pi)
    hi = np.where(np.isfinite(model.limits[:, 1]), model.limits[:, 1], np.pi)
    q = rng.uniform(np.maximum(lo, -np.pi), np.minimum(hi, np.pi), (4000, model.n_joints))
    return float(np.round(np.percentile(np.linalg.norm(model.fk_positions(q), axis=1), 95)))


def validation_poses(model, volume, n: int, tilt_deg: float, seed: int):
    """Held-out poses: ``(q (M, n) rad, points (M, 3) mm)``, M <= n.

    Uniform random points of ``volume``; the tool tilted from vertical by a uniform random
    angle in a disc of radius ``tilt_deg`` (roll 180 + a, pitch b); nominal IK from the
    deterministic seeds, points not reached dropped (seeded, reproducible).
    """
    rng = np.random.default_rng([int(seed), 0x7A])
    pts = volume.sample(n, rng)
    rad = tilt_deg * np.sqrt(rng.uniform(0, 1, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    rpy = np.stack([180.0 + rad * np.cos(phi), rad * np.sin(phi), np.zeros(n)], axis=1)
    poses = np.concatenate([tool_poses(p[None], np.radians(r)) for p, r in zip(pts, rpy,
                                                                                 strict=True)])
    q = np.zeros((n, model.n_joints))
    done = np.zeros(n, bool)
    for s in design_seeds(model):
        todo = np.flatnonzero(~done)
        if not todo.size:
            break
        r = solve_ik_detailed(model, poses[todo], s[None], restarts=0, diagnose=False)
        q[todo[r.converged]] = r.q[r.converged]
        done[todo[r.converged]] = True
    return q[done], pts[done]


def _rigid_basis(points: np.ndarray) -> np.ndarray:
    """Orthonormal basis (3M, 6) of the rigid motions of points (M, 3), component-major
    rows (x of every point, then y, then z)."""
    m = points.shape[0]
    cols = []
    for k in range(3):
        t = np.zeros((3, m))
        t[k] = 1.0
        cols.append(t.reshape(-1))
    for k in range(3):
        u = np.zeros(3)
        u[k] = 1.0
        cols.append(np.cross(u, points - points.mean(axis=0)).T.reshape(-1))
    q, _ = np.linalg.qr(np.stack(cols, axis=1))
    return q


def predict_linear(model, columns, groups, reach_mm: float, identifiable_idx,
                   prior_sd: np.ndarray, q_val: np.ndarray) -> dict:
    """First-order prediction (module docstring): RMS position errors (mm) at the
    validation joints ``q_val`` before and after calibration, absolute and after a rigid
    fit, plus the part of "after" due to noise alone."""
    cols = np.asarray(columns, int)
    scale = np.where(model.is_length[cols], 1.0, 1.0 / reach_mm)
    blocks = []
    for cands in groups:
        r = np.vstack([c.rows for c in cands])
        n = np.vstack([c.centre_rows for c in cands])
        blocks.append(_project_out(r, n))
    j = np.vstack(blocks)
    p_dim = cols.size
    s_idx = np.asarray(identifiable_idx, int)
    sigma_s = prior_sd / scale                        # prior sd in scaled coordinates
    k_mat = np.eye(p_dim)
    noise_cov = np.zeros((p_dim, p_dim))
    if s_idx.size:
        js = j[:, s_idx]
        pinv = np.linalg.pinv(js)
        k_mat[s_idx] -= pinv @ j
        noise_cov[np.ix_(s_idx, s_idx)] = pinv @ pinv.T
    cov_after = (k_mat * sigma_s**2) @ k_mat.T + noise_cov
    cov_before = np.diag(sigma_s**2)
    p, jac = position_jacobian(model, q_val, columns=cols)          # (3, P, M)
    jv = jac.transpose(0, 2, 1).reshape(-1, p_dim) * scale           # component-major rows
    basis = _rigid_basis(p.T)
    m = q_val.shape[0]

    def rms(cov, rigid):
        g = jv @ cov @ jv.T
        if rigid:
            g = g - basis @ (basis.T @ g)
            g = g - (g @ basis) @ basis.T
        return float(np.sqrt(max(np.trace(g), 0.0) / m))

    return {
        "method": "first order: prior geometric errors of the considered parameters, "
                  "the bar's noise, identifiable subset fitted",
        "validation_poses": int(m),
        "before_abs_mm": rms(cov_before, False),
        "before_rigid_mm": rms(cov_before, True),
        "after_abs_mm": rms(cov_after, False),
        "after_rigid_mm": rms(cov_after, True),
        "after_noise_only_rigid_mm": rms(noise_cov, True),
    }


def _program(model, cand: Candidate, step_deg: float):
    """Joint program of a chosen circle: bar angles (deg) and joints (rad) every
    ``step_deg``, by IK seeded at the nearest candidate pose; checked to 1e-6 mm, inside
    the limits and continuous (no joint step above 4 times the bar-angle step, at least
    5 deg: the candidates' rule)."""
    ang = arc_angles_deg(cand.start_deg, cand.span_deg, cand.direction, step_deg)
    near = np.argmin(np.abs(((ang[:, None] - cand.angles_deg[None, :]) + 180.0) % 360.0
                            - 180.0), axis=1)
    pts = circle_points(cand.centre_mm, cand.bar_length_mm, np.radians(ang), cand.frame)
    poses = tool_poses(pts, np.radians(cand.tool_rpy_deg))
    res = solve_ik_detailed(model, poses, cand.q[near], restarts=0, diagnose=False)
    reach = np.abs(model.fk_positions(res.q) - pts).max()
    lim = model.limits
    inside = np.all((res.q >= lim[:, 0]) & (res.q <= lim[:, 1]))
    jump = np.abs(np.diff(res.q, axis=0)).max() if len(ang) > 1 else 0.0
    # the candidate check allows 20 deg per 5 deg of bar angle (no branch change)
    if not res.converged.all() or reach > 1e-6 or not inside or \
            jump > np.radians(max(5.0, 4.0 * step_deg)):
        raise ComputationError(
            f"the joint program of a chosen circle (pivot {cand.centre_mm.tolist()}, plane "
            f"{cand.plane}, tool {cand.tool_rpy_deg.tolist()}) failed its check at "
            f"{step_deg:g} deg steps (reach {reach:.3g} mm, inside limits {inside}, largest "
            f"joint step {np.degrees(jump):.3g} deg); use a larger --step or another grid.")
    return ang, res.q


def paper_rank(model, columns, reach_mm, opts) -> int | None:
    """Structural rank of the paper's campaign (Table 4 centres, tool vertical, 150 mm bar,
    one centre per circle) on this robot, or None if its circles are out of reach."""
    a = np.radians(np.arange(0.0, 360.0, opts.step_deg))
    scale = np.where(model.is_length[columns], 1.0, 1.0 / reach_mm)
    w = np.sqrt(opts.readings_per_deg * opts.step_deg) / opts.noise_mm
    groups = []
    try:
        for c in PAPER_CENTRES_MM:
            q = circle_joints(model, c, 150.0, a, np.radians([180.0, 0.0, 0.0]),
                              seed_rad=design_seeds(model)[0])
            pts = circle_points(c, 150.0, a, "xy")
            e = (pts - c) / 150.0
            g, _ = reading_gradients(model, q, q[0], e, columns)
            groups.append([Candidate(0, c, "xy", np.eye(3), np.array([180.0, 0, 0]), 150.0,
                                     0.0, 360.0, "ccw", np.degrees(a), q, g * scale * w,
                                     -e * w, 360)])
    except (InputError, ComputationError):
        return None
    structural, _ = analyse_plan(model, columns, groups, reach_mm, opts.noise_mm,
                                 opts.max_std_mm, w)
    return int(structural.rank)


def design_campaign(model, opts: DesignOptions | None = None, *, robot_ref: str = "",
                    program_step_deg: float = 1.0, progress=None) -> DesignResult:
    """Plan a ball-bar campaign for ``model`` (see the module docstring).

    Raises ComputationError when no candidate circle passes the checks (the message
    gives the counts of rejections by reason).
    """
    opts = opts or DesignOptions()
    opts.rejected = {}
    t0 = time.perf_counter()
    timings = {}
    cols = _columns(model, opts.consider)
    reach = _reach(model)
    if opts.volume is None:
        opts.volume = default_volume(model, opts.floor_z_mm, design_seeds(model)[0])
    max_rank, v, _ = generic_rank(model, cols, reach, seed=opts.seed)
    timings["generic_rank"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    _, cands = generate_candidates(model, opts, cols, reach)
    timings["candidates"] = time.perf_counter() - t1
    if progress:
        progress("candidates", 1, 3)
    if not cands:
        why = ", ".join(f"{k}: {n}" for k, n in sorted(opts.rejected.items())) or "none tried"
        raise ComputationError(f"no candidate circle passes the checks ({why}); widen the "
                               "validation volume, relax the clearances or the singularity "
                               "margin, or give other bar lengths.")
    t1 = time.perf_counter()
    sel = select(cands, v, max_setups=opts.max_setups, max_circles=opts.max_circles,
                 pivot_cost=opts.pivot_cost, circle_cost=opts.circle_cost,
                 min_setups=opts.min_setups)
    timings["selection"] = time.perf_counter() - t1
    if progress:
        progress("selection", 2, 3)
    by_pivot: dict[int, list[Candidate]] = {}
    for i in sel["chosen"]:
        by_pivot.setdefault(cands[i].pivot, []).append(cands[i])
    groups = [by_pivot[k] for k in sorted(by_pivot)]
    if opts.both_directions:
        groups = with_reverse_runs(groups)
    t1 = time.perf_counter()
    programs = [[_program(model, c, program_step_deg) for c in g] for g in groups]
    timings["programs"] = time.perf_counter() - t1
    t1 = time.perf_counter()
    chosen = {id(c) for g in groups for c in g}
    spare = sorted((c for c in cands if id(c) not in chosen
                    and c.pivot in {g[0].pivot for g in groups}),
                   key=lambda c: -float(np.trace(c.info[0])))
    groups, programs, check, added = add_validation_circles(
        model, cols, groups, programs, spare, lambda c: _program(model, c, program_step_deg),
        {"reach_mm": reach, "noise_mm": opts.noise_mm,
         "correlation_deg": opts.correlation_deg, "program_step_deg": program_step_deg},
        opts.both_directions, opts.max_validation_circles)
    check["circles_added"] = int(added)
    timings["fold_check"] = time.perf_counter() - t1
    w = np.sqrt(opts.readings_per_deg * opts.step_deg) / opts.noise_mm
    structural, at_noise = analyse_plan(model, cols, groups, reach, opts.noise_mm,
                                        opts.max_std_mm, w)
    names = [model.param_names[i] for i in cols]
    prior = np.where(model.is_length[cols], opts.prior_length_mm,
                     np.radians(opts.prior_angle_deg))
    q_val, _ = validation_poses(model, opts.volume, opts.validation_points,
                                opts.validation_tilt_deg, opts.seed)
    ident_idx = [names.index(n) for n in at_noise.identifiable]
    predicted = predict_linear(model, cols, groups, reach, ident_idx, prior, q_val)
    base = paper_rank(model, cols, reach, opts)
    if progress:
        progress("analysis", 3, 3)
    timings["total"] = time.perf_counter() - t0
    return DesignResult(
        robot=model, robot_ref=robot_ref, options=opts, columns=cols, reach_mm=reach,
        setups=groups, programs=programs, rank=int(structural.rank),
        rank_at_noise=int(at_noise.rank), max_rank=int(max_rank),
        identifiable=list(structural.identifiable),
        unidentifiable=list(structural.unidentifiable), n_candidates=len(cands),
        predicted=predicted, paper_rank=base, timings_s=timings, logdet=float(sel["logdet"]),
        validation=check)
