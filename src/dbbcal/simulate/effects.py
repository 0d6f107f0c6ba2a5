"""Non-geometric errors of the virtual robot, each configurable and each switchable off.

A joint command goes through the drive chain in this order (all per joint, radians):

1. **servo lag** (:class:`ServoLag`, continuous motion only): the motor follows the
   command through a first-order lag ``tau dq_m/dt = q_cmd - q_m``; at a constant joint
   speed w the motor trails by ``tau * w``, so the error grows with the feed rate and
   changes sign with the direction of motion. Unequal ``tau`` between joints (servo
   mismatch) distorts a circle into an ellipse, the classic ball-bar signature.
2. **encoder quantisation** (:class:`EncoderQuantisation`): the servo holds the motor on
   a whole encoder count, ``q_m <- step * round(q_m / step)``, with
   ``step = 2 pi / (2^bits * gear_ratio)`` on the output side.
3. **strain-wave gear transmission error** (:class:`TransmissionError`): the output
   angle differs from motor angle / ratio by ``sum_h A_h sin(h q + phi_h)``; harmonics
   1x and 2x per output revolution (eccentricity and ellipticity of the flexspline) and
   the wave-generator harmonic 2N per output revolution (N = gear ratio).
4. **backlash / lost motion** (:class:`Backlash`): a play operator of width ``b``: the
   output stays put until the input has moved ``b`` since the last reversal, so after a
   reversal the output trails the input by ``b/2`` in the direction of motion.
5. **joint compliance** (:class:`Compliance`): the gravity torque of point masses on
   the links plus the payload, through the frames of the true model, deflects each joint
   by ``tau_j / k_j``.
6. **repeatability** (:class:`Repeatability`, static positioning only): an independent
   random joint error per stop.

Default values (EPSON C4-class arm with strain-wave gears) and their sources are in
:func:`default_effects` and ``docs/virtual-cell.md``; docs/paper.md section 5 gives the
public figures (transmission accuracy 1-2 arcmin, lost motion 1-3 arcmin, repeatability
+-0.1 arcmin on the gear; a robot repeatability of about +-0.02-0.03 mm).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.linalg.lapack import dtbtrs

from dbbcal.errors import InputError
from dbbcal.kinematics.fk import segments_for
from dbbcal.kinematics.transforms import half_angle_cos_sin

__all__ = [
    "ARCMIN",
    "Backlash",
    "Compliance",
    "EncoderQuantisation",
    "NonGeometric",
    "Repeatability",
    "ServoLag",
    "TransmissionError",
    "default_effects",
    "gravity_torques",
    "play_operator",
]

ARCMIN = np.pi / (180.0 * 60.0)
"""One arc minute in radians."""

G_STANDARD = 9.80665
"""Standard gravity, m/s^2."""


def _vec(values, n: int, what: str) -> np.ndarray:
    a = np.asarray(values, dtype=float).reshape(-1)
    if a.size == 1:
        a = np.full(n, float(a[0]))
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise InputError(f"{what}: expected {n} finite values (one per joint); got {values!r}.")
    return a


# ------------------------------------------------------------------------ servo lag
@dataclass(frozen=True)
class ServoLag:
    """First-order tracking lag per joint in continuous motion.

    Attributes
    ----------
    tau_s:
        (n,) time constants, s. 0 on a joint means no lag there.
    """

    tau_s: tuple[float, ...]
    enabled: bool = True

    def apply(self, times_s: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Motor angles (N, n) for commands ``q`` (N, n) at ``times_s`` (N,), s.

        Exact solution of ``tau y' = u - y`` for a command that is linear between
        samples, starting at rest on the first command (the robot is still before the
        motion starts). Needs uniformly spaced times.

        Sampled, the solution is the recursion ``y[k] = a y[k-1] + b0 u[k] + b1 u[k-1]``
        with ``a = exp(-h / tau)``. It is solved as the unit lower-bidiagonal system
        ``y[k] - a y[k-1] = rhs[k]`` by LAPACK's banded triangular solve (``dtbtrs``,
        plain forward substitution: the same operations as the recursion), which
        spares importing ``scipy.signal`` (which pulls in scipy.stats) for one
        first-order filter.
        """
        if not self.enabled:
            return q

        t = np.asarray(times_s, dtype=float)
        if t.size < 2:
            return q
        h = np.diff(t)
        if np.max(np.abs(h - h[0])) > 1e-9 * max(1.0, abs(t[-1])):
            raise InputError("ServoLag.apply: the times must be uniformly spaced.")
        h = float(h[0])
        tau = _vec(self.tau_s, q.shape[1], "ServoLag.tau_s")
        lagged = np.flatnonzero(tau > 0)
        out = q.copy()
        if lagged.size == 0:
            return out
        a = np.exp(-h / tau[lagged])
        c = tau[lagged] * (1.0 - a) / h
        b0, b1 = 1.0 - c, c - a
        u = np.ascontiguousarray(q[:, lagged].T)  # one contiguous row per joint
        rhs = b0[:, None] * u
        rhs[:, 1:] += b1[:, None] * u[:, :-1]
        rhs[:, 0] += (b1 + a) * u[:, 0]  # at rest before the start: y[-1] = u[-1] = u[0]
        band = np.empty((2, t.size), order="F")
        band[0] = 1.0  # the unit diagonal (not read with diag="U")
        for row, j in enumerate(lagged):
            band[1] = -a[row]
            y, info = dtbtrs(band, rhs[row], uplo="L", diag="U")
            if info != 0:  # a unit diagonal is never singular; kept as a guard
                raise RuntimeError(f"ServoLag.apply: LAPACK dtbtrs returned info={info}.")
            out[:, j] = y.reshape(-1)
        return out


