"""Drive effects of the independent-effects cell variant, in other forms than :mod:`.effects`.

The project's own cell (:mod:`dbbcal.simulate.effects`) models each drive effect in one
form; a calibration method tuned on it could fit those forms rather than the physics.
This module writes the same physics in other, equally plausible forms, so that an
accuracy claim can be checked on a cell its author did not shape (issue 22 item 3;
docs/virtual-cell.md, "The independent-effects variant"). All angles rad, times s,
torques N m, lengths mm, per joint unless said.

* :class:`SecondOrderServo`: each position loop is a second-order system
  ``q_m'' + 2 zeta w q_m' + w^2 q_m = w^2 q_cmd`` (not the first-order lag of
  :class:`~dbbcal.simulate.effects.ServoLag`): at a constant joint speed ``v`` it trails
  by ``2 zeta / w * v``, and it rings (``zeta < 1``) after the feed ramps.
* :class:`TransmissionHarmonics`: a transmission error at 3 per output turn (a
  three-lobed wave generator, or the three crankshafts of an RV-type reducer) and at
  the gear's own order (once per motor turn, ``"N"``), not the 1x/2x/2N of strain-wave
  gears in :class:`~dbbcal.simulate.effects.TransmissionError`.
* :class:`GradualLostMotion`: a smooth flank change (not a play operator's step). The
  flank the gear teeth bear on is set by the torque the drive transmits, Coulomb
  friction in the direction of motion against the gravity torque:
  ``delta = -h tanh((T_f d - T_g) / T_w)`` is added to the angle, with ``h`` half the
  lost motion, ``T_g`` the gravity torque, ``T_f`` the friction torque and ``d`` in
  [-1, 1] the direction of motion as a Dahl state of the input angle,
  ``dd/dx = (sgn(dx) - d) / lambda`` (exponential in the travel since the last
  reversal). On a joint that gravity loads far beyond its friction the flank follows
  the sign of the torque and a reversal of the motion moves nothing; on an unloaded
  joint it follows the motion, taken up gradually over a few ``lambda`` of travel.
* :class:`HardeningStiffness`: the joint deflection under its gravity torque is
  ``theta(T) = T / k_hi + (1 / k_lo - 1 / k_hi) T_k tanh(T / T_k)``: stiffness ``k_lo``
  near zero torque, rising to ``k_hi`` above the knee torque ``T_k``, as the torsional
  curves of strain-wave and cycloidal gears do (not the constant
  ``tau / k`` of :class:`~dbbcal.simulate.effects.Compliance`); the torque is evaluated
  at the deflected angles (a fixed point, not first order).
* :class:`ThermalGrowth`: every joint length (``d_j``, ``a_j``) grows as
  ``alpha dT_j (1 - exp(-t / tau))`` with the cell's clock ``t``.
* :class:`BarLengthError`: the bar's true length differs from the length it was
  calibrated to (an instrument error, read by the measurement path, not the robot).

The point masses of the gravity torques are :class:`GravityLoad` (the physics of
:func:`~dbbcal.simulate.effects.gravity_torques`, with this variant's masses).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbbcal.errors import InputError
from dbbcal.simulate.effects import ARCMIN, G_STANDARD, _vec

__all__ = [
    "BarLengthError",
    "GradualLostMotion",
    "GravityLoad",
    "HardeningStiffness",
    "SecondOrderServo",
    "ThermalGrowth",
    "TransmissionHarmonics",
    "dahl_direction",
]


# ------------------------------------------------------------------------ servo
@dataclass(frozen=True)
class SecondOrderServo:
    """Second-order position loop per joint (continuous motion only).

    Attributes
    ----------
    natural_hz:
        (n,) natural frequencies ``w / 2 pi``, Hz.
    damping:
        (n,) damping ratios ``zeta``.
    """

    natural_hz: tuple[float, ...] = (25.0, 24.0, 27.0, 28.0, 26.0, 30.0)
    damping: tuple[float, ...] = (0.72, 0.70, 0.76, 0.78, 0.74, 0.80)
    enabled: bool = True

    def following_lag_s(self, n: int) -> np.ndarray:
        """(n,) steady lag at constant speed, ``2 zeta / w``, s."""
        w = 2.0 * np.pi * _vec(self.natural_hz, n, "SecondOrderServo.natural_hz")
        return 2.0 * _vec(self.damping, n, "SecondOrderServo.damping") / w

    def apply(self, times_s: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Motor angles (N, n) for commands ``q`` (N, n) at uniformly spaced ``times_s``.

        Exact for a command linear between samples: the loop is discretised with a
        first-order hold (``scipy.signal.cont2discrete(..., method="foh")``) and run as a
        recursive filter from rest on the first command (``q_m = q_cmd[0]``,
        ``q_m' = 0``: the robot stands still before the motion starts).
        """
        if not self.enabled:
            return q
        from scipy.signal import cont2discrete, lfilter  # lazy: tests/test_import_graph.py

        t = np.asarray(times_s, dtype=float)
        if t.size < 2:
            return q
        h = np.diff(t)
        if np.max(np.abs(h - h[0])) > 1e-9 * max(1.0, abs(t[-1])):
            raise InputError("SecondOrderServo.apply: the times must be uniformly spaced.")
        n = q.shape[1]
        w = 2.0 * np.pi * _vec(self.natural_hz, n, "SecondOrderServo.natural_hz")
        zeta = _vec(self.damping, n, "SecondOrderServo.damping")
        if np.any(w <= 0) or np.any(zeta <= 0):
            raise InputError("SecondOrderServo: natural_hz and damping must be > 0.")
        out = np.empty_like(q)
        for j in range(n):
            num, den, _ = cont2discrete(([w[j] ** 2], [1.0, 2.0 * zeta[j] * w[j], w[j] ** 2]),
                                        float(h[0]), method="foh")
            out[:, j] = lfilter(np.ravel(num), den, q[:, j] - q[0, j]) + q[0, j]
        return out


