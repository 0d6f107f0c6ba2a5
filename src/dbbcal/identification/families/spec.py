"""The parameter families as data: which terms a family has, their names and units, their
basis at any joints, and their ``[families.<name>]`` table in a model file.

A family specification is campaign-independent once chosen: it names joints, mass points,
harmonic orders, the lost motion's transition, so that a calibrated model evaluates the
same joint offsets at the joints of any program
(:class:`~dbbcal.compensation.calibrated_robot.CalibratedRobot`).
:mod:`dbbcal.identification.families.choose` picks the terms a campaign can determine.

The four joint-offset families (:mod:`.bases` for the formulas) and how they are used:

=================  ============================================  =======================
family             parameters (unit)                             in the model file
=================  ============================================  =======================
``compliance``     ``c_j m_i`` per joint and mass point           yes: static and moving
                   (urad/(N m) x kg), ``c_j`` per joint under a
                   known payload (urad/(N m))
``lost_motion``    width b per joint (urad); flank by the         yes
                   motion, or by the sign of the gravity torque
                   on a gravity-loaded joint
``transmission``   cos/sin amplitude per joint and order (urad)   yes
``servo``          lag per joint less a reference joint's (ms)    no: a per-campaign
                                                                   nuisance
=================  ============================================  =======================
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from dbbcal.errors import InputError
from dbbcal.identification.families.bases import (
    TOOL_POINT,
    compliance_basis,
    gravity_levers,
    lost_motion_basis,
    servo_basis,
    transmission_basis,
)

__all__ = ["FAMILY_NAMES", "ComplianceFamily", "FittedFamily", "LostMotionFamily",
           "ServoFamily", "TransmissionFamily", "family_from_toml", "point_label",
           "point_of_label"]

FAMILY_NAMES = ("servo", "compliance", "lost_motion", "transmission")
"""The joint-offset families, in the order the selection tries them: the servo's following
error first (dynamic ball-bar data only, a nuisance of the campaign, whose misfit would
otherwise count against every static family), then compliance (the largest
non-geometric effect of a loaded arm, and the torque the lost motion's loaded flanks
follow), lost motion and transmission error."""


def point_label(point: int) -> str:
    """``"o3"`` for the origin of joint 3's frame, ``"tool"`` for the tool point."""
    return "tool" if point == TOOL_POINT else f"o{int(point)}"


def point_of_label(label: str, n_joints: int, where: str) -> int:
    """The mass point of a label (inverse of :func:`point_label`)."""
    if label == "tool":
        return TOOL_POINT
    if isinstance(label, str) and label.startswith("o") and label[1:].isdigit():
        k = int(label[1:])
        if 2 <= k <= n_joints:
            return k
    raise InputError(f"{where}: mass point {label!r}: write \"o2\" .. \"o{n_joints}\" (the "
                     "origin of that joint's frame, on its axis) or \"tool\".")


@dataclass(frozen=True)
class ComplianceFamily:
    """Gravity compliance: ``c_j m_i`` per ``(joint, point)`` of ``pairs`` and ``c_j`` per
    joint of ``payload_joints`` (see :func:`~.bases.compliance_basis`)."""

    pairs: tuple[tuple[int, int], ...]
    payload_joints: tuple[int, ...] = ()
    name = "compliance"
    in_model = True

    @property
    def names(self) -> tuple[str, ...]:
        return tuple([f"compliance:j{j}:m_{point_label(p)}" for j, p in self.pairs]
                     + [f"compliance:j{j}:payload" for j in self.payload_joints])

    @property
    def units(self) -> tuple[str, ...]:
        return ("urad/(N m) x kg",) * len(self.pairs) + ("urad/(N m)",) * len(
            self.payload_joints)

    def basis(self, robot, q, context=None) -> np.ndarray:
        return compliance_basis(q, context, robot=robot, pairs=self.pairs,
                                payload_joints=self.payload_joints)

    def terms_toml(self, values, std) -> dict:
        n = len(self.pairs)
        terms = [{"joint": int(j), "point": point_label(p), "value": float(values[i]),
                  "std": float(std[i]), "unit": "urad/(N m) x kg"}
                 for i, (j, p) in enumerate(self.pairs)]
        terms += [{"joint": int(j), "point": "payload", "value": float(values[n + i]),
                   "std": float(std[n + i]), "unit": "urad/(N m)"}
                  for i, j in enumerate(self.payload_joints)]
        return {"gravity": "-z of the robot's base frame, 9.80665 m/s^2",
                "model": "dq_j = c_j tau_j; tau_j the gravity torque about joint j (N m) of "
                         "a point mass m_i at each point (o<k>: origin of joint k's frame; "
                         "tool: the tool point); value c_j m_i (identifiable units), or "
                         "c_j under the program's payload (point = \"payload\")",
                "terms": terms}