# ------------------------------------------------------------------------ quantisation
@dataclass(frozen=True)
class EncoderQuantisation:
    """Motor-side encoder: ``bits`` per motor turn, seen through the gear ratio.

    Attributes
    ----------
    bits:
        Encoder resolution, bits per motor revolution.
    gear_ratio:
        (n,) reduction ratios (motor turns per output turn).
    """

    bits: int = 17
    gear_ratio: tuple[float, ...] = (100.0,) * 6
    enabled: bool = True

    def step_rad(self, n: int) -> np.ndarray:
        """(n,) output-side quantisation step, rad."""
        ratio = _vec(self.gear_ratio, n, "EncoderQuantisation.gear_ratio")
        return 2.0 * np.pi / (2.0 ** int(self.bits) * ratio)

    def apply(self, q: np.ndarray) -> np.ndarray:
        """Quantised angles (N, n) for angles ``q`` (N, n), rad."""
        if not self.enabled:
            return q
        step = self.step_rad(q.shape[1])
        return np.round(q / step) * step


# ------------------------------------------------------------------------ transmission error
@dataclass(frozen=True)
class TransmissionError:
    """Periodic transmission error of strain-wave gears, per joint.

    ``e_j(q) = sum_h A_h sin(h q + phi_{j,h})`` with harmonics ``h`` per output revolution.
    ``harmonics`` entries are numbers, or the string ``"2N"`` for the wave-generator
    harmonic (twice the gear ratio of that joint: the flexspline is deformed twice per
    wave-generator turn). Phases are drawn per joint and harmonic from ``seed`` when the
    robot is built, unless given.

    Attributes
    ----------
    harmonics:
        Harmonic orders, e.g. ``(1, 2, "2N")``.
    amplitudes_arcmin:
        Amplitude of each harmonic, arc minutes (the same on every joint), or an
        (n, len(harmonics)) table.
    gear_ratio:
        (n,) reduction ratios (for ``"2N"``).
    phases_rad:
        Optional (n, len(harmonics)) phases; None draws them uniformly in [0, 2 pi).
    """

    harmonics: tuple = (1, 2, "2N")
    amplitudes_arcmin: tuple = (0.4, 0.25, 0.08)
    gear_ratio: tuple[float, ...] = (100.0,) * 6
    phases_rad: tuple | None = None
    enabled: bool = True

    def tables(self, n: int, rng: np.random.Generator | None) -> tuple[np.ndarray, ...]:
        """(orders (n, H), amplitudes rad (n, H), phases rad (n, H))."""
        ratio = _vec(self.gear_ratio, n, "TransmissionError.gear_ratio")
        orders = np.empty((n, len(self.harmonics)))
        for k, h in enumerate(self.harmonics):
            if isinstance(h, str):
                if h.upper() != "2N":
                    raise InputError(f"TransmissionError.harmonics: {h!r} is not a number or "
                                     "'2N' (the wave-generator harmonic).")
                orders[:, k] = 2.0 * ratio
            else:
                orders[:, k] = float(h)
        amp = np.asarray(self.amplitudes_arcmin, dtype=float)
        amp = np.broadcast_to(amp, (n, len(self.harmonics))) * ARCMIN
        if self.phases_rad is not None:
            ph = np.broadcast_to(np.asarray(self.phases_rad, dtype=float), orders.shape)
        else:
            if rng is None:
                raise InputError("TransmissionError: give phases_rad or a seeded rng.")
            ph = rng.uniform(0.0, 2.0 * np.pi, size=orders.shape)
        return orders, np.array(amp), np.array(ph)

    @staticmethod
    def evaluate(q: np.ndarray, orders, amp, ph) -> np.ndarray:
        """Transmission error (N, n), rad, at output angles ``q`` (N, n).

        Harmonics of order 1 and 2 (on every joint) are expanded from one cos/sin pair
        of ``q`` (``sin(q + p) = sin q cos p + cos q sin p``, and the double angle), the
        others are evaluated directly; the two agree to a few ulp.
        """
        qt = np.ascontiguousarray(q.T)          # joints first: per-joint factors broadcast
        out = np.zeros(qt.shape)                  # along long rows
        cs = None
        for h in range(orders.shape[1]):
            k = orders[:, h, None]
            a, p = amp[:, h, None], ph[:, h, None]
            if np.all(k == 1.0) or np.all(k == 2.0):
                if cs is None:
                    cs = half_angle_cos_sin(qt)
                c, s = cs
                if k[0, 0] == 2.0:
                    c, s = c * c - s * s, 2.0 * s * c
                out += (a * np.cos(p)) * s + (a * np.sin(p)) * c
            else:
                out += a * np.sin(qt * k + p)
        return np.ascontiguousarray(out.T)


