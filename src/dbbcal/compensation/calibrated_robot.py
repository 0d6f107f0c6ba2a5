"""A calibrated model: the identified geometry plus the parameter families beyond it.

:class:`CalibratedRobot` is what ``calibrated_robot.toml`` holds: the
:class:`~dbbcal.RobotModel` (pure geometry, with its named tool points) and the fitted
families of its ``[families.<name>]`` tables (:mod:`dbbcal.identification.families`).
Every consumer of a model file that predicts where the tool goes (``compensate``,
``robot fk``, ``verify``, ``simulate measure``, the design's Monte Carlo) reads it with
:func:`read_calibrated` and evaluates :meth:`CalibratedRobot.fk` at the effective joints

    q_eff = q + sum over families of B_f(q, context) x_f,

the context (:class:`~dbbcal.identification.context.SampleContext`) giving the payload and
the direction each joint approached the point from. A model file without families gives
a :class:`CalibratedRobot` whose :meth:`~CalibratedRobot.fk` is the robot's own, bit for
bit.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dbbcal.errors import InputError
from dbbcal.fileio import read_toml
from dbbcal.identification.context import motion_context, static_context
from dbbcal.identification.families.spec import FittedFamily, family_from_toml
from dbbcal.kinematics import load_robot
from dbbcal.kinematics.model import RobotModel

__all__ = ["CalibratedRobot", "families_doc", "read_calibrated"]


@dataclass(frozen=True)
class CalibratedRobot:
    """The calibrated geometry ``robot`` and its fitted ``families`` (model-file families
    only: the servo's lags are a nuisance of the campaign and never part of a model).

    ``families_robot`` is the robot the families are evaluated with (None: ``robot``):
    the model file's own, with the tool the identification had, also when ``robot`` is
    moved to a named tool point (:meth:`at_point`): the compliance's lumped mass at the
    tool does not move to the reflector the program is written for."""

    robot: RobotModel
    families: tuple[FittedFamily, ...] = ()
    families_robot: RobotModel | None = None

    def __post_init__(self) -> None:
        fams = tuple(self.families)
        bad = [f.name for f in fams if not f.spec.in_model]
        if bad:
            raise InputError(f"family {bad[0]!r} is a nuisance of the campaign and is not "
                             "part of a calibrated model.")
        object.__setattr__(self, "families", fams)

    @property
    def n_joints(self) -> int:
        return self.robot.n_joints

    @property
    def tool_points(self):
        return getattr(self.robot, "tool_points", {})

    def at_point(self, point: str) -> CalibratedRobot:
        """The same model with its geometry at the named tool ``point`` (the families
        evaluated as before, with the model file's tool: class docstring)."""
        return CalibratedRobot(self.robot.at_point(point), self.families,
                               self.families_robot or self.robot)

    @property
    def family_names(self) -> list[str]:
        return [f.name for f in self.families]

    def context(self, q, payload_kg=None, ordered: bool = True):
        """The context of joints ``q`` (N, n) rad: visited in that order (``ordered``:
        each joint's approach is the direction of its motion from the previous row, the
        first row approached as the second is) or each on its own (approach unknown), with
        ``payload_kg`` (a number or (N,), default none added)."""
        q = np.atleast_2d(np.asarray(q, float))
        if not ordered or q.shape[0] < 2:
            return static_context(q.shape[0], q.shape[1], payload_kg)
        ctx = motion_context(q, payload_kg=payload_kg)
        # the first row: approached in the direction the program then moves (the robot
        # came to it along its path), the best guess without the motion before it
        first = ctx.approach[1] if q.shape[0] > 1 else ctx.approach[0]
        ctx.approach[0] = first
        ctx.travel_rad[0] = np.where(first != 0, np.inf, 0.0)
        return ctx

    def joint_offsets(self, q, context=None) -> np.ndarray:
        """(N, n) joint offsets of the families at joints ``q`` (N, n) rad (zeros without
        families); ``context`` defaults to :meth:`context` of ``q`` in order."""
        q = np.atleast_2d(np.asarray(q, float))
        out = np.zeros_like(q)
        if not self.families:
            return out
        if context is None:
            context = self.context(q)
        robot = self.families_robot or self.robot
        for f in self.families:
            out += f.joint_offsets(robot, q, context)
        return out

    def effective_joints(self, q, context=None) -> np.ndarray:
        """The joints the geometry is evaluated at: ``q`` plus the families' offsets."""
        q = np.asarray(q, float)
        if not self.families:
            return q
        return np.atleast_2d(q) + self.joint_offsets(q, context)

    def fk(self, q, context=None, point: str | None = None) -> np.ndarray:
        """Tool transforms (N, 4, 4) (or (4, 4) for one row) at the joints ``q``; ``point``
        a named tool point."""
        model = self.robot if point is None else self.at_point(point).robot
        if not self.families:
            return model.fk(q)
        q = np.asarray(q, float)
        out = model.fk(self.effective_joints(q, context))
        return out[0] if q.ndim == 1 else out

    def fk_positions(self, q, context=None, point: str | None = None) -> np.ndarray:
        """Tool positions (N, 3) mm at the joints ``q`` (N, n) rad."""
        model = self.robot if point is None else self.at_point(point).robot
        if not self.families:
            return model.fk_positions(q)
        return model.fk_positions(self.effective_joints(q, context))

    def summary(self) -> str:
        if not self.families:
            return f"{self.robot.name}: geometry only"
        return (f"{self.robot.name}: geometry and "
                + ", ".join(f"{f.name} ({len(f.values)} terms)" for f in self.families))


def families_doc(families) -> dict:
    """The ``[families]`` table of a model file: ``{name: table}`` for every fitted family
    that belongs in a model (docs/formats.md)."""
    return {f.name: f.to_toml() for f in families if f.spec.in_model}


def read_calibrated(name_or_path) -> CalibratedRobot:
    """A preset or robot TOML as a :class:`CalibratedRobot`: the robot
    (:func:`dbbcal.load_robot`) and its ``[families]`` tables (none for a preset or a
    nominal robot file)."""
    robot = load_robot(name_or_path)
    p = Path(os.fspath(name_or_path))
    if not p.is_file():
        return CalibratedRobot(robot)
    doc = read_toml(p, "robot file").get("families")
    if doc is None:
        return CalibratedRobot(robot)
    if not isinstance(doc, dict):
        raise InputError(f"{p}: families must be a [families.<name>] table per family.")
    fams = tuple(family_from_toml(name, t, robot.n_joints, str(p)) for name, t in doc.items())
    return CalibratedRobot(robot, fams)
