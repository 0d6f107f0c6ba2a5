"""Which terms of each family a campaign is tried with: :class:`FamilyOptions` and
:func:`choose_families`.

The rules, each stated so that a user can predict the family a campaign gets:

* **compliance**: mass points at the origins of joint frames 2..n and the tool point, a
  point merged with the next one along the chain when they are less than
  :data:`MERGE_MM` apart (a spherical wrist's axes meet in one point; a tool point on the
  last axis's origin replaces it). A pair (joint j, point i) is tried when the point lies
  beyond the joint and its gravity lever about the joint varies over the samples by at
  least :data:`MIN_LEVER_FRACTION` of L_c (standard deviation; a constant lever is a joint
  offset, which the geometry holds). The payload's own compliance term ``c_j`` (physical
  units) is tried on every joint with a tool-point pair when the samples carry at least
  two payloads (``payload_kg`` of the context) that differ by 0.1 kg or more; otherwise
  the payload is part of the tool point's lumped mass and the family stays in
  identifiable units.
* **lost motion**: every joint's flank may follow its motion (the friction's side). Then
  by ``lost_motion_flank``:

  - ``"superposed"`` (the default): a joint is also gravity-loaded when the chain beyond
    it carries a mass point other than the tool point with a pair on the joint (it holds
    links, not only the tool), and then has a second term whose flank follows the sign
    of the gravity torque of its mass points (equal weights, or the compliance family's
    fitted values once it is accepted): which of the two carries the lost motion depends
    on whether the load beats the friction, and the fit splits the width between them.
  - ``"net"``: every joint with a compliance pair (the chain beyond it carries a mass
    point, links or the tool, whose gravity lever about it varies) is gravity-loaded and
    has one term whose flank follows the net torque through the gear
    (:func:`~.bases.net_flank_state`): the gravity torque of its mass points (weighted as
    above; the fitted values only when they are all positive) against a friction level,
    the load's flank where the torque beats the level, the motion's where it does not.
    The level starts at ``inf`` (the motion's flank) and is chosen per joint from a grid
    (:mod:`~dbbcal.identification.families.trial`, step 5).

  A term is tried when its flank state takes both signs on at least
  :data:`MIN_FLANK_SHARE` of the samples each (a net term: at level ``inf`` or 0);
  ``flank`` forces one law on a joint: ``"motion"`` (the motion's flank only),
  ``"torque"`` (the sign of the torque only, no motion term) or ``"net"`` (one net-torque
  term, under either setting; it needs a compliance pair on the joint).
* **transmission**: orders ``orders`` (default 1, 2, 3) and each joint's gear order when
  ``gear_ratio`` is given, on every revolute joint that moves over at least
  :data:`MIN_SPAN_DEG` in the samples, an order h only where the joint's span covers a
  whole period of it (360/h deg): over part of a period the harmonic is fitted to what
  any smooth function of the angle makes, and cross-validation within the span cannot
  see its extrapolation beyond it (``benchmarks/trust.py``, the paper's 30 planes: joint
  spans of 52-117 deg; orders 1-3 accepted there made every class outside the campaign's
  domain worse, random 3-D after a rigid fit 119 -> 350 um).
* **servo**: every joint with a known velocity on the ball-bar samples whose RMS is above
  :data:`MIN_RATE_FRACTION` of the fastest joint's, less the joint with the largest RMS
  velocity (the reference: only lag differences are seen).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbbcal.errors import InputError
from dbbcal.identification.families.bases import TOOL_POINT, flank_state, gravity_levers
from dbbcal.identification.families.spec import (
    FAMILY_NAMES,
    ComplianceFamily,
    LostMotionFamily,
    ServoFamily,
    TransmissionFamily,
)
from dbbcal.kinematics.fk import fk_frames_t
from dbbcal.kinematics.jacobian import joint_jacobian

__all__ = ["FLANK_LAWS", "LOST_MOTION_FLANKS", "MERGE_MM", "MIN_FLANK_SHARE",
           "MIN_LEVER_FRACTION", "MIN_RATE_FRACTION", "MIN_SPAN_DEG", "FamilyOptions",
           "both_flanks", "choose_families", "mass_points"]

MERGE_MM = 1.0
"""Mass points closer than this (mm, constant along the chain) are one point."""
MIN_LEVER_FRACTION = 0.01
"""A compliance pair is tried when its lever's standard deviation over the samples is at
least this fraction of L_c (1 % of the reach: 6-9 mm on a 4-kg arm)."""
MIN_FLANK_SHARE = 0.05
"""A lost-motion term is tried when each flank holds at least this share of the samples."""
MIN_RATE_FRACTION = 0.01
"""A servo term is tried on a joint whose RMS velocity over the ball-bar samples is above
this fraction of the fastest joint's. A lag shows as ``tau qdot``: below 1 % it would need
a lag a hundred times the fastest joint's to be seen, and a joint held still reads a
rounding-level velocity (1e-12 rad/s from joint values logged to a few decimals) whose
column is noise; fitted, its effective lag is a meaningless number of 1e7 ms and more."""
MIN_SPAN_DEG = 10.0
"""A transmission term is tried on a joint that moves at least this far in the samples:
below, a harmonic of the joint angle is a joint offset to within a few per cent."""
DEFAULT_TRANSITION_DEG = 1.0 / 60.0
"""The lost motion's transition: the flank changes linearly over the first arc minute of
travel after a reversal (the play operator of a 1-arcmin lost motion, the middle of the
public figures for strain-wave gears, 1-3 arcmin)."""
LOST_MOTION_FLANKS = ("superposed", "net")
"""The laws of a gravity-loaded joint's lost-motion flank
(:attr:`FamilyOptions.lost_motion_flank`), the default first."""
FLANK_LAWS = ("motion", "torque", "net")
"""The laws :attr:`FamilyOptions.flank` may force on one joint."""


@dataclass(frozen=True)
class FamilyOptions:
    """Which families the default fit tries, and their settings.

    Attributes
    ----------
    families:
        Names from :data:`~dbbcal.identification.families.spec.FAMILY_NAMES`, tried in the
        order of that tuple whatever the order here; () tries none (the geometric model
        only).
    orders:
        Transmission orders per output turn.
    gear_ratio:
        Optional (n,) gear ratios: each joint's gear order is then tried as well.
    transition_deg:
        The lost motion's transition (:data:`DEFAULT_TRANSITION_DEG`).
    lost_motion_flank:
        The law of a gravity-loaded joint's lost-motion flank (module docstring):
        ``"superposed"`` (a motion and a torque-sign term, the fit splits the width) or
        ``"net"`` (one net-torque term with a chosen friction level).
    flank:
        Optional ``{joint: "motion" | "torque" | "net"}`` overriding the gravity-loaded
        rule on those joints.
    thermal:
        Remove the thermal growth the repeated circles show (fitted linearly in time,
        :mod:`dbbcal.identification.thermal`) from the readings before the fit; it is
        detected and reported either way.
    """

    families: tuple[str, ...] = FAMILY_NAMES
    orders: tuple[float, ...] = (1.0, 2.0, 3.0)
    gear_ratio: tuple[float, ...] | None = None
    transition_deg: float = DEFAULT_TRANSITION_DEG
    flank: dict | None = None
    thermal: bool = False
    lost_motion_flank: str = "superposed"

    def __post_init__(self) -> None:
        bad = [f for f in self.families if f not in FAMILY_NAMES]
        if bad:
            raise InputError(f"unknown parameter family {bad[0]!r}; families: "
                             f"{', '.join(FAMILY_NAMES)}.")
        object.__setattr__(self, "families",
                           tuple(f for f in FAMILY_NAMES if f in self.families))
        if not (np.isfinite(self.transition_deg) and self.transition_deg >= 0):
            raise InputError("the lost motion's transition_deg must be a non-negative number.")
        if any(not (np.isfinite(h) and h > 0) for h in self.orders):
            raise InputError("transmission orders must be positive numbers.")
        if self.lost_motion_flank not in LOST_MOTION_FLANKS:
            raise InputError(f"lost_motion_flank {self.lost_motion_flank!r}: give one of "
                             f"{', '.join(repr(f) for f in LOST_MOTION_FLANKS)}.")
        for j, f in (self.flank or {}).items():
            if f not in FLANK_LAWS:
                raise InputError(f"flank of joint {j}: {f!r} must be 'motion', 'torque' or "
                                 "'net'.")


def mass_points(robot) -> list[int]:
    """The lumped mass points of ``robot`` (frame indices, :data:`~.bases.TOOL_POINT`),
    coincident ones merged (module docstring)."""
    n = robot.n_joints
    frames, tool = fk_frames_t(robot, np.zeros((1, n)))
    pos = {k: frames[k, :, 3, 0] for k in range(2, n + 1)}
    pos[TOOL_POINT] = tool[:, 3, 0]
    order = [*list(range(2, n + 1)), TOOL_POINT]
    keep = []
    for a, b in zip(order, [*order[1:], None], strict=True):
        if b is not None and np.linalg.norm(pos[a] - pos[b]) < MERGE_MM:
            continue                       # the next point stands for this one
        keep.append(a)
    return keep


def moving_joints(robot, q, lc) -> set[int]:
    """The joints (1-based) whose motion moves the tool point: RMS joint-Jacobian column
    over the samples at least :data:`MIN_LEVER_FRACTION` of L_c (mm per rad; a joint about
    an axis through the tool point, such as the last axis of a ball on it, moves nothing)."""
    jq = joint_jacobian(robot, q)[:, :3]                     # (N, 3, n) mm/rad
    lever = np.sqrt(np.mean(np.sum(jq * jq, axis=1), axis=0))
    return {j + 1 for j in range(robot.n_joints)
            if robot.prismatic[j] or lever[j] >= MIN_LEVER_FRACTION * lc}


def _compliance(robot, q, lc, context) -> ComplianceFamily | None:
    pts = mass_points(robot)
    lev = gravity_levers(robot, q, pts)                   # (N, n, P) N m / kg
    spread = lev.std(axis=0) / 9.80665 * 1e3              # mm
    live = moving_joints(robot, q, lc)
    pairs = [(j + 1, p) for j in range(robot.n_joints) for i, p in enumerate(pts)
             if spread[j, i] >= MIN_LEVER_FRACTION * lc and j + 1 in live]
    if not pairs:
        return None
    pay = None if context is None else context.payload_kg
    payload_joints = ()
    if pay is not None and np.ptp(pay) >= 0.1:
        payload_joints = tuple(j for j, p in pairs if p == TOOL_POINT)
    return ComplianceFamily(pairs=tuple(pairs), payload_joints=payload_joints)


def loaded_points(compliance: ComplianceFamily | None) -> dict[int, tuple[int, ...]]:
    """``{joint: mass points}`` of every joint with a pair of a compliance family."""
    if compliance is None:
        return {}
    out: dict[int, list[int]] = {}
    for j, p in compliance.pairs:
        out.setdefault(int(j), []).append(int(p))
    return {j: tuple(ps) for j, ps in out.items()}


def both_flanks(s) -> bool:
    """Whether a flank state ``s`` (N,) in [-1, 1] is on each flank (beyond half way) on
    at least :data:`MIN_FLANK_SHARE` of the samples: a state that is not is a joint
    offset on them, not lost motion."""
    s = np.asarray(s, float)
    n = max(s.size, 1)
    return (np.sum(s > 0.5) / n >= MIN_FLANK_SHARE
            and np.sum(s < -0.5) / n >= MIN_FLANK_SHARE)


def _flank_laws(options: FamilyOptions, paired: dict) -> dict[int, str]:
    """``{joint: "superposed" | "torque" | "net"}`` of the gravity-loaded joints (module
    docstring); a joint not in it has the motion's flank only. ``paired`` is
    :func:`loaded_points`'s."""
    net_law = options.lost_motion_flank == "net"
    links = {j for j, ps in paired.items() if any(p != TOOL_POINT for p in ps)}
    laws = dict.fromkeys(paired, "net") if net_law else dict.fromkeys(sorted(links),
                                                                        "superposed")
    for j, f in {int(j): f for j, f in (options.flank or {}).items()}.items():
        if f == "motion":
            laws.pop(j, None)
            continue
        if f == "torque" and not net_law and j not in links:
            raise InputError(f"flank of joint {j}: 'torque' needs gravity on that joint "
                             "(a compliance pair of a link's mass point); none was found.")
        if j not in paired:
            raise InputError(f"flank of joint {j}: {f!r} needs gravity on that joint "
                             "(a compliance pair); none was found.")
        laws[j] = f
    return laws


