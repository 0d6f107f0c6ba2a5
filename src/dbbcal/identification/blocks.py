"""Observation blocks: the readings of one set-up, one class per kind of instrument.

Every block predicts what its instrument reads from the tool-ball positions ``p(q)``
(mm) of its samples, and gives the rows of the Jacobians by the chain rule through that
reading (the position Jacobian comes from
:func:`dbbcal.kinematics.jacobian.position_jacobian`):

* :class:`PositionBlock` (``xy``, ``xyz``): the position itself, ``p_x, p_y`` (``xy``) or
  all three (``xyz``), mm. No nuisance parameters (the data are taken to be in the robot
  base frame). Rows are component-major: first the x of every sample, then the y.
* :class:`DbbBlock` (``dbb``): the bar deviation ``||p - c_k|| - (L + dL)``, mm, with the
  centre-ball position ``c_k`` of set-up k (three nuisance parameters ``SETUP:cx,
  SETUP:cy, SETUP:cz``, base frame; circles of one set-up, e.g. the CCW and CW runs of one
  ball placement, share them) and optionally one bar-length offset ``dL`` shared by all
  set-ups (``bar_length_offset``). The component of ``c_k`` normal to the circle plane
  enters only at second order (d reading / d c_normal = -(p - c)_normal / ||p - c||,
  which is zero for a circle in the plane of its centre): it is kept as a parameter, so
  that the identifiability analysis reports it as unrecognised and the solvers hold it at
  its nominal value, and the second-order trace it leaves, about dz^2 / 2L, shows in the
  residuals (docs/method.md).
* :class:`AxisBlock` (``axis``): 1-D laser-interferometer reading ``u . (p - o) + z_j``
  along the unit direction ``u`` from the line origin ``o``, with the reading's own zero
  ``z_j`` as nuisance (``NAME:zero``), mm.

The kind strings are the spellings of the files (campaign TOML, results.json) and the
:attr:`ObservationBlock.kind` of each class (the base class is
:mod:`dbbcal.identification.observation_block`'s, handed on here); :func:`observation_block`
builds the block of a kind.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from dbbcal.errors import InputError
from dbbcal.identification.context import motion_context
from dbbcal.identification.object_memo import ObjectMemo
from dbbcal.identification.observation_block import ObservationBlock
from dbbcal.identification.pose_block import pose_blocks
from dbbcal.metrology.circle_io import plane_axes

if TYPE_CHECKING:
    from dbbcal.identification.context import SampleContext

__all__ = ["BLOCK_CLASSES", "KINDS", "AxisBlock", "DbbBlock", "ObservationBlock",
           "PositionBlock", "XYBlock", "XYZBlock", "blocks_from_campaign", "circle_context",
           "observation_block"]


@dataclass(eq=False)
class PositionBlock(ObservationBlock):
    """Tool-ball positions in the base frame (``measured`` (N, n_comp) mm)."""

    name: str
    q: np.ndarray
    measured: np.ndarray
    sigma_mm: float = 1.0
    setup: str = ""
    context: SampleContext | None = None

    def __post_init__(self) -> None:
        self.setup = self.name
        self._check()

    def measured_rows(self) -> np.ndarray:
        return self.measured.T.reshape(-1)

    def predict(self, p, nu, d_l):
        return p[:self.n_comp].reshape(-1), None

    def kinematic_rows(self, jac, g) -> np.ndarray:
        return jac[:self.n_comp].transpose(0, 2, 1).reshape(-1, jac.shape[1])


@dataclass(eq=False)
class XYBlock(PositionBlock):
    """``xy``: the x and y of the tool ball (``measured`` (N, 2) mm)."""

    kind: ClassVar[str] = "xy"
    n_comp: ClassVar[int] = 2


@dataclass(eq=False)
class XYZBlock(PositionBlock):
    """``xyz``: the tool-ball position (``measured`` (N, 3) mm)."""

    kind: ClassVar[str] = "xyz"
    n_comp: ClassVar[int] = 3


@dataclass(eq=False)
class DbbBlock(ObservationBlock):
    """``dbb``: bar deviations (``measured`` (N,) mm) about a centre ball.

    ``centre_mm`` (3,) nominal centre-ball position (base frame, mm), ``bar_length_mm``
    the nominal bar length L (mm), ``plane_normal`` the index (0, 1, 2) of the base axis
    normal to the circle plane, ``setup`` the set-up name: blocks of one set-up share one
    centre ball (nuisance ``SETUP:cx, :cy, :cz``) and must give the same ``centre_mm``;
    "" = ``name``.
    """

    kind: ClassVar[str] = "dbb"
    reads_along: ClassVar[bool] = True
    uses_bar_length: ClassVar[bool] = True

    name: str
    q: np.ndarray
    measured: np.ndarray
    centre_mm: np.ndarray | None = None
    bar_length_mm: float | None = None
    sigma_mm: float = 1.0
    plane_normal: int = 2
    setup: str = ""
    context: SampleContext | None = None

    def __post_init__(self) -> None:
        if not self.setup:
            self.setup = self.name
        self._check()
        if self.centre_mm is None or self.bar_length_mm is None:
            raise InputError(f"set-up {self.name!r}: dbb data need centre_mm and "
                             "bar_length_mm.")
        self.centre_mm = np.asarray(self.centre_mm, dtype=float).reshape(3)
        self.bar_length_mm = float(self.bar_length_mm)

    def nuisance_names(self) -> list[str]:
        return [f"{self.setup}:cx", f"{self.setup}:cy", f"{self.setup}:cz"]

    def nuisance_start(self) -> np.ndarray:
        return self.centre_mm.copy()

    def predict(self, p, nu, d_l):
        d = p - nu[:, None]
        r = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        return r - self.bar_length_mm - d_l, d / r

    def nuisance_rows(self, g) -> np.ndarray:
        return -g.T


@dataclass(eq=False)
class AxisBlock(ObservationBlock):
    """``axis``: interferometer readings along a line (``measured`` (N,) mm).

    ``origin_mm`` (3,) line origin (mm) and ``direction`` (3,) its direction (normalised
    here); nuisance: the reading's own zero ``NAME:zero`` (mm).
    """

    kind: ClassVar[str] = "axis"
    reads_along: ClassVar[bool] = True

    name: str
    q: np.ndarray
    measured: np.ndarray
    origin_mm: np.ndarray | None = None
    direction: np.ndarray | None = None
    sigma_mm: float = 1.0
    setup: str = ""
    context: SampleContext | None = None

    def __post_init__(self) -> None:
        self.setup = self.name
        self._check()
        if self.origin_mm is None or self.direction is None:
            raise InputError(f"set-up {self.name!r}: axis data need origin_mm and "
                             "direction.")
        self.origin_mm = np.asarray(self.origin_mm, dtype=float).reshape(3)
        d = np.asarray(self.direction, dtype=float).reshape(3)
        self.direction = d / np.linalg.norm(d)

    def nuisance_names(self) -> list[str]:
        return [f"{self.name}:zero"]

    def nuisance_start(self) -> np.ndarray:
        return np.zeros(1)

    def predict(self, p, nu, d_l):
        pred = self.direction @ (p - self.origin_mm[:, None]) + nu[0]
        return pred, np.broadcast_to(self.direction[:, None], p.shape)

    def nuisance_rows(self, g) -> np.ndarray:
        return np.ones((self.n_rows, 1))


CONTEXTS = ObjectMemo()
"""The sample contexts of the circles and lines whose blocks were built, one per live
object (:func:`circle_context`)."""


BLOCK_CLASSES: dict[str, type[ObservationBlock]] = {
    c.kind: c for c in (XYBlock, XYZBlock, DbbBlock, AxisBlock)}
"""The block class of each kind spelling."""
KINDS = tuple(BLOCK_CLASSES)


def observation_block(kind: str, name: str, q, measured, **fields) -> ObservationBlock:
    """The block of ``kind`` (``"xy"``, ``"xyz"``, ``"dbb"`` or ``"axis"``, the file
    spellings) with its fields (see the classes)."""
    cls = BLOCK_CLASSES.get(kind)
    if cls is None:
        raise InputError(f"set-up {name!r}: kind {kind!r} is not one of {KINDS}.")
    return cls(name=name, q=q, measured=measured, **fields)


def blocks_from_campaign(campaign, sigma_dbb_mm: float = 1.0, sigma_xy_mm: float = 1.0,
                         sigma_axis_mm: float = 1.0,
                         sigma_pose_mm: dict | None = None) -> list[ObservationBlock]:
    """Observation blocks of a (resolved) campaign: one per circle and per line, and one
    per pose set and station (:func:`~dbbcal.identification.pose_block.pose_blocks`).

    The kind of a circle follows from its data (see ``campaign.py``); ``sigma_*`` weight
    the kinds against each other when they are combined (mm per reading);
    ``sigma_pose_mm`` ({pose set: mm}) the pose sets (default each set's noise).
    """
    camp = campaign.resolved()
    blocks: list[ObservationBlock] = []
    for c in camp.circles:
        ctx = circle_context(c)
        if c.kind == "dbb":
            # each circle's own bar (extension bars), else the campaign's
            blocks.append(DbbBlock(name=c.name, q=c.joints_rad, measured=c.data.deviation_mm,
                                   centre_mm=c.centre_mm,
                                   bar_length_mm=c.length(camp.bar_length_mm),
                                   sigma_mm=sigma_dbb_mm,
                                   plane_normal=plane_axes(c.plane)[2],
                                   setup=getattr(c, "setup", "") or c.name, context=ctx))
        else:
            blocks.append(observation_block(c.kind, c.name, c.joints_rad, c.data.xyz_mm,
                                            sigma_mm=sigma_xy_mm, context=ctx))
    for ln in camp.lines:
        blocks.append(AxisBlock(name=ln.name, q=ln.joints_rad, measured=ln.data.measured_mm,
                                origin_mm=ln.origin_mm, direction=ln.direction,
                                sigma_mm=sigma_axis_mm,
                                context=CONTEXTS.get(
                                    ln, (ln.joints_rad,),
                                    partial(motion_context, ln.joints_rad, moving=False))))
    if getattr(camp, "poses", None):
        blocks += pose_blocks(camp, sigma_pose_mm)
    return blocks


def circle_context(circle):
    """The :class:`~dbbcal.identification.context.SampleContext` of a circle's samples,
    taken in row order as one continuous motion: the time on the campaign's clock (its
    ``start_time`` plus its ``time_s`` column), the velocity from ``time_s`` (None without
    one), the approach of each joint from its motion along the circle (the start
    approached the way the circle then moves it: a circle is run on from its lead-in
    arc), the circle's ``payload_kg``.

    The context is made once per circle object and handed back while the circle lives
    and still holds the very joint and time arrays, start time and payload it was made
    from (:data:`CONTEXTS`): a calibration builds the blocks of its campaign several
    times (the fit, then each outcome), and every copy of a resolved campaign shares its
    circles. The arrays of a campaign are not written in place (a changed circle is a new
    one, ``dataclasses.replace``)."""
    inputs = (circle.joints_rad, circle.data.time_s, getattr(circle, "start_time_s", None),
              getattr(circle, "payload_kg", None))
    return CONTEXTS.get(circle, inputs, lambda: _circle_context(circle))


def _circle_context(circle):
    q = circle.joints_rad
    t = circle.data.time_s
    if t is not None and (t.size < 2 or np.any(np.diff(t) <= 0)):
        t = None                      # not a time base the velocity can be taken on
    start = getattr(circle, "start_time_s", None)
    if t is not None and start is not None:
        t = t + start                 # the campaign's clock
    payload = getattr(circle, "payload_kg", None)
    ctx = motion_context(q, t, payload_kg=payload)
    first = np.zeros(q.shape[1])
    for j in range(q.shape[1]):
        moved = np.flatnonzero(ctx.approach[:, j] != 0)
        if moved.size:
            first[j] = ctx.approach[moved[0], j]
    if np.any(first != 0):
        ctx = motion_context(q, t, approach0=first, payload_kg=payload)
    return ctx