# ------------------------------------------------------------------------ backlash
def play_operator(x: np.ndarray, width: float, initial_direction: int = 1) -> np.ndarray:
    """The play (backlash) operator on a sampled input ``x`` (N,), width ``width``.

    ``y_k = clip(y_{k-1}, x_k - width/2, x_k + width/2)``, starting fully engaged in
    ``initial_direction`` (``y_0 = x_0 - initial_direction * width / 2``, as after an
    approach in that direction). Vectorised over monotone runs of ``x``.
    """
    x = np.asarray(x, dtype=float)
    h = 0.5 * float(width)
    if h <= 0 or x.size == 0:
        return x.copy()
    y = np.empty_like(x)
    y0 = x[0] - np.sign(initial_direction or 1) * h
    dx = np.diff(x)
    sgn = np.sign(dx)
    # carry the last non-zero direction over flat stretches
    if np.any(sgn != 0):
        nz = np.flatnonzero(sgn != 0)
        idx = np.maximum.accumulate(np.where(sgn != 0, np.arange(sgn.size), -1))
        first = sgn[nz[0]]
        sgn = np.where(idx >= 0, sgn[np.maximum(idx, 0)], first)
    else:
        y[:] = y0
        return y
    # runs of equal direction: samples k = start+1 .. end of each run use x[k]
    change = np.flatnonzero(np.diff(sgn) != 0) + 1
    starts = np.r_[0, change]
    ends = np.r_[change, sgn.size]
    y[0] = y0
    prev = y0
    for s, e in zip(starts, ends, strict=True):
        seg = x[s + 1:e + 1]
        if sgn[s] > 0:
            run = np.maximum(prev, seg - h)
        else:
            run = np.minimum(prev, seg + h)
        y[s + 1:e + 1] = run
        prev = run[-1]
    return y


@dataclass(frozen=True)
class Backlash:
    """Lost motion per joint: a play operator of total width ``width_arcmin``.

    ``initial_direction`` (+1/-1 per joint or one value) says from which side each joint
    was last approached before a motion starts.
    """

    width_arcmin: tuple[float, ...] = (0.75, 0.75, 0.75, 1.0, 1.0, 1.0)
    initial_direction: tuple[int, ...] | int = 1
    enabled: bool = True

    def apply(self, q: np.ndarray) -> np.ndarray:
        """Output angles (N, n) for input angles ``q`` (N, n)."""
        if not self.enabled:
            return q
        n = q.shape[1]
        w = _vec(self.width_arcmin, n, "Backlash.width_arcmin") * ARCMIN
        d = np.broadcast_to(np.asarray(self.initial_direction, dtype=int), (n,))
        qt = np.ascontiguousarray(q.T)          # each joint's samples contiguous
        out = np.empty_like(qt)
        for j in range(n):
            out[j] = play_operator(qt[j], w[j], int(d[j]))
        return np.ascontiguousarray(out.T)


