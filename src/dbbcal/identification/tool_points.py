"""The fitted offsets of named tool points: the ``tool_points`` model extension.

Pose data measure named points on the tool (laser-tracker reflectors, probing spheres),
each at its nominal place in the robot file's tool frame (the campaign's
``[tool_points]``) plus an offset the fit determines: three parameters per point,
``NAME:x, NAME:y, NAME:z`` (mm, tool frame), group ``"geometric"`` (they are kinematics
and enter the combination basis with the robot's columns). The robot file's ``[tool]``
is held: the points carry what the data say about the tool.

A point's position is ``p = T_tool(q) (c + offset)``, so ``d p / d offset = R_tool(q)``
(the tool frame's rotation in the base frame) for the samples of that point and zero for
every other sample; the offsets move no joint.
"""

from __future__ import annotations

import numpy as np

from dbbcal.errors import InputError

__all__ = ["ToolPointOffsets"]


class ToolPointOffsets:
    """Offsets of the named tool points (module docstring).

    ``nominal``: ``{name: (x, y, z)}`` in the tool frame, mm (their order is the order of
    the parameters).
    """

    name = "tool_points"
    group = "geometric"

    def __init__(self, nominal: dict):
        if not nominal:
            raise InputError("tool_points: give at least one named point.")
        self.point_names = tuple(str(k) for k in nominal)
        self.nominal = np.array([np.asarray(v, float).reshape(3) for v in nominal.values()])
        self.names = tuple(f"{p}:{c}" for p in self.point_names for c in "xyz")
        self.units = ("mm",) * len(self.names)
        self._index: np.ndarray | None = None

    def __repr__(self) -> str:
        return f"ToolPointOffsets({', '.join(self.point_names)})"

    def start(self) -> np.ndarray:
        return np.zeros(len(self.names))

    def unit_mm(self, length_scale_mm: float) -> np.ndarray:
        return np.ones(len(self.names))              # lengths: 1 mm per mm

    def bind(self, obs) -> None:
        """Every sample's point (index into :attr:`point_names`, -1 for samples that are
        not pose data), from the pose blocks' point names."""
        idx = np.full(obs.q.shape[0], -1, dtype=int)
        for b, ps in zip(obs.blocks, obs._pose_slices, strict=True):
            names = getattr(b, "point_names", None)
            if getattr(b, "points_mm", None) is None or names is None:
                continue
            missing = [n for n in names if n not in self.point_names]
            if missing:
                raise InputError(f"set-up {b.name!r}: tool points {missing} have no offsets "
                                 f"(known: {', '.join(self.point_names)}).")
            own = np.array([self.point_names.index(n) for n in names], dtype=int)
            idx[ps] = own[b.point_index]
        self._index = idx

    def joint_offsets(self, x):
        return None

    def point_offsets(self, x: np.ndarray) -> np.ndarray:
        """(N, 3) each sample's offset in the tool frame, mm (zero off the pose data)."""
        x = np.asarray(x)
        off = np.zeros((self._index.size, 3), dtype=x.dtype)
        on = self._index >= 0
        off[on] = x.reshape(-1, 3)[self._index[on]]
        return off

    def position_columns(self, x: np.ndarray, state) -> np.ndarray:
        """(3, 3K, N): the tool rotation in the three columns of each sample's point."""
        r = state.tool_rotation()                     # (3, 3, N)
        n = self._index.size
        out = np.zeros((3, len(self.names), n), dtype=r.dtype)
        for k in range(len(self.point_names)):
            m = self._index == k
            out[:, 3 * k:3 * k + 3, m] = r[:, :, m]
        return out
