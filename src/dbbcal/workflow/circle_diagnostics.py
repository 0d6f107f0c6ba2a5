"""The ranked diagnostics of circle tests with the robot's kinematics: per circle (one run)
and per set-up (its CCW and CW runs together), in um
(:func:`dbbcal.metrology.effect_diagnosis.diagnose_effects`).

What ties the joint-level effects (lost motion, reversal spikes, cyclic error, servo
mismatch: joint-space offsets, those of the identification's parameter families,
:mod:`dbbcal.workflow.joint_effect_shapes`) to the bar is the
robot's joint Jacobian: a joint offset ``delta q_j`` moves the tool ball by ``J_j(q)
delta q_j`` (the position rows of the geometric Jacobian, mm/rad) and changes the reading
by the radial component of that, ``s_j = u_r . J_j(q)``, with ``u_r = cos t u + sin t v``
the bar's direction in the circle plane (axes u, v in the base frame) at the sample's bar
angle t. The joints are those of the samples: logged by the controller, or the nominal
inverse kinematics of the commanded points (a campaign circle without joint columns).
"""

from __future__ import annotations

import numpy as np

from dbbcal.kinematics.circle_paths import plane_frame
from dbbcal.metrology.circle_signatures import RunSignals
from dbbcal.metrology.cyclic_search import SharedExponentials
from dbbcal.metrology.effect_diagnosis import diagnose_effects
from dbbcal.metrology.effect_ranking import EffectRanking
from dbbcal.workflow.joint_effect_shapes import FamilyShapes

__all__ = ["radial_sensitivity", "rank_runs", "run_signals"]


def radial_sensitivity(model, joints_rad, angle_rad, plane="xy") -> np.ndarray:
    """(N, n) change of the bar reading per radian of each joint (mm/rad): ``u_r . J_j``.

    ``joints_rad`` (N, n) rad; ``angle_rad`` (N,) bar angles; ``plane`` a plane name or a
    (3, 3) frame (rows u, v, normal) of :func:`dbbcal.kinematics.circle_paths.plane_frame`.
    """
    frame = plane_frame(plane) if isinstance(plane, str) else np.asarray(plane, float)
    t = np.asarray(angle_rad, dtype=float).reshape(-1)
    u_r = np.cos(t)[:, None] * frame[0] + np.sin(t)[:, None] * frame[1]
    jac = model.joint_jacobian(np.asarray(joints_rad, dtype=float))[:, :3, :]
    return np.einsum("ni,nij->nj", u_r, jac)


def run_signals(angle_rad, radius_mm, nominal_radius_mm: float, *, time_s=None,
                joints_rad=None, model=None, plane="xy", name: str = "") -> RunSignals:
    """A run for the diagnosis: the sensitivities from ``model`` and the joint-level
    effects' shapes (:class:`~dbbcal.workflow.joint_effect_shapes.FamilyShapes`) when it
    and the joints are given (else the joint-level effects are fitted without the robot,
    or not at all).
    """
    q = None if joints_rad is None else np.asarray(joints_rad, float)
    t = None if time_s is None else np.asarray(time_s, float)
    s = shapes = None
    if model is not None and q is not None:
        s = radial_sensitivity(model, q, angle_rad, plane)
        shapes = FamilyShapes.of_run(q, t)
    return RunSignals(np.asarray(angle_rad, float),
                      np.asarray(radius_mm, float) - float(nominal_radius_mm),
                      float(nominal_radius_mm), t, q, s, name, shapes)


def rank_runs(runs: list[RunSignals], *, orders: int | None = None, source: str = "circle",
              exponentials: SharedExponentials | None = None) -> EffectRanking:
    """The ranked list of one run or of the runs of one set-up (the same bar length);
    ``exponentials``: kept across the diagnoses of one set-up's runs (one
    :class:`~dbbcal.metrology.cyclic_search.SharedExponentials` per set-up)."""
    return diagnose_effects(runs, orders=orders, source=source, exponentials=exponentials)