# ------------------------------------------------------------------------ transmission
@dataclass(frozen=True)
class TransmissionHarmonics:
    """Transmission error ``e_j(q) = sum_h A_jh sin(k_jh q + phi_jh)`` per joint.

    Attributes
    ----------
    orders:
        Harmonic orders per output turn: numbers, or ``"N"`` for the gear ratio of the
        joint (once per motor turn).
    amplitudes_arcmin:
        (n, H) amplitudes, arc minutes (or one value per harmonic for every joint).
    gear_ratio:
        (n,) reduction ratios (for ``"N"``).
    """

    orders: tuple = (3, "N")
    amplitudes_arcmin: tuple = ((0.35, 0.03), (0.35, 0.03), (0.30, 0.03),
                                (0.25, 0.03), (0.25, 0.03), (0.20, 0.03))
    gear_ratio: tuple[float, ...] = (120.0, 120.0, 100.0, 80.0, 80.0, 50.0)
    enabled: bool = True

    def tables(self, n: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
        """``(orders (n, H), amplitudes rad (n, H), phases rad (n, H))``, the phases drawn
        uniformly in [0, 2 pi) from ``rng``."""
        ratio = _vec(self.gear_ratio, n, "TransmissionHarmonics.gear_ratio")
        k = np.empty((n, len(self.orders)))
        for i, h in enumerate(self.orders):
            if isinstance(h, str):
                if h.upper() != "N":
                    raise InputError(f"TransmissionHarmonics.orders: {h!r} is not a number "
                                     "or 'N' (the gear ratio).")
                k[:, i] = ratio
            else:
                k[:, i] = float(h)
        amp = np.broadcast_to(np.asarray(self.amplitudes_arcmin, float), k.shape) * ARCMIN
        return k, np.array(amp), rng.uniform(0.0, 2.0 * np.pi, size=k.shape)

    @staticmethod
    def evaluate(q: np.ndarray, orders, amp, ph) -> np.ndarray:
        """Transmission error (N, n), rad, at angles ``q`` (N, n)."""
        return np.einsum("jh,njh->nj", amp, np.sin(q[:, :, None] * orders + ph))


# ------------------------------------------------------------------------ gravity load
@dataclass(frozen=True)
class GravityLoad:
    """Point masses for the gravity torques (the attributes
    :func:`~dbbcal.simulate.effects.gravity_torques` reads): ``link_mass_kg[j]`` at the
    fraction ``link_com_fraction[j]`` of link j's constant segment, the payload at the
    tool point, gravity ``-gravity_m_s2`` along the base z."""

    link_mass_kg: tuple[float, ...] = (7.0, 4.0, 3.2, 2.0, 0.9, 0.3)
    link_com_fraction: tuple[float, ...] = (0.40, 0.45, 0.55, 0.50, 0.50, 0.50)
    payload_kg: float = 1.2
    gravity_m_s2: float = G_STANDARD


# ------------------------------------------------------------------------ lost motion
def dahl_direction(x: np.ndarray, transition: float, initial_direction: int = 1
                   ) -> np.ndarray:
    """The Dahl state of the direction of motion of ``x`` (N,): ``d`` (N,) in [-1, 1].

    ``dd/dx = (sgn(dx) - d) / transition``, solved exactly over each monotone run of
    ``x`` (``d = s + (d_s - s) exp(-|x - x_s| / transition)`` on a run of sign ``s``
    starting at ``x_s`` with ``d_s``), from ``d = initial_direction`` (the joint last
    approached in that direction). Flat stretches keep ``d``.
    """
    x = np.asarray(x, dtype=float)
    d = np.empty_like(x)
    if x.size == 0:
        return d
    if not transition > 0:
        raise InputError("dahl_direction: the transition must be > 0.")
    d0 = float(np.sign(initial_direction) or 1.0)
    sgn = np.sign(np.diff(x))
    nz = np.flatnonzero(sgn != 0)
    d[0] = d0
    if nz.size == 0:
        d[:] = d0
        return d
    # carry the last non-zero direction over flat stretches (the first one backwards)
    idx = np.maximum.accumulate(np.where(sgn != 0, np.arange(sgn.size), -1))
    sgn = np.where(idx >= 0, sgn[np.maximum(idx, 0)], sgn[nz[0]])
    change = np.flatnonzero(np.diff(sgn) != 0) + 1
    prev = d0
    for s, e in zip(np.r_[0, change], np.r_[change, sgn.size], strict=True):
        travel = np.abs(x[s + 1:e + 1] - x[s])
        run = sgn[s] + (prev - sgn[s]) * np.exp(-travel / transition)
        d[s + 1:e + 1] = run
        prev = run[-1]
    return d


@dataclass(frozen=True)
class GradualLostMotion:
    """Lost motion with a smooth flank change set by the transmitted torque.

    The angle gains ``-h tanh((T_f d - T_g) / T_w)`` (module docstring), ``h`` half of
    ``width_arcmin``.

    Attributes
    ----------
    width_arcmin:
        (n,) total lost motion (flank to flank), arc minutes.
    transition_arcmin:
        (n,) Dahl constant ``lambda`` of the direction state, arc minutes; at least
        twice the width, so that the output never moves against its input.
    friction_nm:
        (n,) Coulomb friction torque ``T_f`` of the joint, N m.
    flank_torque_nm:
        (n,) torque ``T_w`` over which the flank change is spread, N m.
    initial_direction:
        Direction (+1/-1, per joint or one value) of the last approach before a motion.
    """

    width_arcmin: tuple[float, ...] = (1.0, 1.0, 1.0, 1.3, 1.3, 1.3)
    transition_arcmin: tuple[float, ...] = (3.0,) * 6
    friction_nm: tuple[float, ...] = (1.5, 1.5, 1.0, 0.3, 0.3, 0.15)
    flank_torque_nm: tuple[float, ...] = (0.75, 0.75, 0.5, 0.15, 0.15, 0.075)
    initial_direction: tuple[int, ...] | int = 1
    enabled: bool = True

    def arrays(self, n: int) -> tuple[np.ndarray, ...]:
        """``(h rad, lambda rad, T_f, T_w, d0)``, each (n,), checked."""
        h = 0.5 * _vec(self.width_arcmin, n, "GradualLostMotion.width_arcmin") * ARCMIN
        lam = _vec(self.transition_arcmin, n, "GradualLostMotion.transition_arcmin") * ARCMIN
        tf = _vec(self.friction_nm, n, "GradualLostMotion.friction_nm")
        tw = _vec(self.flank_torque_nm, n, "GradualLostMotion.flank_torque_nm")
        if np.any(h < 0) or np.any(tf < 0) or np.any(tw <= 0):
            raise InputError("GradualLostMotion: width and friction must be >= 0 and "
                             "flank_torque_nm > 0.")
        # d|delta|/dx <= h (T_f / T_w) |dd/dx| <= h (T_f / T_w) 2 / lambda must stay <= 1
        if np.any(2.0 * h * (tf / tw) > lam + 1e-15):
            raise InputError("GradualLostMotion: transition_arcmin must be at least "
                             "width_arcmin * friction_nm / flank_torque_nm, or the output "
                             "would move against its input after a reversal.")
        d0 = np.broadcast_to(np.sign(np.asarray(self.initial_direction, float)), (n,))
        return h, lam, tf, tw, np.where(d0 == 0, 1.0, d0)

    def directions(self, x: np.ndarray) -> np.ndarray:
        """(N, n) Dahl direction states of input angles ``x`` (N, n)."""
        n = x.shape[1]
        _, lam, _, _, d0 = self.arrays(n)
        xt = np.ascontiguousarray(x.T)
        return np.ascontiguousarray(np.stack(
            [dahl_direction(xt[j], lam[j], int(d0[j])) for j in range(n)]).T)

    def offset(self, d: np.ndarray, torque: np.ndarray) -> np.ndarray:
        """(N, n) angle offset, rad, for direction states ``d`` and gravity torques."""
        h, _, tf, tw, _ = self.arrays(d.shape[1])
        return -h * np.tanh((tf * d - torque) / tw)


# ------------------------------------------------------------------------ stiffness
@dataclass(frozen=True)
class HardeningStiffness:
    """Torque-dependent joint stiffness (module docstring).

    Attributes
    ----------
    low_nm_per_rad, high_nm_per_rad:
        (n,) stiffness near zero torque and above the knee, N m/rad.
    knee_nm:
        (n,) torque of the transition, N m.
    """

    low_nm_per_rad: tuple[float, ...] = (2.8e4, 2.8e4, 1.4e4, 5.6e3, 5.6e3, 2.8e3)
    high_nm_per_rad: tuple[float, ...] = (7.0e4, 7.0e4, 3.5e4, 1.4e4, 1.4e4, 7.0e3)
    knee_nm: tuple[float, ...] = (10.0, 10.0, 5.0, 1.5, 1.5, 0.8)
    enabled: bool = True

    def deflection(self, torque: np.ndarray) -> np.ndarray:
        """(N, n) deflection, rad, under the torques (N, n), N m."""
        n = torque.shape[1]
        lo = _vec(self.low_nm_per_rad, n, "HardeningStiffness.low_nm_per_rad")
        hi = _vec(self.high_nm_per_rad, n, "HardeningStiffness.high_nm_per_rad")
        knee = _vec(self.knee_nm, n, "HardeningStiffness.knee_nm")
        if np.any(lo <= 0) or np.any(hi < lo) or np.any(knee <= 0):
            raise InputError("HardeningStiffness: need 0 < low <= high and knee > 0.")
        return torque / hi + (1.0 / lo - 1.0 / hi) * knee * np.tanh(torque / knee)

    def stiffness(self, torque: np.ndarray) -> np.ndarray:
        """(N, n) tangent stiffness ``dT / dtheta``, N m/rad, at the torques (N, n)."""
        n = torque.shape[1]
        lo = _vec(self.low_nm_per_rad, n, "HardeningStiffness.low_nm_per_rad")
        hi = _vec(self.high_nm_per_rad, n, "HardeningStiffness.high_nm_per_rad")
        knee = _vec(self.knee_nm, n, "HardeningStiffness.knee_nm")
        sech2 = 1.0 - np.tanh(torque / knee) ** 2            # no overflow at large torque
        return 1.0 / (1.0 / hi + (1.0 / lo - 1.0 / hi) * sech2)


# ------------------------------------------------------------------------ thermal
@dataclass(frozen=True)
class ThermalGrowth:
    """Growth of the joint lengths with the cell's clock.

    The lengths ``d_j, a_j`` of joint j are multiplied by
    ``1 + alpha_per_k * delta_t_k[j] * (1 - exp(-t / time_constant_s))``, ``t`` the
    seconds since the arm started moving. The clock starts a campaign at ``start_s``
    (a short warm-up), advances by each circle's motion plus ``circle_overhead_s``
    (program load, approach, the operator's start) and by ``setup_change_s`` per new
    set-up (moving the centre ball).
    """

    delta_t_k: tuple[float, ...] = (2.0, 4.0, 3.5, 3.0, 2.0, 1.0)
    alpha_per_k: float = 23e-6
    time_constant_s: float = 2400.0
    start_s: float = 600.0
    circle_overhead_s: float = 20.0
    setup_change_s: float = 300.0
    enabled: bool = True

    def growth(self, n: int, t_s: float) -> np.ndarray:
        """(n,) relative growth of each joint's lengths at clock ``t_s``."""
        dt = _vec(self.delta_t_k, n, "ThermalGrowth.delta_t_k")
        if not self.time_constant_s > 0:
            raise InputError("ThermalGrowth: time_constant_s must be > 0.")
        return self.alpha_per_k * dt * (1.0 - np.exp(-max(float(t_s), 0.0)
                                                      / self.time_constant_s))

    def geometry_at(self, model, t_s: float):
        """``model`` with its joint lengths grown to clock ``t_s``."""
        if not self.enabled:
            return model
        g = self.growth(model.n_joints, t_s)
        p = model.params.copy()
        joint_of = np.repeat(np.arange(model.n_joints), 4)
        lengths = np.flatnonzero(model.is_length[:model.n_kinematic])
        p[lengths] *= 1.0 + g[joint_of[lengths]]
        return model.with_params(p)


# ------------------------------------------------------------------------ instrument
@dataclass(frozen=True)
class BarLengthError:
    """The bar's true length minus the length it is believed to have, mm."""

    error_mm: float = 0.005
    enabled: bool = True

    @property
    def value_mm(self) -> float:
        """The error in effect (0 when off)."""
        return float(self.error_mm) if self.enabled else 0.0
