"""The kinematic model of a serial arm: joints, conventions, parameters.

A model is an immutable chain ``Base * J_1(q_1) * ... * J_n(q_n) * Tool``. Each joint
transform is a product of elementary rotations/translations in one of three conventions
(q is the joint variable):

* ``dh`` (standard Denavit-Hartenberg): ``Rz(theta+q) Tz(d) Tx(a) Rx(alpha)``
* ``hayati`` (standard DH with the Hayati angle, used for nearly parallel consecutive
  axes; ``beta`` replaces ``d``): ``Rz(theta+q) Tx(a) Rx(alpha) Ry(beta)``
* ``mdh`` (Craig's modified DH): ``Rx(alpha) Tx(a) Rz(theta+q) Tz(d)``; the joint's
  ``alpha`` and ``a`` are Craig's alpha_{i-1}, a_{i-1}.

For a prismatic joint q adds to ``d`` instead of ``theta``. Base and tool transforms are
``Trans(x, y, z) Rz(rz) Ry(ry) Rx(rx)``.

Every geometric quantity is a parameter, named ``theta1, d1, a1, alpha1`` (``theta2, a2,
alpha2, beta2`` on a Hayati joint), ..., then ``base_x .. base_rz`` and ``tool_x .. tool_rz``.
Lengths are mm, angles rad.

Internally the chain is split at the joint variables into constant 4x4 segments
``C_0 V_1(q_1) C_1 ... V_n(q_n) C_n`` (each V a pure rotation or translation about z);
forward kinematics and the analytic Jacobians work on that form (see ``fk.py`` and
``jacobian.py``).
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

import numpy as np

from dbbcal.arguments import NOT_GIVEN, joints_argument
from dbbcal.errors import InputError, InputTypeError, UnknownNameError
from dbbcal.kinematics.chain import ParamOp, chain_form, workspace
from dbbcal.kinematics.fk import fk_positions, fk_transforms
from dbbcal.kinematics.ik import solve_ik
from dbbcal.kinematics.jacobian import joint_jacobian, param_jacobian, pose_param_jacobian
from dbbcal.kinematics.metadata import EMPTY_METADATA, freeze_metadata, thaw_metadata
from dbbcal.kinematics.robot_writer import write_robot
from dbbcal.kinematics.transforms import rot

CONVENTIONS = ("dh", "hayati", "mdh")
JOINT_TYPES = ("revolute", "prismatic")
FRAME_PARAMS = ("x", "y", "z", "rx", "ry", "rz")

# Per convention: the parameters of a joint in order, and the elementary operations of its
# transform as (parameter name or "q", "R"|"T", axis index).
_JOINT_PARAMS = {
    "dh": ("theta", "d", "a", "alpha"),
    "hayati": ("theta", "a", "alpha", "beta"),
    "mdh": ("theta", "d", "a", "alpha"),
}


@dataclass(frozen=True)
class Joint:
    """One joint: convention, geometric values (mm, rad), optional limits (rad or mm) and
    optional largest speed ``velocity`` (rad/s, or mm/s for a prismatic joint).

    ``d`` is ``None`` on a Hayati joint and ``beta`` is ``None`` otherwise. Limits and
    velocity are in the model's joint variable q (not the controller's, see
    :attr:`RobotModel.controller`) and are not kinematic parameters.
    """

    convention: str
    theta: float
    a: float
    alpha: float
    d: float | None = 0.0
    beta: float | None = None
    joint_type: str = "revolute"
    limits: tuple[float, float] | None = None
    velocity: float | None = None

    def __post_init__(self) -> None:
        if self.convention not in CONVENTIONS:
            raise ValueError(f"unknown convention {self.convention!r}; use one of {CONVENTIONS}")
        if self.joint_type not in JOINT_TYPES:
            raise ValueError(f"unknown joint type {self.joint_type!r}; use one of {JOINT_TYPES}")
        if (self.convention == "hayati") != (self.beta is not None):
            raise ValueError("a Hayati joint has beta and no d; other joints have d and no beta")
        if self.convention == "hayati" and self.d is not None:
            raise ValueError("a Hayati joint has beta instead of d; set d=None")
        if self.convention == "hayati" and self.joint_type == "prismatic":
            raise ValueError("a Hayati joint has no d, so it cannot be prismatic")
        if self.limits is not None and not self.limits[0] < self.limits[1]:
            raise ValueError(f"limits {self.limits} must be [lower, upper] with lower < upper")
        if self.velocity is not None and not (np.isfinite(self.velocity) and self.velocity > 0):
            raise ValueError(f"velocity {self.velocity!r} must be a positive finite speed")

    @property
    def param_keys(self) -> tuple[str, ...]:
        return _JOINT_PARAMS[self.convention]

    def values(self) -> tuple[float, ...]:
        return tuple(getattr(self, k) for k in self.param_keys)


def _check_frame(values: Sequence[float] | None, what: str) -> np.ndarray:
    arr = np.zeros(6) if values is None else np.asarray(values, dtype=float).reshape(-1)
    if arr.shape != (6,):
        raise ValueError(f"{what} must have 6 values [x, y, z, rx, ry, rz], got {arr.shape}")
    return arr


def _frozen_points(points) -> Mapping[str, tuple[float, float, float]]:
    """A read-only ``{name: (x, y, z)}`` of finite floats (InputError otherwise;
    InputTypeError for what is not a mapping of number triples)."""
    if isinstance(points, MappingProxyType) and all(
            isinstance(v, tuple) for v in points.values()):
        return points
    if not isinstance(points, Mapping):
        raise InputTypeError(f"tool points must be a mapping {{name: (x, y, z) mm}}; got "
                             f"{type(points).__name__}")
    out = {}
    for name, v in points.items():
        try:
            a = np.asarray(v, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise InputTypeError(f"tool point {name!r} must be 3 numbers (mm); got "
                                 f"{type(v).__name__}") from None
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise InputError(f"tool point {name!r} must be 3 finite numbers (mm), got {v!r}")
        out[str(name)] = (float(a[0]), float(a[1]), float(a[2]))
    return MappingProxyType(out)


def _param_names(model) -> list[str]:
    names = [f"{k}{i}" for i, j in enumerate(model.joints, start=1) for k in j.param_keys]
    return names + [f"base_{k}" for k in FRAME_PARAMS] + [f"tool_{k}" for k in FRAME_PARAMS]


def _params(model) -> np.ndarray:
    vals = [v for j in model.joints for v in j.values()]
    arr = np.concatenate([np.asarray(vals, dtype=float), model.base, model.tool])
    arr.setflags(write=False)
    return arr


def _is_length(model) -> np.ndarray:
    lengths = {"d", "a", "x", "y", "z"}
    out = []
    for n in model.param_names:
        key = n.split("_", 1)[1] if "_" in n else n.rstrip("0123456789")
        out.append(key in lengths)
    return np.array(out)


def _velocities(model) -> np.ndarray:
    v = np.array([np.inf if j.velocity is None else j.velocity for j in model.joints])
    v.setflags(write=False)
    return v


def _limits(model) -> np.ndarray:
    lim = np.full((model.n_joints, 2), [-np.inf, np.inf])
    for i, j in enumerate(model.joints):
        if j.limits is not None:
            lim[i] = j.limits
    lim.setflags(write=False)
    return lim


@dataclass(frozen=True, eq=False)
class RobotModel:
    """An immutable serial-arm model. See the module docstring for the conventions.

    Parameters
    ----------
    joints:
        Joints from base to tool.
    base, tool:
        Six numbers ``[x, y, z, rx, ry, rz]`` (mm, rad): ``Trans(x,y,z) Rz(rz) Ry(ry) Rx(rx)``.
    name, source:
        Free text kept in the robot file (``source`` says where the numbers come from).
    metadata:
        Optional read-only mapping (the robot TOML's ``[calibration]`` table): what the
        model was identified from, where it is valid. Validated and frozen by
        :func:`dbbcal.kinematics.metadata.freeze_metadata` (tables become read-only
        mappings, arrays tuples); empty when absent. :meth:`with_params`,
        :meth:`perturbed` and :meth:`with_tool` keep it. Like ``name`` and ``source`` it
        is not part of equality: two models are equal when their kinematics are.
    tool_points:
        Optional named points ``{name: (x, y, z)}`` in the tool frame, mm (the robot
        TOML's ``[tool_points]``: laser-tracker reflectors, probing spheres a pose
        campaign fitted). :meth:`at_point` gives the model whose tool point is one of
        them. Kept by :meth:`with_params`, :meth:`perturbed`, :meth:`with_tool` and
        :meth:`with_metadata`; not part of equality.
    controller:
        Optional :class:`~dbbcal.kinematics.controller_joints.ControllerJoints` (the
        robot TOML's ``[controller]`` table): how the controller's joint values map to
        this model's. None means they are the model's. Kept like ``metadata``, and not
        part of equality either.
    """

    joints: tuple[Joint, ...]
    base: np.ndarray = field(default_factory=lambda: np.zeros(6))
    tool: np.ndarray = field(default_factory=lambda: np.zeros(6))
    name: str = "robot"
    source: str = ""
    angle_unit: str = "deg"
    metadata: Mapping[str, Any] = field(default_factory=lambda: EMPTY_METADATA)
    tool_points: Mapping[str, tuple[float, float, float]] = field(
        default_factory=lambda: MappingProxyType({}))
    controller: Any = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "joints", tuple(self.joints))
        object.__setattr__(self, "metadata", freeze_metadata(self.metadata, "metadata"))
        object.__setattr__(self, "tool_points", _frozen_points(self.tool_points))
        if not self.joints:
            raise ValueError("a robot needs at least one joint")
        for label, value in (("base", self.base), ("tool", self.tool)):
            arr = _check_frame(value, label)
            arr.setflags(write=False)
            object.__setattr__(self, label, arr)
        if self.angle_unit not in ("deg", "rad"):
            raise ValueError("angle_unit must be 'deg' or 'rad'")
        if self.controller is not None and self.controller.n_joints != len(self.joints):
            raise ValueError(f"the controller map has {self.controller.n_joints} joints, the "
                             f"model {len(self.joints)}")

    # ------------------------------------------------------------------ parameters
    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def param_names(self) -> list[str]:
        """Parameter names: joint parameters (``theta1, d1, a1, alpha1``, ...), then
        ``base_x .. base_rz`` and ``tool_x .. tool_rz``."""
        return workspace(self).memo("param_names", _param_names)

    @property
    def n_kinematic(self) -> int:
        """Number of joint parameters (the first ``4 * n_joints`` entries of ``params``)."""
        return 4 * self.n_joints

    @property
    def params(self) -> np.ndarray:
        """All parameter values in ``param_names`` order (mm, rad); read-only."""
        return workspace(self).memo("params", _params)

    @property
    def param_index(self) -> dict[str, int]:
        """``{parameter name: its index in params}``."""
        return workspace(self).memo("param_index",
                                    lambda m: {n: i for i, n in enumerate(m.param_names)})

    @property
    def is_length(self) -> np.ndarray:
        """Boolean mask over ``params``: True for lengths (mm), False for angles (rad)."""
        return workspace(self).memo("is_length", _is_length)

    @property
    def limits(self) -> np.ndarray:
        """(n_joints, 2) joint limits; ``-inf, inf`` where a joint has none."""
        return workspace(self).memo("limits", _limits)

    @property
    def velocities(self) -> np.ndarray:
        """(n_joints,) largest joint speeds (rad/s, mm/s for a prismatic joint); ``inf``
        where the robot file gives none."""
        return workspace(self).memo("velocities", _velocities)

    @property
    def prismatic(self) -> np.ndarray:
        """(n_joints,) boolean: True where the joint variable is a length (mm)."""
        return workspace(self).memo(
            "prismatic", lambda m: np.array([j.joint_type == "prismatic" for j in m.joints]))

    def with_params(self, values: Sequence[float] | np.ndarray) -> RobotModel:
        """A new model with all parameters replaced (``values`` in ``param_names`` order).

        Raises InputError (a ValueError; InputTypeError for what is not numbers) for a
        wrong count or non-finite values."""
        try:
            v = np.asarray(values, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise InputTypeError(f"parameter values must be {self.params.size} real numbers; "
                                 f"got {type(values).__name__}") from None
        if v.shape != self.params.shape:
            raise InputError(f"expected {self.params.size} parameter values, got {v.size}")
        if not np.all(np.isfinite(v)):
            bad = [self.param_names[i] for i in np.flatnonzero(~np.isfinite(v))]
            raise InputError(f"parameter values must be finite; not finite: {bad}")
        joints, k = [], 0
        for j in self.joints:
            kw = dict(zip(j.param_keys, v[k:k + 4].tolist(), strict=True))
            k += 4
            joints.append(Joint(convention=j.convention, joint_type=j.joint_type,
                                limits=j.limits, velocity=j.velocity, d=kw.pop("d", None),
                                beta=kw.pop("beta", None), **kw))
        n = 4 * self.n_joints
        out = RobotModel(tuple(joints), base=v[n:n + 6].copy(), tool=v[n + 6:n + 12].copy(),
                         name=self.name, source=self.source, angle_unit=self.angle_unit,
                         controller=self.controller)
        # already validated and read-only: shared, not copied (with_params runs in solver loops)
        object.__setattr__(out, "metadata", self.metadata)
        object.__setattr__(out, "tool_points", self.tool_points)
        return out

    def perturbed(self, deltas: Mapping[str, float]) -> RobotModel:
        """A new model with ``deltas`` (``{name: delta}``, mm or rad) added to parameters.

        Raises UnknownNameError (a KeyError) for a name the model does not have,
        InputTypeError for ``deltas`` that is not a mapping of numbers."""
        if not isinstance(deltas, Mapping):
            raise InputTypeError(f"deltas must be a mapping {{parameter name: delta}}; got "
                                 f"{type(deltas).__name__}")
        v = self.params.copy()
        for name, delta in deltas.items():
            if not isinstance(name, str) or name not in self.param_index:
                raise UnknownNameError(f"unknown parameter {name!r}; known: "
                                       f"{', '.join(self.param_names)}")
            if isinstance(delta, bool) or not isinstance(delta, numbers.Real):
                raise InputTypeError(f"delta of {name!r} must be a number (mm or rad); got "
                                     f"{type(delta).__name__}")
            v[self.param_index[name]] += float(delta)
        return self.with_params(v)

    def with_metadata(self, metadata: Mapping[str, Any] | None) -> RobotModel:
        """The same kinematics with ``metadata`` replacing the model's (None: empty)."""
        return RobotModel(self.joints, base=self.base.copy(), tool=self.tool.copy(),
                          name=self.name, source=self.source, angle_unit=self.angle_unit,
                          metadata=metadata, controller=self.controller,
                          tool_points=self.tool_points)

    def with_controller(self, controller) -> RobotModel:
        """The same model with another controller joint map (None: controller values
        are the model's)."""
        return replace(self, controller=controller)

    def with_tool_points(self, points: Mapping[str, Sequence[float]] | None) -> RobotModel:
        """The same kinematics with the named tool points ``points`` ({name: (x, y, z)},
        tool frame, mm) replacing the model's (None: none). InputError for a point that
        is not 3 finite numbers (InputTypeError for what is not a mapping)."""
        out = self.with_params(self.params)
        object.__setattr__(out, "tool_points", _frozen_points({} if points is None else points))
        return out

    def at_point(self, name: str) -> RobotModel:
        """The model whose tool point is the named tool point ``name``: the tool transform
        followed by ``Trans(point)`` (the orientation is the tool's). InputError naming the
        known points for an unknown name."""
        if name not in self.tool_points:
            known = ", ".join(self.tool_points) or "none (the file has no [tool_points])"
            raise InputError(f"robot {self.name!r}: no tool point {name!r}; known: {known}.")
        r = rot(2, self.tool[5]) @ rot(1, self.tool[4]) @ rot(0, self.tool[3])
        xyz = self.tool[:3] + r[:3, :3] @ np.asarray(self.tool_points[name], dtype=float)
        return self.with_tool([*xyz, *self.tool[3:]])

    def metadata_dict(self) -> dict[str, Any]:
        """A plain, mutable deep copy of :attr:`metadata` (dicts and lists)."""
        return thaw_metadata(self.metadata)

    def with_tool(self, tool: Sequence[float]) -> RobotModel:
        """A new model with another tool transform ``[x, y, z, rx, ry, rz]`` (mm, rad)."""
        v = self.params.copy()
        v[4 * self.n_joints + 6:] = _check_frame(tool, "tool")
        return self.with_params(v)

    # ------------------------------------------------------------------ chain form
    def chain(self, params: np.ndarray | None = None) -> tuple[list[np.ndarray], list[ParamOp]]:
        """Constant segments ``[C_0, ..., C_n]`` and, per parameter, where it enters
        (:func:`dbbcal.kinematics.chain.chain_form`; ``params`` optionally overrides the
        model's values, complex allowed). The model's own are kept in its
        :func:`~dbbcal.kinematics.chain.workspace`."""
        return chain_form(self, params)

    # ------------------------------------------------------------------ kinematics
    def _q(self, where: str, q_rad, q_deg, q):
        return joints_argument(f"RobotModel.{where}", self.prismatic, q_rad=q_rad,
                               q_deg=q_deg, q=q, stacklevel=4)

    def fk(self, q_rad=None, *, q_deg=None, q=NOT_GIVEN) -> np.ndarray:
        """Tool transform(s) for joint values ``q_rad`` (n,) or (N, n) (rad; mm if
        prismatic), or ``q_deg`` in degrees (``q=`` is the deprecated name of ``q_rad``).

        Returns (4, 4) or (N, 4, 4), mm.
        """
        return fk_transforms(self, self._q("fk", q_rad, q_deg, q))

    def fk_positions(self, q_rad=None, *, q_deg=None, q=NOT_GIVEN) -> np.ndarray:
        """Tool-point position(s) only, the fast path: (3,) or (N, 3), mm (joints as
        :meth:`fk`)."""
        return fk_positions(self, self._q("fk_positions", q_rad, q_deg, q))

    def param_jacobian(self, q_rad=None, *, q_deg=None, q=NOT_GIVEN) -> np.ndarray:
        """d(tool position)/d(params): (N, 3, P) for joints of shape (N, n) (or (3, P) for
        (n,); joints as :meth:`fk`)."""
        return param_jacobian(self, self._q("param_jacobian", q_rad, q_deg, q))

    def pose_param_jacobian(self, q_rad=None, *, q_deg=None, q=NOT_GIVEN) -> np.ndarray:
        """d(position, orientation)/d(params): (N, 6, P); rows 3-5 are the rotation vector
        of the small orientation change ``R' R^T`` in the base frame (rad per unit;
        joints as :meth:`fk`)."""
        return pose_param_jacobian(self, self._q("pose_param_jacobian", q_rad, q_deg, q))

    def joint_jacobian(self, q_rad=None, *, q_deg=None, q=NOT_GIVEN) -> np.ndarray:
        """Geometric joint Jacobian in the base frame: (N, 6, n) (or (6, n)); rows are
        linear (mm per unit q) then angular velocity (rad per unit q; joints as
        :meth:`fk`)."""
        return joint_jacobian(self, self._q("joint_jacobian", q_rad, q_deg, q))

    def ik(self, target, q0_rad=None, *, q0_deg=None, q0=NOT_GIVEN, **options) -> np.ndarray:
        """Joint solution(s) (rad) nearest the seed ``q0_rad`` (or ``q0_deg`` in degrees;
        ``q0=`` is the deprecated name of ``q0_rad``) reaching ``target`` (see
        ``ik.solve_ik``)."""
        seed = joints_argument("RobotModel.ik", self.prismatic, q_rad=q0_rad, q_deg=q0_deg,
                               q=q0, old="q0")
        return solve_ik(self, target, seed, **options)

    def to_toml(self, path, force: bool = True) -> None:
        """Write the model as a robot TOML file that :func:`dbbcal.load_robot` reads back
        to the identical parameters (written atomically; see
        :func:`dbbcal.kinematics.robot_writer.write_robot`)."""
        write_robot(self, path, force=force)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RobotModel):
            return NotImplemented
        return (self.param_names == other.param_names
                and np.array_equal(self.params, other.params)
                and np.array_equal(self.limits, other.limits)
                and [j.joint_type for j in self.joints] == [j.joint_type for j in other.joints])

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        conv = ",".join(j.convention for j in self.joints)
        return f"RobotModel({self.name!r}, {self.n_joints} joints [{conv}])"
