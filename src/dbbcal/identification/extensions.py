"""Model parameters beyond the robot's geometry: the extension protocol of the
:class:`~dbbcal.identification.observations.ObservationModel`.

The parameter vector of the solvers is ``[robot.params[columns], ext_1, ext_2, ...]``:
the considered robot parameters first, then every extension's own parameters in the
order the extensions were given. An extension changes the predicted tool-point position
in one or both of two ways:

* **joint offsets** ``dq`` (N, n) rad (mm for a prismatic joint), added to the logged or
  commanded joints before the forward kinematics: joint compliance, transmission error,
  lost motion, servo lag (docs/method.md). The geometric Jacobian is then evaluated at
  the effective joints ``q + sum(dq)``;
* **its own position columns** ``d p / d x_ext`` (3, k, N) mm per unit, at the
  evaluation state (:class:`EvaluationState`): for a joint-offset extension the joint
  Jacobian contracted with ``d dq / d x_ext``; for a tool-point offset the tool rotation.

``group`` says how the selection treats the extension's columns: ``"geometric"`` columns
enter the combination basis with the robot's (they are kinematics: a tool point's
offset), ``"family"`` columns are one block candidate tried on top of the chosen
geometry (issue 22's parameter families).

:class:`LinearJointOffsets` is the common case: ``dq = B @ x`` with a basis ``B``
(N, n, k) that the extension computes once from the samples when it is bound.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

from dbbcal.errors import InputError
from dbbcal.identification.tool_points import ToolPointOffsets
from dbbcal.kinematics.fk import fk_frames_t

__all__ = ["GROUPS", "EvaluationState", "LinearJointOffsets", "ModelExtension",
           "basis_columns", "basis_of_poses", "basis_offsets", "joint_jacobian_t",
           "offsets_key", "with_extension_columns"]

GROUPS = ("geometric", "family")
"""How the selection treats an extension's columns (module docstring)."""


@runtime_checkable
class ModelExtension(Protocol):
    """What an extension gives the observation model (module docstring)."""

    name: str
    """Its name (unique in one model), e.g. ``"compliance"``."""
    names: tuple[str, ...]
    """Its parameter names (unique across the model), e.g. ``"compliance:j2"``."""
    group: str
    """``"geometric"`` or ``"family"`` (:data:`GROUPS`)."""

    def start(self) -> np.ndarray:
        """(k,) starting (nominal) values."""

    def unit_mm(self, length_scale_mm: float) -> np.ndarray:
        """(k,) the mm-equivalent of one unit of each parameter at the characteristic
        length ``length_scale_mm`` (the column scaling of identifiability and the fits)."""

    def bind(self, obs) -> None:
        """Called once by the observation model with itself: precompute what depends on
        the samples only (``obs.q`` (N, n) rad, ``obs.blocks`` and their order)."""

    def joint_offsets(self, x: np.ndarray) -> np.ndarray | None:
        """(N, n) joint offsets at the values ``x`` (k,) (complex allowed), or None when the
        extension moves no joint."""

    def position_columns(self, x: np.ndarray, state: EvaluationState) -> np.ndarray:
        """(3, k, N) d(tool-point position)/d(x) at ``state``, mm per unit."""


def offsets_key(extensions, x_ext: np.ndarray):
    """The key under which an observation model keeps the effective joints of the
    extensions' values ``x_ext`` (the considered parameters after the robot's): their
    dtype and bytes and the identity of every extension's ``basis`` (the model keeps weak
    references to check it is still the same object), when each
    extension's offsets are those of its ``basis`` (N, n, k) (:class:`LinearJointOffsets`,
    a family: a rebound extension has a new basis, so a new key) or moves no joint
    (tool-point offsets); None otherwise (nothing kept)."""
    bases = [getattr(e, "basis", None) for e in extensions]
    if not all(basis_of_poses(e) or isinstance(e, ToolPointOffsets) for e in extensions):
        return None
    x_ext = np.asarray(x_ext)
    return x_ext.dtype.str, x_ext.tobytes(), tuple(id(b) for b in bases)


