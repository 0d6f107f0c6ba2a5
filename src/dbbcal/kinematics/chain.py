"""The chain form of a robot model and its workspace.

A model's chain ``Base * J_1(q_1) * ... * J_n(q_n) * Tool`` is split at the joint
variables into constant 4x4 segments ``C_0 V_1(q_1) C_1 ... V_n(q_n) C_n`` (each V a pure
rotation or translation about z), and every parameter is located as one elementary
factor inside one segment (:class:`ParamOp`): forward kinematics (``fk.py``) and the
analytic Jacobians (``jacobian.py``) work on that form.

The model is data and never changes; what is derived from it lives in its
:class:`KinematicsWorkspace` (pinocchio's Model and Data): :func:`workspace` makes it once
per model and keeps it while the model lives, so the kernels that evaluate one model
many times (a solver's iterations, a batch of programs) compute the chain once.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from dbbcal.kinematics.transforms import rot, trans

__all__ = ["KinematicsWorkspace", "ParamOp", "chain_form", "chain_segments", "workspace"]

_JOINT_OPS = {
    "dh": (("theta", "R", 2), ("q", "R", 2), ("d", "T", 2), ("a", "T", 0), ("alpha", "R", 0)),
    "hayati": (("theta", "R", 2), ("q", "R", 2), ("a", "T", 0), ("alpha", "R", 0),
               ("beta", "R", 1)),
    "mdh": (("alpha", "R", 0), ("a", "T", 0), ("theta", "R", 2), ("q", "R", 2), ("d", "T", 2)),
}
_FRAME_OPS = (("x", "T", 0), ("y", "T", 1), ("z", "T", 2), ("rz", "R", 2), ("ry", "R", 1),
              ("rx", "R", 0))


@dataclass(frozen=True)
class ParamOp:
    """Where a parameter enters the chain: segment, constant prefix within it, op kind."""

    segment: int          # index s of the constant segment C_s holding this factor
    prefix: np.ndarray    # (4, 4) product of the factors of C_s before this one
    kind: str             # "R" rotation or "T" translation
    axis: int             # 0, 1, 2 = local x, y, z


def chain_form(model, params: np.ndarray | None = None
               ) -> tuple[list[np.ndarray], list[ParamOp]]:
    """Constant segments ``[C_0, ..., C_n]`` and, per parameter, where it enters.

    ``params`` (optional, any float or complex dtype) overrides the model's values;
    this is how complex-step derivative checks run through the same code.
    """
    return _chain(model, params, locate=True)


def chain_segments(model, params: np.ndarray) -> list[np.ndarray]:
    """The segments of :func:`chain_form` alone (the same products, so the same bits) at
    the parameter values ``params`` of ``model``'s structure: those of
    ``chain_form(model.with_params(params))`` without making that model (the positions
    of a solver's new parameter vector)."""
    return _chain(model, params, locate=False)[0]


def _chain(model, params, locate: bool):
    p = model.params if params is None else np.asarray(params)
    if p.shape != model.params.shape:
        raise ValueError(f"expected {model.params.size} parameter values, got {p.shape}")
    dtype = np.result_type(p.dtype, float)
    value = dict(zip(model.param_names, p, strict=True))
    segments: list[np.ndarray] = []
    where: dict[str, ParamOp] = {}
    current = np.eye(4, dtype=dtype)
    for name, kind, ax in workspace(model).memo("chain_ops", _chain_ops):
        if name is None:
            segments.append(current)
            current = np.eye(4, dtype=dtype)
            continue
        if locate:
            where[name] = ParamOp(len(segments), current.copy(), kind, ax)
        factor = rot(ax, value[name]) if kind == "R" else trans(ax, value[name])
        current = current @ factor
    segments.append(current)
    return segments, [where[n] for n in model.param_names] if locate else []


def _chain_ops(model) -> list[tuple[str | None, str, int]]:
    """The chain's elementary factors in order: (parameter name, or None for a joint
    variable; "R" or "T"; axis)."""
    ops: list[tuple[str | None, str, int]] = []
    ops += [(f"base_{k}", kind, ax) for k, kind, ax in _FRAME_OPS]
    for i, j in enumerate(model.joints, start=1):
        for key, kind, ax in _JOINT_OPS[j.convention]:
            if key == "q":
                ops.append((None, "T" if j.joint_type == "prismatic" else "R", 2))
            else:
                ops.append((f"{key}{i}", kind, ax))
    ops += [(f"tool_{k}", kind, ax) for k, kind, ax in _FRAME_OPS]
    return ops


class KinematicsWorkspace:
    """What is derived from one model, computed on first use (see the module docstring).

    The model's own properties (``params``, ``param_names``, ``limits``, ...) and the
    kernels' tables (:attr:`segments`, :attr:`param_ops`, the parameter Jacobian's
    tables) are kept here under a name, each made once by :meth:`memo`. The workspace
    holds its model weakly: it never keeps a model alive.
    """

    def __init__(self, model):
        self._model = weakref.ref(model)
        self._memo: dict[str, object] = {}

    def memo(self, key: str, compute):
        """The value kept under ``key``, made by ``compute(model)`` the first time."""
        try:
            return self._memo[key]
        except KeyError:
            value = self._memo[key] = compute(self._model())
            return value

    @property
    def segments(self) -> list[np.ndarray]:
        """The constant segments ``[C_0, ..., C_n]``, (4, 4) each, read-only."""
        return self.memo("segments", _read_only_segments)

    @property
    def param_ops(self) -> list[ParamOp]:
        """Per parameter (``model.param_names`` order) where it enters the chain."""
        return self.memo("param_ops", lambda m: chain_form(m)[1])

    def jacobian_tables(self, build) -> list:
        """The parameter Jacobian's per-segment tables, made by ``build(param_ops)`` the
        first time (``jacobian.py`` owns their layout)."""
        return self.memo("jacobian_tables", lambda m: build(self.param_ops))


def _read_only_segments(model) -> list[np.ndarray]:
    segs = chain_form(model)[0]
    for s in segs:
        s.setflags(write=False)
    return segs


_WORKSPACES: dict[int, KinematicsWorkspace] = {}


def workspace(model) -> KinematicsWorkspace:
    """The :class:`KinematicsWorkspace` of ``model``, made on first use and dropped when
    the model is garbage-collected (models are immutable, so it never goes stale)."""
    key = id(model)
    ws = _WORKSPACES.get(key)
    if ws is None:
        ws = KinematicsWorkspace(model)
        _WORKSPACES[key] = ws
        weakref.finalize(model, _WORKSPACES.pop, key, None)
    return ws