# ------------------------------------------------------------------------ compliance
@dataclass(frozen=True)
class Compliance:
    """Joint compliance under gravity and payload.

    Point masses: ``link_mass_kg[j]`` sits on link j (moved by joint j) at the fraction
    ``link_com_fraction[j]`` of the way from joint j's frame origin to joint j+1's
    (along the constant segment between them); the payload ``payload_kg`` (tool + ball
    bar holder + load) sits at the tool point. The gravity torque about each joint axis,
    ``tau_j = sum_{i >= j} z_j . ((p_i - o_j) x m_i g)``, deflects the joint by
    ``tau_j / k_j`` (``stiffness_nm_per_rad``). Gravity is ``-gravity_m_s2`` along the
    base z axis.
    """

    stiffness_nm_per_rad: tuple[float, ...] = (6.0e4, 6.0e4, 3.0e4, 1.2e4, 1.2e4, 6.0e3)
    link_mass_kg: tuple[float, ...] = (6.0, 4.5, 3.0, 2.5, 0.8, 0.3)
    link_com_fraction: tuple[float, ...] = (0.5,) * 6
    payload_kg: float = 1.0
    gravity_m_s2: float = G_STANDARD
    enabled: bool = True


def gravity_torques(model, q: np.ndarray, comp: Compliance) -> np.ndarray:
    """Gravity torques (N, n), N m, about each joint axis for joint angles ``q`` (N, n).

    Uses the segments of ``model`` (lengths mm, converted to m); the sign is that of the
    joint variable (a positive torque turns the joint in its positive direction). For a
    prismatic joint the entry is the generalised force ``-dU/dq`` along its axis, J per
    mm of travel (so its stiffness is in J/mm per mm; earlier versions gave it the
    moment formula of a revolute joint, which has no meaning for a slide).

    ``tau_j = z_j . (sum_{i >= j} m_i (p_i - o_j) x g)`` is evaluated in the frame of
    link j, where the joint axis is the local z: with ``a_j`` the mass-weighted sum of the
    mass points beyond joint j in that frame (kg mm) and ``gamma_j`` the base's vertical
    seen from it, ``tau_j = g (a_y gamma_x - a_x gamma_y)``. ``gamma`` is carried forward
    through the joints and ``a`` backward (a point of link j+1 maps into link j's frame
    by ``C_{j+1} V_{j+1}``: the constant segment after the joint's own motion), so no 4x4
    frame is formed: two passes over 3-vectors, about half the work of the frames.
    """
    n = model.n_joints
    mass = _vec(comp.link_mass_kg, n, "Compliance.link_mass_kg")
    frac = _vec(comp.link_com_fraction, n, "Compliance.link_com_fraction")
    segs = segments_for(model)
    m_beyond = np.cumsum(np.r_[mass, comp.payload_kg][::-1])[::-1]   # sum_{i >= j} m_i
    qt = np.ascontiguousarray(q.T)                                     # (n, N)
    n_pose = qt.shape[1]
    cos_sin = [None if model.prismatic[j] else half_angle_cos_sin(qt[j]) for j in range(n)]
    # forward: gamma_j = R_{j+1}^T e_Z, R_{j+1} the rotation of link j's frame (after V_j)
    gamma = np.empty((n, 3, n_pose))
    v = np.empty((3, n_pose))
    v[:] = segs[0][2, :3, None]                        # R_C0^T e_Z: row 2 of R_C0
    for j in range(n):
        if j > 0:
            np.matmul(segs[j][:3, :3].T, gamma[j - 1], out=v)
        if cos_sin[j] is None:                         # a translation: gamma unchanged
            gamma[j] = v
        else:
            c, s = cos_sin[j]
            gamma[j, 0] = c * v[0] + s * v[1]          # Rz(q)^T v
            gamma[j, 1] = c * v[1] - s * v[0]
            gamma[j, 2] = v[2]
    # backward: a_j, in link j's frame; mass point j sits at frac_j of the constant
    # segment to the next joint, the payload at the tool point
    g = comp.gravity_m_s2 * 1e-3                       # N/kg, and mm -> m
    tau = np.empty((n, n_pose))
    a = np.empty((3, n_pose))
    moved = np.empty((3, n_pose))
    a[:] = ((comp.payload_kg + mass[n - 1] * frac[n - 1]) * segs[n][:3, 3])[:, None]
    for j in range(n - 1, -1, -1):
        if j < n - 1:
            k = j + 1                                  # V_k then C_k carry a_k into frame j
            if cos_sin[k] is None:
                moved[:] = a
                moved[2] += m_beyond[k] * qt[k]
            else:
                c, s = cos_sin[k]
                moved[0] = c * a[0] - s * a[1]         # Rz(q) a
                moved[1] = s * a[0] + c * a[1]
                moved[2] = a[2]
            np.matmul(segs[k][:3, :3], moved, out=a)
            a += ((m_beyond[k] + mass[j] * frac[j]) * segs[k][:3, 3])[:, None]
        if cos_sin[j] is None:
            # a prismatic joint: the generalised force -dU/dq along its axis, J per mm
            # of travel (1e-3 of the force in N), as a revolute entry is J per rad
            tau[j] = -g * m_beyond[j] * gamma[j, 2]
        else:
            tau[j] = g * (a[1] * gamma[j, 0] - a[0] * gamma[j, 1])
    return tau.T


