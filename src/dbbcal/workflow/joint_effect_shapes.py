"""The joint-level effects' shapes the ball-bar diagnosis fits, from the identification's
parameter families: one implementation of each effect for the calibration and the
diagnostics (:class:`~dbbcal.metrology.joint_signatures.JointOffsetShapes`).

A run's samples get the context of one continuous motion
(:func:`~dbbcal.identification.context.motion_context`: each joint's approach direction,
its travel since its last reversal, its rate from the sample times), every joint engaged
in its first direction of motion at the first sample (as after an approach in that
direction). The families' bases are per urad (lost motion, transmission) and per ms
(servo); these shapes are per rad and per s, the units the diagnosis reports from.

Lost motion is the families' flank that follows the motion with the transition equal to
the width b itself (:func:`~dbbcal.identification.families.bases.lost_motion_basis` with
``transition_rad = b``): the play operator of width b for a joint that travels at least b
between its reversals, which every joint of a ball-bar circle does (a back-and-forth
shorter than b restarts the transition where a play would not move: the families' model).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dbbcal.identification.context import SampleContext, motion_context
from dbbcal.identification.families.bases import (
    MS,
    URAD,
    play_columns,
    servo_basis,
    transmission_basis,
)

__all__ = ["FamilyShapes", "first_directions"]


def first_directions(joints_rad) -> np.ndarray:
    """(n,) the sign of each joint's first motion over the samples (N, n) rad (a change
    larger than :func:`~dbbcal.identification.context.motion_context`'s ``still_rad``), +1
    for a joint that never moves."""
    later = motion_context(np.asarray(joints_rad, float)).approach[1:]
    out = np.ones(later.shape[1])
    for j in range(later.shape[1]):
        moved = np.flatnonzero(later[:, j])
        if moved.size:
            out[j] = later[moved[0], j]
    return out


@dataclass(frozen=True, eq=False)
class FamilyShapes:
    """The families' joint offsets of one run (module docstring): ``joints_rad`` (N, n)
    rad in time order and their ``context``."""

    joints_rad: np.ndarray
    context: SampleContext
    _columns: dict = field(default_factory=dict, init=False, repr=False)
    """:meth:`_play_inputs`' arrays per joints."""

    @classmethod
    def of_run(cls, joints_rad, time_s=None) -> FamilyShapes:
        """The shapes of a run through ``joints_rad`` (N, n) rad, with ``time_s`` (N,) s
        for the rates (None: no servo lag)."""
        q = np.asarray(joints_rad, float)
        return cls(q, motion_context(q, time_s, approach0=first_directions(q)))

    @property
    def directions(self) -> np.ndarray:
        """(N, n) +1/-1: the context's approach (never 0: every joint starts engaged)."""
        return self.context.approach

    def lost_motion(self, joint: int, width_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """(offset (N,) rad, d offset / d width (N,)) of a play of ``width_rad`` rad in
        ``joint`` (1-based)."""
        w = float(width_rad)
        basis, slope = play_columns(self.context, joint, w)
        return w * (basis / URAD), slope / URAD

    def lost_motion_columns(self, joints, widths_rad) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`lost_motion` of several joints at once: ``joints`` (k,) 1-based,
        ``widths_rad`` (k,) rad (>= 0); ((N, k) offsets rad, (N, k) derivatives in the
        width). :func:`~dbbcal.identification.families.bases.play_columns`' expressions
        element by element, so every value is the bits of :meth:`lost_motion`'s (tested):
        the diagnosis's width fit evaluates every joint's play at each trial widths."""
        w = np.asarray(widths_rad, dtype=float)
        a, t, after, before = self._play_inputs(joints)
        if np.all(w > 0):       # (np.where of all True picks the first operand)
            basis = -0.5 * URAD * (a * (2.0 * np.minimum(1.0, t / w) - 1.0))
        else:
            engaged = w > 0                    # flank_state: a width of 0 switches at once
            ramp = np.minimum(1.0, t / np.where(engaged, w, 1.0))
            basis = -0.5 * URAD * np.where(engaged, a * (2.0 * ramp - 1.0), a)
        return w * (basis / URAD), np.where(t >= w, after, before)

    def _play_inputs(self, joints) -> tuple[np.ndarray, ...]:
        """(N, k) each: the context's approach and travel of ``joints`` (1-based), and
        the play's derivative once the transition is over and during it (``-0.5 URAD
        (+-a) / URAD``, as :meth:`lost_motion_columns` would take it element by element);
        kept per joints (the width fit asks for the same joints at every trial widths)."""
        key = tuple(int(j) for j in np.asarray(joints).reshape(-1))
        hit = self._columns.get(key)
        if hit is None:
            idx = np.asarray(key, dtype=int) - 1
            a = self.context.approach[:, idx]
            hit = self._columns[key] = (a, self.context.travel_rad[:, idx],
                                        -0.5 * URAD * a / URAD, -0.5 * URAD * -a / URAD)
        return hit

    def servo_lag(self) -> np.ndarray | None:
        """(N, n) rad per s of lag of each joint; None without sample times."""
        if self.context.qdot is None:
            return None
        n = self.joints_rad.shape[1]
        basis = servo_basis(self.joints_rad, self.context, joints=range(1, n + 1))
        return np.einsum("ijj->ij", basis) / MS

    def transmission(self, joint: int, orders) -> np.ndarray:
        """(N, 2 len(orders)) ``cos(h q), sin(h q)`` of ``joint`` (1-based) per order h."""
        terms = [(joint, float(h)) for h in np.asarray(orders, float).reshape(-1)]
        return transmission_basis(self.joints_rad, self.context,
                                  terms=terms)[:, joint - 1, :] / URAD