def _lost_motion(robot, q, context, options, compliance, live) -> LostMotionFamily | None:
    if context is None:
        return None
    paired = loaded_points(compliance)
    laws = _flank_laws(options, paired)
    tp = {j: tuple((p, 1.0) for p in paired[j]) for j in laws}
    transition = float(np.radians(options.transition_deg))
    probe = LostMotionFamily(joints=(), transition_rad=transition,
                             torque_joints=tuple(sorted(tp)), torque_points=tp)
    torques = probe.torques(robot, q) if tp else {}
    motion, torque, net = [], [], []
    for j in range(1, robot.n_joints + 1):
        if robot.prismatic[j - 1] or j not in live:
            continue
        moves = both_flanks(flank_state(context, j, transition))
        law = laws.get(j)
        if law in (None, "superposed") and moves:
            motion.append(j)
        if law in ("superposed", "torque") and both_flanks(
                flank_state(context, j, transition, torques[j])):
            torque.append(j)
        if law == "net" and (moves or both_flanks(np.sign(torques[j]))):
            net.append(j)              # both flanks at level inf (motion) or 0 (load)
    if not (motion or torque or net):
        return None
    return LostMotionFamily(joints=tuple(motion), transition_rad=transition,
                            torque_joints=tuple(torque),
                            torque_points={j: tp[j] for j in (*torque, *net)},
                            net_joints=tuple(net), friction=dict.fromkeys(net, np.inf))