# ------------------------------------------------------------------------ repeatability
@dataclass(frozen=True)
class Repeatability:
    """Random joint error per static stop, standard deviation ``sigma_arcsec`` per joint."""

    sigma_arcsec: tuple[float, ...] = (1.5,) * 6
    enabled: bool = True


# ------------------------------------------------------------------------ the set
@dataclass(frozen=True)
class NonGeometric:
    """All non-geometric effects of a virtual robot (see the module docstring)."""

    servo_lag: ServoLag = field(default_factory=lambda: ServoLag(
        (0.0080, 0.0083, 0.0077, 0.0080, 0.0082, 0.0078)))
    quantisation: EncoderQuantisation = field(default_factory=EncoderQuantisation)
    transmission: TransmissionError = field(default_factory=TransmissionError)
    backlash: Backlash = field(default_factory=Backlash)
    compliance: Compliance = field(default_factory=Compliance)
    repeatability: Repeatability = field(default_factory=Repeatability)

    NAMES = ("servo_lag", "quantisation", "transmission", "backlash", "compliance",
             "repeatability")

    def only(self, *names: str) -> NonGeometric:
        """A copy with only the named effects on."""
        bad = [n for n in names if n not in self.NAMES]
        if bad:
            raise InputError(f"unknown effect(s) {bad}; known: {', '.join(self.NAMES)}.")
        return replace(self, **{n: replace(getattr(self, n), enabled=n in names)
                                for n in self.NAMES})

    def without(self, *names: str) -> NonGeometric:
        """A copy with the named effects off."""
        bad = [n for n in names if n not in self.NAMES]
        if bad:
            raise InputError(f"unknown effect(s) {bad}; known: {', '.join(self.NAMES)}.")
        return replace(self, **{n: replace(getattr(self, n), enabled=False) for n in names})

    def off(self) -> NonGeometric:
        """A copy with every effect off (a purely geometric robot)."""
        return self.only()

    def enabled_names(self) -> list[str]:
        return [n for n in self.NAMES if getattr(self, n).enabled]


def default_effects() -> NonGeometric:
    """The default non-geometric effects (EPSON C4-class arm, strain-wave gears).

    Values and sources (see docs/virtual-cell.md):

    * servo lag: time constants 8 ms with a mismatch of up to +-0.3 ms between joints
      (position loops of about 20 Hz bandwidth);
    * encoder: 17-bit motor encoders, gear ratio 100 (output step 0.48 urad);
    * transmission error: 0.4 / 0.25 arcmin at 1x / 2x per output turn and 0.08 arcmin
      at the wave-generator harmonic (peak-to-peak up to 1.5 arcmin, inside the 1-2
      arcmin public figure for strain-wave gears, docs/paper.md section 5);
    * lost motion 0.75 arcmin on joints 1-3 and 1.0 arcmin on the wrist (the public
      figure, 1-3 arcmin, is the gear's hysteresis at rated torque; under position
      control at the low torques of a DBB test less of it shows);
    * compliance: joint stiffnesses 6e4 / 6e4 / 3e4 / 1.2e4 / 1.2e4 / 6e3 N m/rad
      (torsional stiffness of strain-wave gears of the sizes used in 4-kg arms), link
      masses summing to the 17 kg of moving parts of a 27 kg arm, 1 kg payload (DBB
      tool cup, adaptor and magnetic holder);
    * repeatability: 1.5 arcsec per joint (about +-0.02 mm at the tool as 3 sigma).
    """
    return NonGeometric()
