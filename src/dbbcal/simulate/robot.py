"""The virtual robot: true geometry plus the non-geometric effects of its drives.

:class:`VirtualRobot` takes commanded joint trajectories ``(times, q_cmd)`` and returns
the actual tool-ball positions. The chain per joint is (see :mod:`.effects`): command ->
servo lag (continuous motion) -> encoder quantisation (the motor angle the controller
logs) -> transmission error -> backlash -> gravity compliance -> (static stops only)
repeatability; then the forward kinematics of the *true* model (nominal + geometric
errors) gives the tool-ball centre.

Effects in other forms plug in through :class:`DriveChain`: an ``effects`` object that is
not a :class:`~dbbcal.simulate.effects.NonGeometric` is bound to the robot
(``effects.bind(robot)``) and the robot's motions run through the bound chain instead
(the independent-effects variant, :mod:`dbbcal.simulate.variant_cell`). With the
project's effects nothing changes.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from dbbcal.errors import InputError
from dbbcal.identification.context import SampleContext
from dbbcal.kinematics.fk import as_joint_array
from dbbcal.kinematics.model import RobotModel
from dbbcal.simulate.effects import (
    ARCMIN,
    NonGeometric,
    TransmissionError,
    default_effects,
    gravity_torques,
)
from dbbcal.simulate.geometric import true_model

__all__ = ["BoundDrives", "DriveChain", "JointResponse", "VirtualRobot"]

ARCSEC = np.pi / (180.0 * 3600.0)


@dataclass
class JointResponse:
    """What the drives did with a command (all (N, n), rad).

    ``motor`` is the motor angle seen on the output side, as the controller logs it
    (after servo lag and quantisation); ``output`` the true link angle the forward
    kinematics uses; ``positions_mm`` (N, 3) the tool-ball centres.
    """

    motor: np.ndarray
    output: np.ndarray
    positions_mm: np.ndarray


class BoundDrives(Protocol):
    """A drive chain bound to one robot (what :meth:`DriveChain.bind` returns): the
    robot's motions after their inputs are checked (``q`` (N, n) rad, ``times_s`` (N,) s).
    """

    def respond(self, times_s: np.ndarray, q_cmd: np.ndarray, rows=None) -> JointResponse:
        """Continuous motion, as :meth:`VirtualRobot.respond`."""

    def static_response(self, q_path: np.ndarray, stops) -> JointResponse:
        """Point-to-point motion, as :meth:`VirtualRobot.static_response`."""

    def static_position(self, q: np.ndarray) -> np.ndarray:
        """Positions at rest, as :meth:`VirtualRobot.static_position`."""

    def start_setup(self) -> None:
        """The cell starts a new set-up (a chain with a clock advances it)."""


class DriveChain(Protocol):
    """Non-geometric effects in a form of their own (not a ``NonGeometric``)."""

    def enabled_names(self) -> list[str]:
        """Names of the effects switched on."""

    def bind(self, robot: VirtualRobot) -> BoundDrives:
        """The chain for ``robot`` (its true geometry and seed)."""


@dataclass
class VirtualRobot:
    """A robot with true kinematic parameters and drive effects.

    Parameters
    ----------
    nominal:
        The nominal model (what the controller knows).
    errors:
        Geometric errors ``{name: delta}`` (mm, rad) added to the nominal parameters.
    effects:
        The non-geometric effects (:func:`~dbbcal.simulate.effects.default_effects` if
        None); switch them off with ``effects.off()`` or ``effects.only(...)``. Any other
        :class:`DriveChain` (e.g. :class:`~dbbcal.simulate.variant_cell.VariantEffects`)
        runs the robot's motions through its own chain.
    seed:
        Seeds the random parts that belong to the robot (transmission-error phases and
        repeatability draws).
    """

    nominal: RobotModel
    errors: Mapping[str, float] = field(default_factory=dict)
    effects: NonGeometric | DriveChain | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if self.effects is None:
            self.effects = default_effects()
        self.true = true_model(self.nominal, dict(self.errors))
        self._drives: BoundDrives | None = None
        if not isinstance(self.effects, NonGeometric):
            self._drives = self.effects.bind(self)
            return
        n = self.nominal.n_joints
        rng = np.random.default_rng([int(self.seed), 0x7E])
        te: TransmissionError = self.effects.transmission
        self._te_tables = te.tables(n, rng)
        self._rng_repeat = np.random.default_rng([int(self.seed), 0x9E])

    def reseed_repeatability(self, seed) -> None:
        """Start the repeatability draws of :meth:`static_response` from ``seed`` (an int
        or a sequence of ints for ``numpy.random.default_rng``)."""
        self._rng_repeat = np.random.default_rng(seed)

    def start_setup(self) -> None:
        """Tell the cell a new set-up starts (the operator places the centre ball): the
        project's effects do not depend on it; a chain with a clock advances it."""
        if self._drives is not None:
            self._drives.start_setup()

    # ------------------------------------------------------------------ joint chain
    def _downstream(self, motor: np.ndarray, rows=None) -> np.ndarray:
        """Motor angles (N, n) -> link angles: transmission error, backlash, compliance.

        ``rows`` (optional indices): return only those samples. Backlash depends on the
        whole history, so it runs on all samples; the compliance, which depends only on
        the sample's own angles, is evaluated on the returned ones.
        """
        eff = self.effects
        q = motor
        if eff.transmission.enabled:
            q = q + TransmissionError.evaluate(q, *self._te_tables)
        q = eff.backlash.apply(q)
        if rows is not None:
            q = q[rows]
        if eff.compliance.enabled:
            stiff = np.asarray(eff.compliance.stiffness_nm_per_rad, dtype=float)
            q = q + gravity_torques(self.true, q, eff.compliance) / stiff[None, :]
        return q

    def respond(self, times_s, q_cmd, rows=None) -> JointResponse:
        """Continuous motion: the response to a commanded joint trajectory.

        Parameters
        ----------
        times_s:
            (N,) uniformly spaced sample times, s (the servo lag is integrated on them).
        q_cmd:
            (N, n) commanded joint angles, rad.
        rows:
            Optional sample indices (K,): the response is computed over the whole
            trajectory (lag and backlash depend on the history) but returned, and the
            per-sample parts (compliance, kinematics) evaluated, only at these samples.
        """
        q, _ = as_joint_array(self.nominal, q_cmd, "q_cmd")
        t = np.asarray(times_s, dtype=float).reshape(-1)
        if t.shape[0] != q.shape[0]:
            raise InputError(f"times_s has {t.shape[0]} samples, q_cmd {q.shape[0]}.")
        if self._drives is not None:
            return self._drives.respond(t, q, rows)
        motor = self.effects.servo_lag.apply(t, q)
        motor = self.effects.quantisation.apply(motor)
        out = self._downstream(motor, rows)
        if rows is not None:
            motor = motor[rows]
        return JointResponse(motor, out, self.true.fk_positions(out))

    def tool_positions(self, times_s, q_cmd) -> np.ndarray:
        """Actual tool-ball centres (N, 3), mm, for a commanded trajectory."""
        return self.respond(times_s, q_cmd).positions_mm

    def static_response(self, q_path, stops) -> JointResponse:
        """Point-to-point positioning: the robot moves through ``q_path`` (M, n) and stops
        at the sample indices ``stops`` (K,); returns the response at the stops.

        No servo lag (the robot has settled); backlash follows the whole path (so the
        approach direction matters); repeatability draws a new error per stop.
        """
        q, _ = as_joint_array(self.nominal, q_path, "q_path")
        idx = np.asarray(stops, dtype=int).reshape(-1)
        if self._drives is not None:
            return self._drives.static_response(q, idx)
        motor = self.effects.quantisation.apply(q)
        qq = self._downstream(motor)[idx]
        eff = self.effects
        if eff.repeatability.enabled:
            sig = np.broadcast_to(np.asarray(eff.repeatability.sigma_arcsec, float),
                                  (qq.shape[1],)) * ARCSEC
            qq = qq + self._rng_repeat.normal(size=qq.shape) * sig[None, :]
        return JointResponse(motor[idx], qq, self.true.fk_positions(qq))

    def static_approach(self, n_poses: int):
        """The :class:`~dbbcal.identification.context.SampleContext` of ``n_poses`` static
        poses as :meth:`static_position` reaches them: every joint approached in the lost
        motion's initial direction (the project's ``Backlash.initial_direction``, the
        variant's ``lost_motion.initial_direction``; 0 counts as +1), fully engaged, at
        rest, with the cell's own payload not stated (the tool point's lumped mass)."""
        n = self.nominal.n_joints
        lm = getattr(self.effects, "backlash", None) or getattr(self.effects, "lost_motion",
                                                                None)
        d0 = 1 if lm is None else lm.initial_direction
        d = np.sign(np.broadcast_to(np.asarray(d0, float), (n,)))
        d = np.where(d == 0, 1.0, d)
        return SampleContext(approach=np.broadcast_to(d, (n_poses, n)).copy(),
                             travel_rad=np.full((n_poses, n), np.inf))

    def static_position(self, q) -> np.ndarray:
        """Tool-ball centres (K, 3), mm, at rest at joint angles ``q`` (K, n), each
        approached on its own (backlash engaged as ``Backlash.initial_direction`` says;
        no repeatability draw). Used to place the centre ball at the taught point."""
        qa, _ = as_joint_array(self.nominal, q, "q")
        if self._drives is not None:
            return self._drives.static_position(qa)
        eff = self.effects
        motor = eff.quantisation.apply(qa)
        qq = motor
        if eff.transmission.enabled:
            qq = qq + TransmissionError.evaluate(qq, *self._te_tables)
        if eff.backlash.enabled:
            n = qa.shape[1]
            w = np.broadcast_to(np.asarray(eff.backlash.width_arcmin, float), (n,)) * ARCMIN
            d = np.broadcast_to(np.asarray(eff.backlash.initial_direction, int), (n,))
            qq = qq - 0.5 * w[None, :] * np.sign(d)[None, :]
        if eff.compliance.enabled:
            stiff = np.asarray(eff.compliance.stiffness_nm_per_rad, dtype=float)
            qq = qq + gravity_torques(self.true, qq, eff.compliance) / stiff[None, :]
        return self.true.fk_positions(qq)