@dataclass(frozen=True)
class TransmissionFamily:
    """Transmission error: cos/sin amplitudes per ``(joint, order)`` of ``terms``."""

    terms: tuple[tuple[int, float], ...]
    name = "transmission"
    in_model = True

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f"transmission:j{j}:h{h:g}:{cs}" for j, h in self.terms
                     for cs in ("cos", "sin"))

    @property
    def units(self) -> tuple[str, ...]:
        return ("urad",) * (2 * len(self.terms))

    def basis(self, robot, q, context=None) -> np.ndarray:
        return transmission_basis(q, context, terms=self.terms)

    def terms_toml(self, values, std) -> dict:
        return {"model": "dq_j = cos * cos(order q_j) + sin * sin(order q_j), urad",
                "terms": [{"joint": int(j), "order": float(h),
                           "cos": float(values[2 * i]), "sin": float(values[2 * i + 1]),
                           "cos_std": float(std[2 * i]), "sin_std": float(std[2 * i + 1]),
                           "unit": "urad"} for i, (j, h) in enumerate(self.terms)]}


@dataclass(frozen=True)
class LostMotionFamily:
    """Lost motion: a width b per joint of ``joints`` whose flank follows the motion (with
    a linear transition over ``transition_rad`` of travel after a reversal), per joint of
    ``torque_joints`` one whose flank follows the sign of the gravity torque of its
    weighted mass points ``torque_points[j] = ((point, weight), ...)``, and per joint of
    ``net_joints`` one whose flank follows the net torque through the gear
    (:func:`~.bases.net_flank_state`): the load's flank where the torque of its weighted
    mass points beats the friction level ``friction[j]`` (in the torque estimate's units),
    the motion's elsewhere.

    The net-torque term is the physical law of a gravity-loaded joint (backlash with
    Coulomb friction); ``torque_joints`` (the superposed pair of a motion and a torque
    term the fit splits the width between) is what model files written before it carry,
    and still evaluate as written."""

    joints: tuple[int, ...]
    transition_rad: float
    torque_joints: tuple[int, ...] = ()
    torque_points: dict = field(default_factory=dict)
    net_joints: tuple[int, ...] = ()
    friction: dict = field(default_factory=dict)
    name = "lost_motion"
    in_model = True

    def __hash__(self) -> int:
        return hash((self.joints, self.transition_rad, self.torque_joints, self.net_joints))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple([f"lost_motion:j{j}" for j in self.joints]
                     + [f"lost_motion:j{j}:torque" for j in self.torque_joints]
                     + [f"lost_motion:j{j}:net" for j in self.net_joints])

    @property
    def units(self) -> tuple[str, ...]:
        return ("urad",) * len(self.names)

    def torques(self, robot, q) -> dict[int, np.ndarray]:
        """``{joint: (N,) torque estimate}`` of the gravity-loaded joints (torque and net
        terms), N m per unit weight (up to the unknown scale of the weights: only its sign
        is used, and, on a net term, its size against the friction level)."""
        out = {}
        for j in (*self.torque_joints, *self.net_joints):
            pw = self.torque_points[int(j)]
            lev = gravity_levers(robot, q, [p for p, _ in pw])[:, int(j) - 1]
            out[int(j)] = lev @ np.array([w for _, w in pw], float)
        return out

    def with_friction(self, friction: dict) -> LostMotionFamily:
        """The same terms with the net terms' friction levels ``{joint: level}``."""
        return replace(self, friction={int(j): float(friction[j]) for j in self.net_joints})

    def basis(self, robot, q, context=None) -> np.ndarray:
        loaded = self.torque_joints or self.net_joints
        return lost_motion_basis(q, context, joints=self.joints,
                                 transition_rad=self.transition_rad,
                                 torque_joints=self.torque_joints,
                                 torques=self.torques(robot, q) if loaded else None,
                                 net_joints=self.net_joints, friction=self.friction)

    def terms_toml(self, values, std) -> dict:
        terms = [{"joint": int(j), "width": float(values[i]), "std": float(std[i]),
                  "unit": "urad", "flank": "motion"} for i, j in enumerate(self.joints)]
        for i, j in enumerate(self.torque_joints, start=len(self.joints)):
            terms.append(self._loaded_term(j, values[i], std[i], "torque"))
        for i, j in enumerate(self.net_joints,
                              start=len(self.joints) + len(self.torque_joints)):
            level = float(self.friction[int(j)])
            if np.isinf(level):       # the motion's flank everywhere: the motion term
                terms.append({"joint": int(j), "width": float(values[i]),
                              "std": float(std[i]), "unit": "urad", "flank": "motion"})
                continue
            terms.append(dict(self._loaded_term(j, values[i], std[i], "net"),
                              friction=level))
        return {"model": "dq_j = -(width / 2) s_j: s_j the flank, +1 after a positive "
                         "motion (reached linearly over transition_deg of travel after a "
                         "reversal); where flank = \"torque\", the sign of the gravity "
                         "torque T of the weighted torque_points; where flank = \"net\", "
                         "the sign of the net torque through the gear, friction * "
                         "(motion's flank) - T: the motion's flank where |T| < friction, "
                         "-sign(T) elsewhere (friction in the units of T: N m per unit of "
                         "the weights)",
                "transition_deg": float(np.degrees(self.transition_rad)), "terms": terms}

    def _loaded_term(self, j, value, std, flank: str) -> dict:
        pw = self.torque_points[int(j)]
        return {"joint": int(j), "width": float(value), "std": float(std), "unit": "urad",
                "flank": flank, "torque_points": [point_label(p) for p, _ in pw],
                "torque_weights": [float(w) for _, w in pw]}