def basis_columns(jq: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """(3, k, N) position columns ``einsum("anN,Nnk->akN", jq, basis)`` of a linear
    joint-offset basis ``basis`` (N, n, k) through the joint Jacobian ``jq`` (3, n, N):
    summed joint by joint in joint order over the basis laid out (n, k, N) (the sums
    einsum forms, in its order; three times faster than its loop at k = 4)."""
    bt = np.ascontiguousarray(np.asarray(basis).transpose(1, 2, 0))     # (n, k, N)
    out = jq[:, 0, None, :] * bt[None, 0]
    for j in range(1, bt.shape[0]):
        out += jq[:, j, None, :] * bt[None, j]
    return out


def basis_of_poses(ext) -> bool:
    """Whether the extension ``ext`` is linear in a ``basis`` (N, n, k) pose by pose
    (its class says ``offsets_from_basis``, and it is bound): its offsets and position
    columns at some poses are those of the basis rows of these poses."""
    return bool(getattr(ext, "offsets_from_basis", False)) and isinstance(
        getattr(ext, "basis", None), np.ndarray)


def joint_jacobian_t(prismatic: np.ndarray, frames: np.ndarray, tool: np.ndarray,
                     p: np.ndarray | None = None) -> np.ndarray:
    """Position rows of the joint Jacobian with the poses last, (3, n, N), from the frames
    of :func:`~dbbcal.kinematics.fk.fk_frames_t` ((n + 1, 3, 4, N) and (3, 4, N)): joint
    j's axis ``z_j`` through ``o_j`` moves the tool point by ``z_j x (p - o_j)`` per rad
    (``z_j`` per mm for a prismatic joint). ``p`` (3, N): the points moved, when they are
    not the tool point (pose data's tool points)."""
    if p is None:
        p = tool[:, 3]                                # (3, N)
    z = frames[1:, :, 2]                              # (n, 3, N)
    d = p[None] - frames[1:, :, 3]
    jac = np.empty((3, z.shape[0], z.shape[2]), dtype=np.result_type(z.dtype, p.dtype))
    jac[0] = z[:, 1] * d[:, 2] - z[:, 2] * d[:, 1]
    jac[1] = z[:, 2] * d[:, 0] - z[:, 0] * d[:, 2]
    jac[2] = z[:, 0] * d[:, 1] - z[:, 1] * d[:, 0]
    pris = np.asarray(prismatic, bool)
    if pris.any():
        jac[:, pris] = z[pris].transpose(1, 0, 2)
    return jac


class EvaluationState:
    """Where the observation model is evaluating: the effective joints ``q`` (N, n), the
    robot parameter vector ``params`` (P_robot,) (None: the nominal), the tool-point
    positions ``p`` (3, N) mm; the joint Jacobian and the tool rotation are computed on
    demand, once."""

    def __init__(self, robot, q: np.ndarray, params: np.ndarray | None, p: np.ndarray):
        self.robot = robot
        self.q = q
        self.params = params
        self.p = p
        self._frames = None
        self._joint_jacobian = None

    def _frames_tool(self):
        if self._frames is None:
            self._frames = fk_frames_t(self.robot, self.q, self.params)
        return self._frames

    def joint_jacobian(self) -> np.ndarray:
        """(3, n, N) d p / d q at the state, mm per rad (per mm for prismatic joints),
        computed once (read-only: every extension of the model contracts the same)."""
        if self._joint_jacobian is None:
            frames, tool = self._frames_tool()
            jq = joint_jacobian_t(self.robot.prismatic, frames, tool, self.p)
            jq.setflags(write=False)
            self._joint_jacobian = jq
        return self._joint_jacobian

    def tool_rotation(self) -> np.ndarray:
        """(3, 3, N) rotation of the tool frame in the base frame at the state."""
        return self._frames_tool()[1][:, :3]


class LinearJointOffsets:
    """A joint-offset extension linear in its parameters: ``dq = B x``.

    Parameters
    ----------
    name:
        The extension's name.
    names:
        Its k parameter names.
    basis_of:
        ``basis_of(obs) -> B`` (N, n, k): d(joint offsets)/d(parameters) over the model's
        stacked samples (rad per unit; mm per unit for a prismatic joint), computed once
        at :meth:`bind`.
    unit_mm:
        (k,) or a scalar: the mm-equivalent of one unit at L_c = 1 mm, multiplied by the
        characteristic length for parameters whose unit moves the tool by a lever arm
        (``lever`` True); lengths are not multiplied.
    lever:
        (k,) or a scalar bool: the unit acts through a lever arm (a joint angle) and its
        mm-equivalent scales with L_c.
    group:
        ``"family"`` (default) or ``"geometric"``.
    start:
        (k,) starting values (default zeros).
    """

    offsets_from_basis = True
    """``joint_offsets(x) = basis @ x`` and the position columns are the joint Jacobian
    contracted with ``basis`` (N, n, k), pose by pose: the full-rate paths take the rows of
    ``basis`` of the poses they evaluate (:func:`basis_of_poses`)."""

    def __init__(self, name: str, names, basis_of: Callable, unit_mm=1.0, lever=True,
                 group: str = "family", start=None):
        self.name = str(name)
        self.names = tuple(str(n) for n in names)
        if group not in GROUPS:
            raise InputError(f"extension {name!r}: group {group!r} is not one of {GROUPS}.")
        self.group = group
        k = len(self.names)
        self._basis_of = basis_of
        self._unit = np.broadcast_to(np.asarray(unit_mm, float), (k,)).copy()
        self._lever = np.broadcast_to(np.asarray(lever, bool), (k,)).copy()
        self._start = np.zeros(k) if start is None else np.asarray(start, float).reshape(k)
        self.basis: np.ndarray | None = None

    def __repr__(self) -> str:
        return f"LinearJointOffsets({self.name!r}, {len(self.names)} parameters, {self.group})"

    def start(self) -> np.ndarray:
        return self._start.copy()

    def unit_mm(self, length_scale_mm: float) -> np.ndarray:
        return np.where(self._lever, self._unit * float(length_scale_mm), self._unit)

    def bind(self, obs) -> None:
        b = np.asarray(self._basis_of(obs), dtype=float)
        want = (obs.q.shape[0], obs.q.shape[1], len(self.names))
        if b.shape != want:
            raise InputError(f"extension {self.name!r}: its basis has shape {b.shape}; "
                             f"expected {want} (samples, joints, parameters).")
        if not np.all(np.isfinite(b)):
            raise InputError(f"extension {self.name!r}: its basis is not finite.")
        self.basis = b

    def joint_offsets(self, x: np.ndarray) -> np.ndarray | None:
        return basis_offsets(self.basis, x)

    def position_columns(self, x: np.ndarray, state: EvaluationState) -> np.ndarray:
        return basis_columns(state.joint_jacobian(), self.basis)


def basis_offsets(basis: np.ndarray, x) -> np.ndarray | None:
    """(N, n) joint offsets ``B x`` of a linear basis ``basis`` (N, n, k) at the values
    ``x`` (k,) (complex allowed); None when every value is 0 (no joint moves: the
    kinematics keeps the samples' own joints)."""
    x = np.asarray(x)
    if not np.any(x):
        return None
    n_samples, n_joints, k = basis.shape
    # one matrix-vector product over the (N*n, k) view: numpy's stacked matmul would
    # loop over the N small (n, k) matrices outside BLAS
    return (np.ascontiguousarray(basis).reshape(n_samples * n_joints, k) @ x).reshape(
        n_samples, n_joints)


def with_extension_columns(obs, x_cols, q, params, p, jac_r, sub_all, sub_e,
                           poses: slice | None = None) -> np.ndarray:
    """(3, len(sub_all), N) the position Jacobian of an observation model's considered
    parameters ``sub_all`` (indices) in that order: the robot's ``jac_r`` (its columns
    among ``sub_all``, in order) beside the extensions' position columns (``sub_e``, the
    indices of extension parameters), at the effective joints ``q``, robot parameters
    ``params`` (None: nominal) and positions ``p`` (3, N). ``poses``: ``q``, ``p`` and
    ``jac_r`` are those of these poses of the model only (the full-rate Jacobians in
    pieces; every extension then :func:`basis_of_poses`)."""
    state = EvaluationState(obs.robot, q, params, p)
    ext_cols = []
    for e, s in zip(obs.extensions, obs._ext_slices, strict=True):
        if np.any((sub_e >= s.start) & (sub_e < s.stop)):
            cols = (e.position_columns(x_cols[s], state) if poses is None else
                    basis_columns(state.joint_jacobian(), e.basis[poses]))
            ext_cols.append((s, cols))
    jac = np.empty((3, sub_all.size, p.shape[1]), dtype=np.result_type(jac_r, p))
    jac[:, np.flatnonzero(sub_all < obs.n_robot)] = jac_r
    for pos in np.flatnonzero(sub_all >= obs.n_robot):
        i = sub_all[pos]
        for s, cols in ext_cols:
            if s.start <= i < s.stop:
                jac[:, pos] = cols[:, i - s.start]
    return jac