def _transmission(robot, q, options, live) -> TransmissionFamily | None:
    terms = []
    for j in range(robot.n_joints):
        span = float(np.degrees(np.ptp(q[:, j])))
        if robot.prismatic[j] or j + 1 not in live or span < MIN_SPAN_DEG:
            continue
        orders = list(options.orders)
        if options.gear_ratio is not None:
            orders.append(float(options.gear_ratio[j]))
        terms += [(j + 1, float(h)) for h in orders if span >= 360.0 / h]
    return TransmissionFamily(terms=tuple(terms)) if terms else None


def _servo(robot, q, context, dynamic_rows, live) -> ServoFamily | None:
    if context is None or context.qdot is None or not np.any(dynamic_rows):
        return None
    v = context.qdot[dynamic_rows]
    rms = np.sqrt(np.mean(v * v, axis=0))
    moving = [j for j in range(robot.n_joints)
              if rms[j] > MIN_RATE_FRACTION * rms.max() and j + 1 in live]
    if len(moving) < 2:
        return None
    ref = int(np.argmax(rms))
    return ServoFamily(joints=tuple(j + 1 for j in moving if j != ref), reference=ref + 1)


def choose_families(robot, q, context, length_scale_mm: float,
                    options: FamilyOptions = FamilyOptions(),
                    dynamic_rows=None) -> list:
    """The family specifications a campaign is tried with, in trial order (module
    docstring): ``q`` (N, n) rad the stacked samples, ``context`` their stacked
    :class:`~dbbcal.identification.context.SampleContext` (or None: static, nothing
    known), ``dynamic_rows`` (N,) bool the ball-bar samples taken in motion (the servo's)."""
    q = np.asarray(q, float)
    out = []
    comp = _compliance(robot, q, length_scale_mm, context)
    live = moving_joints(robot, q, length_scale_mm)
    for name in options.families:
        if name == "compliance":
            spec = comp
        elif name == "lost_motion":
            spec = _lost_motion(robot, q, context, options, comp, live)
        elif name == "transmission":
            spec = _transmission(robot, q, options, live)
        else:
            rows = np.zeros(q.shape[0], bool) if dynamic_rows is None else dynamic_rows
            spec = _servo(robot, q, context, rows, live)
        if spec is not None:
            out.append(spec)
    return out