@dataclass(frozen=True)
class ServoFamily:
    """Servo following error: lag per joint of ``joints`` less joint ``reference``'s."""

    joints: tuple[int, ...]
    reference: int
    name = "servo"
    in_model = False

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(f"servo:j{j}-j{self.reference}" for j in self.joints)

    @property
    def units(self) -> tuple[str, ...]:
        return ("ms",) * len(self.joints)

    def basis(self, robot, q, context=None) -> np.ndarray:
        return servo_basis(q, context, joints=self.joints)

    def terms_toml(self, values, std) -> dict:
        return {"terms": [{"joint": int(j), "lag_minus_reference": float(values[i]),
                           "std": float(std[i]), "unit": "ms"}
                          for i, j in enumerate(self.joints)], "reference": self.reference}


@dataclass(frozen=True)
class FittedFamily:
    """A family with its fitted ``values`` (p,) and standard errors ``std`` (p,) in the
    family's units, one per term.

    ``combinations_fitted``: how many combinations of its p terms the selection fitted
    (None: not known, e.g. a model file written before it was recorded). With fewer than
    p the values are **effective**: the minimum-norm split of the fitted combinations
    over the terms (another split fits the data as well, like the geometry's parameter
    changes); the family's joint offsets as a whole are what the data determine. A term
    whose unit moves the joints little (a servo lag of a joint that hardly turns) can
    then take a large value that means nothing on its own.
    """

    spec: ComplianceFamily | TransmissionFamily | LostMotionFamily | ServoFamily
    values: np.ndarray
    std: np.ndarray
    combinations_fitted: int | None = None

    @property
    def values_are(self) -> str:
        """``"determined"`` (every term fitted on its own), ``"effective"`` (fewer
        combinations than terms) or ``"unknown"``."""
        if self.combinations_fitted is None:
            return "unknown"
        return "determined" if self.combinations_fitted >= len(self.values) else "effective"

    @property
    def name(self) -> str:
        return self.spec.name

    def joint_offsets(self, robot, q, context=None) -> np.ndarray:
        """(N, n) joint offsets, rad, at joints ``q`` (N, n) rad."""
        return self.spec.basis(robot, q, context) @ np.asarray(self.values, float)

    def to_toml(self) -> dict:
        std = np.where(np.isfinite(self.std), self.std, -1.0)
        doc = self.spec.terms_toml(np.asarray(self.values, float), std)
        if self.combinations_fitted is not None:
            doc["combinations_fitted"] = int(self.combinations_fitted)
            doc["values_are"] = self.values_are
        for t in doc["terms"]:                    # TOML has no NaN: a missing std is left out
            for k in [k for k in t if k.endswith("std") and t[k] < 0]:
                del t[k]
        return doc


