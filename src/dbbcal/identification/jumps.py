"""Jumps in a circle's readings (a ball slipping in its cup): found and reported, not fitted.

A ball that slips in its magnetic cup during a circle moves the centre (or the tool ball)
by a few to tens of um at one instant: the bar reading steps, and everything after the
step belongs to another centre. A least-squares fit spreads such a step over the
kinematic combinations and the centre; it must not be fitted. :func:`find_jumps` looks
for steps in every circle:

1. the reading is detrended by a least-squares Fourier series in the bar angle up to
   harmonic :data:`DETREND_HARMONICS` (a centre offset is harmonic 1, an ellipse from
   servo mismatch or a scale error harmonic 2; the geometric errors of an arm act at low
   harmonics too);
2. the step statistic is the first difference against its neighbours',
   ``T_j = d_j - (d_(j-1) + d_(j+1)) / 2`` (:func:`step_statistic`): a step of height h
   between readings j and j + 1 gives ``T_j = h``, while a remainder that is smooth from
   one reading to the next (gear ripple sampled at one reading per degree) cancels;
3. robust scale ``s = 1.4826 MAD(T)`` (the median absolute deviation, which a few steps
   do not move); a jump is ``|T_j - median| > JUMP_THRESHOLD * s`` (6) and
   ``|T_j| > JUMP_MIN_MM`` (5 um, seven times the bar's 0.7 um constant accuracy, so that
   noise-free or very smooth data, where s is at the rounding level, report nothing).
   Measured on the virtual cell (every effect on): the largest ratio outside joint
   reversals is 3.7 s (the example campaign, 60 circles x 360 readings) and 3.1 s (36
   readings per circle); 6 s leaves a margin of 1.6;
4. lost motion steps the reading too, where a joint reverses (measured on the example:
   40-90 um within 3 readings of a reversal of joint 1, 2 or 3): that is the robot's
   behaviour, not a jump, so a candidate within :func:`reversal_zone` readings (5 deg of
   the circle, at least 2 readings) of a reversal of a logged joint
   (:func:`joint_reversals`, dead band :data:`REVERSAL_DEADBAND_RAD`) is not reported.
   Without joints (``--joints ik``) the joints of the nominal inverse kinematics are used;
5. one wild reading (a spike: two neighbouring statistics of opposite sign, one
   cancelling the other) is not a step and is left to the fit (a robust ``loss``).

:func:`screen_jumps` removes every circle with a jump or spike from the campaign before the
fit, warns naming the circle, sample and bar angle, and returns the findings for
``results.json`` (``jumps``). A set-up whose circles are all removed is gone from the fit.
The detector needs the step to stand out of the reading-to-reading scatter: at 360
readings per circle the robust scale on the virtual cell is 3.5 um (median; the largest
6.3 um), so a 20 um step is found where s < 3.3 um; at 36 readings per circle gear ripple
alone moves neighbouring readings by tens of um (s = 28 um) and a step of that size is
not detectable (it is then fitted like any other misfit).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np

from dbbcal.campaign.campaign import Campaign
from dbbcal.errors import InputError

__all__ = ["DETREND_HARMONICS", "JUMP_MIN_MM", "JUMP_THRESHOLD", "Jump", "find_jumps",
           "screen_jumps"]

DETREND_HARMONICS = 4
"""Highest harmonic of the bar angle removed before differencing."""
JUMP_THRESHOLD = 6.0
"""A first difference beyond this many robust standard deviations is a jump."""
JUMP_MIN_MM = 5e-3
"""Smallest step reported, mm (seven times the bar's constant accuracy of 0.7 um)."""
REVERSAL_DEADBAND_RAD = 1e-5
"""A joint turning back by more than this (2 arcsec: 5 um at a 500 mm lever, the smallest
step reported) is a reversal: lost motion steps the reading there, which is the robot's
behaviour, not a jump."""
MIN_SAMPLES = 2 * DETREND_HARMONICS + 4
"""Circles with fewer readings are not screened (the detrend would fit the step)."""


@dataclass
class Jump:
    """One step (or spike) in a circle: between ``sample`` and ``sample + 1`` (0-based
    reading indices), at bar angle ``angle_deg`` (of ``sample + 1``), of ``height_mm``
    (the reading after minus before, detrended), ``ratio`` robust standard deviations."""

    circle: str
    sample: int
    angle_deg: float
    height_mm: float
    ratio: float

    def to_json_dict(self) -> dict:
        return {"circle": self.circle, "after_sample": self.sample,
                "angle_deg": self.angle_deg, "height_mm": self.height_mm,
                "robust_sigmas": self.ratio, "action": "circle excluded from the fit"}

    def message(self) -> str:
        return (f"circle {self.circle!r}: a step of {1e3 * self.height_mm:+.3g} um after "
                f"sample {self.sample} (bar angle {self.angle_deg:.4g} deg, "
                f"{self.ratio:.3g} robust sigmas): a ball slipping in its cup? The circle is "
                "excluded from the fit; re-seat the balls and measure it again.")


def _remainder(angle_deg: np.ndarray, reading: np.ndarray) -> np.ndarray:
    a = np.radians(angle_deg)
    cols = [np.ones_like(a)]
    for h in range(1, DETREND_HARMONICS + 1):
        cols += [np.cos(h * a), np.sin(h * a)]
    basis = np.column_stack(cols)
    coef = np.linalg.lstsq(basis, reading, rcond=None)[0]
    return reading - basis @ coef


def reversal_zone(n: int) -> int:
    """Readings on each side of a joint reversal where a step is lost motion: 5 deg of
    the circle at n readings per turn (n / 72), at least 2."""
    return max(2, round(n / 72))


def step_statistic(remainder: np.ndarray) -> np.ndarray:
    """(n - 1,) ``T_j = d_j - (d_(j-1) + d_(j+1)) / 2`` with ``d`` the first differences
    of ``remainder`` (one-sided at the ends), mm: a step between readings j and j + 1 is
    ``T_j = h``; a smooth remainder (the local slope, gear ripple sampled finely) cancels
    to third order in its frequency per reading."""
    d = np.diff(np.asarray(remainder, float))
    t = d.copy()
    t[1:-1] -= 0.5 * (d[:-2] + d[2:])
    t[0] -= d[1]
    t[-1] -= d[-2]
    return t


def _spike(t: np.ndarray, j: int) -> bool:
    """One wild reading k gives ``T_(k-1) = 1.5 a`` and ``T_k = -1.5 a`` (a neighbour
    cancels the candidate); a step gives neighbours of ``-h / 2`` each."""
    nb = [t[i] for i in (j - 1, j + 1) if 0 <= i < t.size]
    return any(abs(x + t[j]) < 0.25 * abs(t[j]) for x in nb)   # 0 for a spike, h / 2 a step


def joint_reversals(q: np.ndarray, deadband_rad: float = REVERSAL_DEADBAND_RAD) -> np.ndarray:
    """Sample indices where some joint reverses, (k,) sorted: the extremes of each joint's
    path that it leaves by more than ``deadband_rad`` on both sides (a zig-zag filter; a
    wiggle smaller than the dead band is ignored)."""
    out: set[int] = set()
    q = np.asarray(q, float)
    for col in q.T:
        x = col.tolist()    # Python floats: a scalar loop indexes them cheaper than numpy's
        d = 0                                # direction: +1 up, -1 down, 0 not yet
        lo_i = hi_i = 0
        for i in range(1, len(x)):
            if x[i] > x[hi_i]:
                hi_i = i
            if x[i] < x[lo_i]:
                lo_i = i
            if d >= 0 and x[hi_i] - x[i] > deadband_rad:
                if d > 0:
                    out.add(hi_i)
                d, lo_i = -1, i
            elif d <= 0 and x[i] - x[lo_i] > deadband_rad:
                if d < 0:
                    out.add(lo_i)
                d, hi_i = 1, i
    return np.array(sorted(out), dtype=int)


def find_jumps(name: str, angle_deg: np.ndarray, reading_mm: np.ndarray,
               joints_rad: np.ndarray | None = None) -> list[Jump]:
    """The jumps of one circle's readings (module docstring); [] for a short circle.
    ``joints_rad`` (n, N), when given, lets steps at a joint reversal (lost motion) be
    told from jumps."""
    r = np.asarray(reading_mm, float)
    n = r.size
    if n < MIN_SAMPLES:
        return []
    ang = np.asarray(angle_deg, float)
    st = step_statistic(_remainder(ang, r))
    med = float(np.median(st))
    dev = np.abs(st - med)
    s = 1.4826 * float(np.median(dev))
    cand = np.flatnonzero((dev > JUMP_THRESHOLD * s) & (np.abs(st) > JUMP_MIN_MM))
    rev = None                  # the joint reversals: found when a candidate needs them
    z = reversal_zone(n)
    out: list[Jump] = []
    taken = np.zeros(n - 1, bool)
    for j in cand[np.argsort(-dev[cand])]:          # strongest first, one per neighbourhood
        if taken[j]:
            continue
        if _spike(st, j):                            # one wild reading, not a step: its
            taken[max(0, j - 2):j + 3] = True        # side lobes (a / 2) are no step either
            continue
        taken[max(0, j - 1):j + 2] = True
        if rev is None:
            rev = joint_reversals(joints_rad) if joints_rad is not None else np.zeros(0, int)
        if rev.size and np.min(np.abs(rev - j)) <= z:
            continue                                 # lost motion at a joint reversal
        out.append(Jump(circle=name, sample=int(j), angle_deg=float(ang[j + 1]),
                        height_mm=float(st[j]),
                        ratio=float(dev[j] / s) if s > 0 else float("inf")))
    return sorted(out, key=lambda x: x.sample)


def screen_jumps(campaign: Campaign) -> tuple[Campaign, list[Jump]]:
    """Find the jumps of every DBB circle of ``campaign``; return the campaign (resolved:
    joints from the nominal inverse kinematics where it has none) without the circles that
    have one (a warning for each), and the jumps."""
    if any(c.joints_rad is None for c in campaign.circles):
        campaign = campaign.resolved()      # the joints tell lost motion from a jump
    jumps: list[Jump] = []
    for c in campaign.circles:
        dev = c.data.deviation_mm
        if dev is None:                     # position data: no bar reading to step
            continue
        jumps += find_jumps(c.name, c.data.angle_deg, dev, c.joints_rad)
    if not jumps:
        return campaign, []
    for j in jumps:
        warnings.warn(j.message(), stacklevel=2)
    bad = {j.circle for j in jumps}
    kept = [c for c in campaign.circles if c.name not in bad]
    if not kept and not campaign.lines:
        raise InputError(f"{campaign.source}: every circle has a jump in its readings ("
                         + "; ".join(j.message() for j in jumps[:3])
                         + (" ..." if len(jumps) > 3 else "") + "): nothing is left to fit.")
    return replace(campaign, circles=kept), jumps
