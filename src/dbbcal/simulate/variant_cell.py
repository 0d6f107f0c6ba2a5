"""The independent-effects cell variant: its effect set and its drive chain.

:class:`VariantEffects` is to :mod:`.variant_effects` what
:class:`~dbbcal.simulate.effects.NonGeometric` is to :mod:`.effects`: every effect with
``enabled``, and ``only``, ``without``, ``off``. Passed as the ``effects`` of a
:class:`~dbbcal.simulate.robot.VirtualRobot`, the robot runs its commands through
:class:`VariantDrives` instead of the project's chain, so every measurement path
(:func:`~dbbcal.simulate.designed.measure_plan`,
:func:`~dbbcal.simulate.instruments.measure_circle`, the static replays) runs on it
unchanged. :func:`variant_cell_config` gives the designed-campaign cell with the
variant's bar-length error.

The chain per joint (continuous motion): command -> second-order servo (the motor angle
the controller logs) -> transmission harmonics -> lost motion (flank set by friction
and gravity torque) and torque-dependent deflection, solved together at the deflected
angles -> forward kinematics of the true model grown to the cell's clock. Static stops
skip the servo; there is no encoder quantisation and no repeatability draw in this
variant.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from dbbcal.errors import InputError
from dbbcal.simulate.designed import DesignedCellConfig
from dbbcal.simulate.effects import gravity_torques
from dbbcal.simulate.robot import JointResponse
from dbbcal.simulate.variant_effects import (
    BarLengthError,
    GradualLostMotion,
    GravityLoad,
    HardeningStiffness,
    SecondOrderServo,
    ThermalGrowth,
    TransmissionHarmonics,
)

__all__ = ["FIXED_POINT_PASSES", "VariantDrives", "VariantEffects", "variant_cell_config",
           "variant_effects"]

FIXED_POINT_PASSES = 3
"""Passes of ``q = x + lost_motion(T(q)) + theta(T(q))``. The map contracts by about
``|dT/dq| (h / T_w + 1 / k_lo)``, below 1e-2 on the EPSON preset (gravity torques change
by at most about 40 N m/rad), so after 3 passes the remainder is below 1e-9 rad
(tested: a fourth pass changes the angles by less than that)."""


@dataclass(frozen=True)
class VariantEffects:
    """All effects of the variant cell (module docstring; values in docs/virtual-cell.md)."""

    servo: SecondOrderServo = field(default_factory=SecondOrderServo)
    transmission: TransmissionHarmonics = field(default_factory=TransmissionHarmonics)
    lost_motion: GradualLostMotion = field(default_factory=GradualLostMotion)
    stiffness: HardeningStiffness = field(default_factory=HardeningStiffness)
    thermal: ThermalGrowth = field(default_factory=ThermalGrowth)
    bar_length: BarLengthError = field(default_factory=BarLengthError)
    load: GravityLoad = field(default_factory=GravityLoad)

    NAMES = ("servo", "transmission", "lost_motion", "stiffness", "thermal", "bar_length")

    def _check(self, names) -> None:
        bad = [n for n in names if n not in self.NAMES]
        if bad:
            raise InputError(f"unknown variant effect(s) {bad}; known: {', '.join(self.NAMES)}.")

    def only(self, *names: str) -> VariantEffects:
        """A copy with only the named effects on."""
        self._check(names)
        return replace(self, **{n: replace(getattr(self, n), enabled=n in names)
                                for n in self.NAMES})

    def without(self, *names: str) -> VariantEffects:
        """A copy with the named effects off."""
        self._check(names)
        return replace(self, **{n: replace(getattr(self, n), enabled=False) for n in names})

    def off(self) -> VariantEffects:
        """A copy with every effect off (a purely geometric robot, an exact bar)."""
        return self.only()

    def enabled_names(self) -> list[str]:
        return [n for n in self.NAMES if getattr(self, n).enabled]

    def bind(self, robot) -> VariantDrives:
        """The drive chain of ``robot`` (a :class:`~dbbcal.simulate.robot.VirtualRobot`)."""
        return VariantDrives(self, robot.true, int(robot.seed))


def variant_effects() -> VariantEffects:
    """The variant's default effects (docs/virtual-cell.md gives each value's source)."""
    return VariantEffects()


class VariantDrives:
    """The variant's drive chain bound to one robot: the transmission phases drawn from
    its seed and the cell's clock (``clock_s``, s since the arm started moving).

    Parameters
    ----------
    effects:
        The effect set.
    true:
        The robot's true (cold) geometry.
    seed:
        The robot's seed (phases from ``default_rng([seed, 0x3B])``).
    """

    def __init__(self, effects: VariantEffects, true, seed: int) -> None:
        self.effects = effects
        self.true = true
        n = true.n_joints
        self._te = effects.transmission.tables(n, np.random.default_rng([int(seed), 0x3B]))
        self.clock_s = float(effects.thermal.start_s)

    # ------------------------------------------------------------------ clock
    def geometry(self, t_s: float | None = None):
        """The true geometry at clock ``t_s`` (default: now)."""
        return self.effects.thermal.geometry_at(self.true, self.clock_s if t_s is None
                                                else t_s)

    def start_setup(self) -> None:
        """A new set-up: the operator moves the centre ball (the clock advances)."""
        if self.effects.thermal.enabled:
            self.clock_s += float(self.effects.thermal.setup_change_s)

    # ------------------------------------------------------------------ chain
    def links(self, model, motor: np.ndarray, direction: np.ndarray) -> np.ndarray:
        """Link angles (N, n) for motor angles (N, n) and Dahl direction states (N, n),
        on the geometry ``model`` (whose frames carry the gravity torques)."""
        eff = self.effects
        x = motor
        if eff.transmission.enabled:
            x = x + TransmissionHarmonics.evaluate(x, *self._te)
        if not (eff.lost_motion.enabled or eff.stiffness.enabled):
            return x
        q = x
        for _ in range(FIXED_POINT_PASSES):
            q = self._loaded(model, x, direction, q)
        return q

    def _loaded(self, model, x, direction, q) -> np.ndarray:
        """One pass of the fixed point: ``x`` plus lost motion and deflection under the
        gravity torques at the angles ``q``."""
        eff = self.effects
        torque = gravity_torques(model, q, eff.load)
        out = x
        if eff.lost_motion.enabled:
            out = out + eff.lost_motion.offset(direction, torque)
        if eff.stiffness.enabled:
            out = out + eff.stiffness.deflection(torque)
        return out

    def _directions(self, motor: np.ndarray) -> np.ndarray:
        if self.effects.lost_motion.enabled:
            return self.effects.lost_motion.directions(motor)
        return np.zeros_like(motor)

    def respond(self, times_s: np.ndarray, q_cmd: np.ndarray, rows=None):
        """Continuous motion (as :meth:`VirtualRobot.respond`); the geometry is that of
        the clock at the middle of the motion (a 12 s circle changes the thermal growth
        by at most 12 s / ``time_constant_s`` of it: 0.5 % at 40 min), and the clock then
        advances by the motion and ``circle_overhead_s``."""
        eff = self.effects
        span = float(times_s[-1] - times_s[0]) if times_s.size else 0.0
        model = self.geometry(self.clock_s + 0.5 * span)
        motor = eff.servo.apply(times_s, q_cmd)
        d = self._directions(motor)
        if rows is not None:
            motor, d = motor[rows], d[rows]
        out = self.links(model, motor, d)
        if eff.thermal.enabled:
            self.clock_s += span + float(eff.thermal.circle_overhead_s)
        return JointResponse(motor, out, model.fk_positions(out))

    def static_response(self, q_path: np.ndarray, stops):
        """Point-to-point motion through ``q_path`` (M, n), the response at the stops
        (K,): no servo; the lost motion's direction follows the whole path."""
        idx = np.asarray(stops, dtype=int).reshape(-1)
        model = self.geometry()
        d = self._directions(q_path)[idx]
        out = self.links(model, q_path[idx], d)
        return JointResponse(q_path[idx], out, model.fk_positions(out))

    def static_position(self, q: np.ndarray) -> np.ndarray:
        """Tool-ball centres (K, 3), mm, at rest at ``q`` (K, n), each approached on its
        own in ``lost_motion.initial_direction``, at the clock's present time."""
        model = self.geometry()
        n = q.shape[1]
        d0 = np.broadcast_to(np.sign(np.asarray(self.effects.lost_motion.initial_direction,
                                                float)), (n,))
        d = np.broadcast_to(np.where(d0 == 0, 1.0, d0), q.shape)
        return model.fk_positions(self.links(model, q, d))


def variant_cell_config(seed: int = 0, effects: VariantEffects | None = None, **config):
    """A :class:`~dbbcal.simulate.designed.DesignedCellConfig` on the variant cell:
    ``effects`` (default :func:`variant_effects`) as the robot's effects and their bar
    length error as the instrument's; ``config`` sets the other fields."""
    eff = effects if effects is not None else variant_effects()
    if not isinstance(eff, VariantEffects):
        raise InputError("variant_cell_config: effects must be a VariantEffects.")
    return DesignedCellConfig(seed=seed, effects=eff,
                              bar_length_error_mm=eff.bar_length.value_mm, **config)