def _int(v, where: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise InputError(f"{where} must be an integer; got {v!r}.")
    return int(v)


def _num(v, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
        raise InputError(f"{where} must be a finite number; got {v!r}.")
    return float(v)


def _terms(doc, where: str) -> list[dict]:
    terms = doc.get("terms")
    if not isinstance(terms, list) or not terms or not all(isinstance(t, dict) for t in terms):
        raise InputError(f"{where}: terms must be a non-empty array of tables.")
    return terms


def _joint(t, n_joints: int, where: str) -> int:
    j = _int(t.get("joint"), f"{where}: joint")
    if not 1 <= j <= n_joints:
        raise InputError(f"{where}: joint {j} is not one of 1..{n_joints}.")
    return j


def _lost_motion_from_toml(doc, terms, n_joints: int, where: str, sd):
    """``(LostMotionFamily, widths, std)`` of a ``[families.lost_motion]`` table."""
    tr = _num(doc.get("transition_deg"), f"{where}: transition_deg")
    if tr < 0:
        raise InputError(f"{where}: transition_deg must not be negative.")
    kinds: dict[str, list] = {"motion": [], "torque": [], "net": []}
    tp, friction = {}, {}
    for i, t in enumerate(terms, start=1):
        w = f"{where} term {i}"
        j = _joint(t, n_joints, w)
        entry = (j, _num(t.get("width"), f"{w}: width"), sd(t, "std", w))
        flank = t.get("flank", "motion")
        if flank not in kinds:
            raise InputError(f"{w}: flank {flank!r} must be \"motion\", \"torque\" or "
                             "\"net\".")
        kinds[flank].append(entry)
        if flank == "motion":
            continue
        pts, wts = t.get("torque_points"), t.get("torque_weights")
        if (not isinstance(pts, list) or not isinstance(wts, list) or not pts
                or len(pts) != len(wts)):
            raise InputError(f"{w}: a {flank} flank needs torque_points and "
                             "torque_weights of one length.")
        tp[j] = tuple((point_of_label(p, n_joints, w), _num(x, f"{w}: weight"))
                      for p, x in zip(pts, wts, strict=True))
        if flank == "net":
            level = _num(t.get("friction"), f"{w}: friction")
            if level < 0:
                raise InputError(f"{w}: friction must not be negative; got {level!r}.")
            friction[j] = level
    spec = LostMotionFamily(joints=tuple(j for j, _, _ in kinds["motion"]),
                            transition_rad=float(np.radians(tr)),
                            torque_joints=tuple(j for j, _, _ in kinds["torque"]),
                            torque_points=tp,
                            net_joints=tuple(j for j, _, _ in kinds["net"]),
                            friction=friction)
    every = kinds["motion"] + kinds["torque"] + kinds["net"]
    return spec, [v for _, v, _ in every], [x for _, _, x in every]


def family_from_toml(name: str, doc, n_joints: int, src: str) -> FittedFamily:
    """The fitted family of a model file's ``[families.<name>]`` table (InputError naming
    the file, the table and the term on fault)."""
    where = f"{src}: [families.{name}]"
    if not isinstance(doc, dict):
        raise InputError(f"{where} must be a table.")
    terms = _terms(doc, where)
    vals, std = [], []

    def sd(t, key, w):
        return _num(t[key], f"{w}: {key}") if key in t else float("nan")

    if name == "compliance":
        pairs, pay = [], []
        for i, t in enumerate(terms, start=1):
            w = f"{where} term {i}"
            j = _joint(t, n_joints, w)
            if t.get("point") == "payload":
                pay.append((j, _num(t.get("value"), f"{w}: value"), sd(t, "std", w)))
            else:
                pairs.append(((j, point_of_label(t.get("point"), n_joints, w)),
                              _num(t.get("value"), f"{w}: value"), sd(t, "std", w)))
        spec = ComplianceFamily(pairs=tuple(p for p, _, _ in pairs),
                                payload_joints=tuple(j for j, _, _ in pay))
        vals = [v for _, v, _ in pairs] + [v for _, v, _ in pay]
        std = [s for _, _, s in pairs] + [s for _, _, s in pay]
    elif name == "transmission":
        tt = []
        for i, t in enumerate(terms, start=1):
            w = f"{where} term {i}"
            h = _num(t.get("order"), f"{w}: order")
            if h <= 0:
                raise InputError(f"{w}: order must be positive; got {h!r}.")
            tt.append((_joint(t, n_joints, w), h))
            vals += [_num(t.get("cos"), f"{w}: cos"), _num(t.get("sin"), f"{w}: sin")]
            std += [sd(t, "cos_std", w), sd(t, "sin_std", w)]
        spec = TransmissionFamily(terms=tuple(tt))
    elif name == "lost_motion":
        spec, vals, std = _lost_motion_from_toml(doc, terms, n_joints, where, sd)
    else:
        raise InputError(f"{where}: unknown family {name!r}; a model file carries "
                         f"{', '.join(n for n in FAMILY_NAMES if n != 'servo')}.")
    k = doc.get("combinations_fitted")
    if k is not None:
        k = _int(k, f"{where}: combinations_fitted")
        if not 0 < k <= len(vals):
            raise InputError(f"{where}: combinations_fitted must be 1..{len(vals)} (the "
                             f"number of its terms); got {k}.")
    return FittedFamily(spec=spec, values=np.array(vals, float), std=np.array(std, float),
                        combinations_fitted=k)
