"""What the ball-bar diagnosis needs of a run's joint-level effects: the joint-space offset
of each effect per sample and per unit of its parameter, for one run in time order.

The diagnosis (:mod:`~dbbcal.metrology.circle_signatures`) maps these offsets to the bar
reading through the robot's joint Jacobian (``s_j`` mm/rad) and fits them; it does not
model the effects itself. The shapes are those of the identification's parameter families
(:mod:`dbbcal.identification.families.bases`, with the samples' context of
:func:`dbbcal.identification.context.motion_context`), one implementation of each effect:
:class:`dbbcal.workflow.joint_effect_shapes.FamilyShapes` supplies them
(:func:`dbbcal.workflow.circle_diagnostics.run_signals` builds it with the run). This
module states the contract only, so that metrology does not import the identification
layer.

* lost motion: a play (backlash) of total width b (rad), the flank following the motion:
  the output trails the input by b/2 in the direction of motion and after a reversal
  stays put until the input has come back by b, the offset ``P_b[q] - q`` of the play
  operator ``P_b``. That is not linear in b (the transition lasts longer with a wider
  play), so the diagnosis fits b by Gauss-Newton on the offset and its derivative in b;
* servo lag: a following error of lag tau (s), the joint trailing its command by
  ``tau * qdot``: the offset per second of lag is ``-qdot`` (rad/s);
* transmission (cyclic) error of order h per joint revolution: ``a cos(h q) + b sin(h q)``
  (rad per rad of each amplitude).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

__all__ = ["JointOffsetShapes"]


class JointOffsetShapes(Protocol):
    """The joint-level effects' offsets of one run's N samples of an n-joint robot; joints
    are numbered from 1 (the families' convention)."""

    directions: np.ndarray
    """(N, n) the direction, +1 or -1, each joint last moved before each sample (the
    first one carried back to the start; +1 for a joint that never moves)."""

    def lost_motion(self, joint: int, width_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """(offset (N,) rad of a play of total width ``width_rad`` in joint ``joint``,
        engaged in its first direction of motion at the first sample; the derivative of
        that offset with respect to the width (N,), rad/rad)."""
        ...

    def lost_motion_columns(self, joints, widths_rad) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`lost_motion` of the 1-based ``joints`` (k,) at ``widths_rad`` (k,) at
        once, as ((N, k) offsets, (N, k) derivatives), each column the very values of
        :meth:`lost_motion` for its joint and width."""
        ...

    def servo_lag(self) -> np.ndarray | None:
        """(N, n) joint offsets per second of following lag, rad/s (``-qdot``); None when
        the run has no sample times."""
        ...

    def transmission(self, joint: int, orders) -> np.ndarray:
        """(N, 2 len(orders)) joint ``joint``'s offsets per rad of the amplitudes of a
        cyclic error at ``orders`` (per joint revolution): ``cos(h q), sin(h q)`` in turn."""
        ...
