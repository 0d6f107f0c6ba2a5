"""Observation models: residuals and exact Jacobians of circle and interferometer data.

:class:`ObservationModel` stacks the :mod:`observation blocks <dbbcal.identification.blocks>`
of one robot (a bar circle, a position circle, an interferometer line: each block predicts
its instrument's readings from the tool-ball position ``p(q; params)`` (mm) at the
logged/commanded joints ``q`` and gives its rows of the Jacobians) into one vector.

Residuals are ``(measured - predicted) / sigma`` with the block's ``sigma_mm`` (1 by
default, so unweighted residuals are in mm); several kinds combine in one vector.

The Jacobians are analytic: the position Jacobian of every parameter is ``u x (p - o)``
(rotation about a local axis ``u`` through ``o``) or ``u`` (translation), as in
``dbbcal.kinematics.jacobian`` but laid out with the poses last for speed
(:func:`~dbbcal.kinematics.jacobian.position_jacobian`), and the chain rule through each
kind's reading.
:meth:`ObservationModel.jacobians` returns d(predicted)/d(params) and
d(predicted)/d(nuisance), both divided by sigma (the Jacobian of the residuals is their
negative).
"""

from __future__ import annotations

import weakref
from functools import cached_property

import numpy as np

from dbbcal.errors import InputError
from dbbcal.identification import full_rate
from dbbcal.identification.blocks import (
    KINDS,
    DbbBlock,
    ObservationBlock,
    observation_block,
)
from dbbcal.identification.extensions import (
    GROUPS,
    ModelExtension,
    offsets_key,
    with_extension_columns,
)
from dbbcal.identification.kept_arrays import KeptArrays
from dbbcal.identification.pose_block import moved_points, sample_points
from dbbcal.identification.setup_fit import fit_local_nuisance
from dbbcal.kinematics.chain import chain_segments, workspace
from dbbcal.kinematics.fk import as_joint_array, frames_cos_sin, positions_cos_sin, positions_kernel
from dbbcal.kinematics.jacobian import position_jacobian

__all__ = ["KINDS", "ObservationBlock", "ObservationModel", "observation_block"]


class ObservationModel:
    """The stacked observation model of a set of blocks on one robot.

    Parameters
    ----------
    robot:
        The nominal :class:`~dbbcal.RobotModel` (its ``params`` are the starting values).
    blocks:
        The :class:`ObservationBlock` list.
    columns:
        Indices of the robot parameters the fit may use (default: the joint parameters,
        ``range(robot.n_kinematic)``; add base/tool indices to consider them too).
    bar_offset:
        Add one nuisance ``bar_length_offset`` (mm) shared by the ``dbb`` blocks.
    extensions:
        :class:`~dbbcal.identification.extensions.ModelExtension` objects: parameters
        beyond the geometry (joint-offset families, tool-point offsets), appended to the
        considered robot parameters in this order (:mod:`dbbcal.identification.extensions`).

    Attributes
    ----------
    param_names:
        Names of the considered parameters: the robot's (``columns``), then every
        extension's.
    n_robot:
        How many of them are robot parameters (``len(columns)``).
    nuisance_names, nuisance0:
        Nuisance parameter names and starting values (nominal centres, zeros).
    n_rows:
        Number of residuals m.
    """

    def __init__(self, robot, blocks, columns=None, bar_offset: bool = False,
                 extensions=()) -> None:
        if not blocks:
            raise InputError("no observations: give at least one circle or line.")
        self.robot = robot
        self.blocks = list(blocks)
        self.columns = (np.arange(robot.n_kinematic) if columns is None
                        else np.asarray(columns, dtype=int))
        self.n_robot = int(self.columns.size)
        self.param_names = [robot.param_names[i] for i in self.columns]
        for b in self.blocks:
            if b.q.shape[1] != robot.n_joints:
                raise InputError(f"set-up {b.name!r}: {b.q.shape[1]} joint values per sample "
                                 f"for a {robot.n_joints}-joint robot.")
        self.q = np.ascontiguousarray(as_joint_array(
            robot, np.concatenate([b.q for b in self.blocks]))[0])
        bnames = [b.name for b in self.blocks]
        dup = sorted({n for n in bnames if bnames.count(n) > 1})
        if dup:
            raise InputError(f"set-up names must be unique; repeated: {dup}.")
        self._pose_slices = []
        self._row_slices = []
        self._nuis_slices = []
        names: list[str] = []
        start: list[np.ndarray] = []
        # set-ups: name -> (nuisance slice, first block, [block indices])
        setups: dict[str, tuple[slice, ObservationBlock, list[int]]] = {}
        pose = row = 0
        for i, b in enumerate(self.blocks):
            self._pose_slices.append(slice(pose, pose + b.n_samples))
            self._row_slices.append(slice(row, row + b.n_rows))
            nn = b.nuisance_names()
            if nn and b.setup in setups:
                ns, first, members = setups[b.setup]
                if type(first) is not type(b) or not np.allclose(first.centre_mm, b.centre_mm,
                                                            rtol=0.0, atol=1e-9):
                    raise InputError(
                        f"circles {first.name!r} and {b.name!r} share set-up {b.setup!r} but "
                        f"have different nominal centres ({first.centre_mm.tolist()} and "
                        f"{b.centre_mm.tolist()} mm); circles of one set-up (one placement of "
                        "the centre ball) have one centre: fix the centre or the setup name.")
                members.append(i)
                self._nuis_slices.append(ns)
            else:
                ns = slice(len(names), len(names) + len(nn))
                if nn:
                    setups[b.setup] = (ns, b, [i])
                self._nuis_slices.append(ns)
                names += nn
                start.append(b.nuisance_start())
            pose += b.n_samples
            row += b.n_rows
        self._setups = [(name, ns, members) for name, (ns, _, members) in setups.items()]
        self.bar_offset = bool(bar_offset) and any(b.uses_bar_length for b in self.blocks)
        if self.bar_offset:
            names.append("bar_length_offset")
            start.append(np.zeros(1))
        if len(set(names)) != len(names):
            raise InputError("set-up names must be unique (two share a nuisance name).")
        self.setup_names = [name for name, _, _ in self._setups]
        self.nuisance_names = names
        self.nuisance0 = np.concatenate(start) if start else np.zeros(0)
        self.n_rows = row
        self.measured = np.concatenate([b.measured_rows() for b in self.blocks])
        self.weights = np.concatenate([np.full(b.n_rows, 1.0 / b.sigma_mm) for b in self.blocks])
        self._kept_positions = KeptArrays()
        self._kept_joints = KeptArrays()
        self._setup_cache: dict = {}
        self._base_points = sample_points(self.blocks, self._pose_slices, self.q.shape[0])
        self.extensions = tuple(extensions)
        self._ext_slices = self._bind_extensions()

    def _bind_extensions(self) -> list[slice]:
        """Bind every extension to the samples; the slice of each in the parameter vector."""
        slices = []
        seen = {e: None for e in self.param_names}
        start = self.n_robot
        for ext in self.extensions:
            if not isinstance(ext, ModelExtension) or ext.group not in GROUPS:
                raise InputError(f"{ext!r} is not a model extension (see "
                                 "dbbcal.identification.extensions).")
            clash = [n for n in ext.names if n in seen]
            if clash:
                raise InputError(f"extension {ext.name!r}: parameter names {clash} are "
                                 "already taken.")
            seen.update(dict.fromkeys(ext.names))
            ext.bind(self)
            slices.append(slice(start, start + len(ext.names)))
            start += len(ext.names)
            self.param_names += list(ext.names)
        return slices

    # ------------------------------------------------------------------ evaluation
    def _full_params(self, x_cols) -> np.ndarray:
        """Robot parameter vector with the considered ``columns`` set to the robot part of
        ``x_cols``."""
        x_cols = np.asarray(x_cols)
        p = self.robot.params.astype(np.result_type(x_cols.dtype, float))
        p[self.columns] = x_cols[:self.n_robot]
        return p

    def x0(self) -> np.ndarray:
        """Starting values of the considered parameters (the nominal model, then every
        extension's start)."""
        x = self.robot.params[self.columns].copy()
        if not self.extensions:
            return x
        return np.concatenate([x] + [e.start() for e in self.extensions])

    def unit_mm(self, length_scale_mm: float) -> np.ndarray:
        """(P,) the mm-equivalent of one unit of each considered parameter: 1 for lengths,
        ``length_scale_mm`` for angles, what each extension says for its own."""
        lc = float(length_scale_mm)
        u = np.where(self.robot.is_length[self.columns], 1.0, lc)
        if not self.extensions:
            return u
        return np.concatenate([u] + [e.unit_mm(lc) for e in self.extensions])

    def split(self, x_cols) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """``(robot parameters (P_robot,), {extension name: its values (k,)})`` of a
        considered-parameter vector."""
        x_cols = np.asarray(x_cols)
        return self._full_params(x_cols), {e.name: x_cols[s].copy() for e, s in
                                           zip(self.extensions, self._ext_slices,
                                               strict=True)}

    def extension_groups(self) -> dict[str, np.ndarray]:
        """``{"geometric": indices, "family": indices}`` of the considered parameters:
        the robot's and the geometric extensions' columns, and the families'."""
        geo = list(range(self.n_robot))
        fam: list[int] = []
        for e, s in zip(self.extensions, self._ext_slices, strict=True):
            (geo if e.group == "geometric" else fam).extend(range(s.start, s.stop))
        return {"geometric": np.array(geo, int), "family": np.array(fam, int)}

    def effective_joints(self, x_cols) -> np.ndarray:
        """(N, n) the joints the kinematics is evaluated at: the samples' joints plus every
        extension's joint offsets at ``x_cols`` (``self.q`` itself when none moves a
        joint)."""
        x_cols = np.asarray(x_cols)
        key = offsets_key(self.extensions, x_cols[self.n_robot:])
        last = None if key is None else self._kept_joints.get(key)
        if last is not None and all(
                (r() if r is not None else None) is getattr(e, "basis", None)
                for r, e in zip(last[1], self.extensions, strict=True)):
            return last[2]
        q = self.q
        for e, s in zip(self.extensions, self._ext_slices, strict=True):
            dq = e.joint_offsets(x_cols[s])
            if dq is not None:
                q = q + dq
        if key is not None and q is not self.q:
            # kept with weak references to the bases the key names (a rebound one is freed)
            q.setflags(write=False)
            refs = [None if getattr(e, "basis", None) is None else weakref.ref(e.basis)
                    for e in self.extensions]
            self._kept_joints.put(key, (key, refs, q))
        return q

    def positions_at(self, x_cols) -> np.ndarray:
        """(3, N) tool positions (mm) for real considered-parameter values ``x_cols``."""
        q = self.effective_joints(x_cols)
        return self._positions(self._full_params(x_cols), None if q is self.q else q,
                               self.points_at(x_cols))

    def points_at(self, x_cols) -> np.ndarray | None:
        """(N, 3) every sample's point in the tool frame (mm) at ``x_cols``; None without
        pose data (:func:`~dbbcal.identification.pose_block.moved_points`)."""
        return moved_points(self._base_points, self.extensions, self._ext_slices, x_cols)

    @cached_property
    def _cos_sin_positions(self):
        """cos/sin of every joint value for the positions kernel (they depend on the
        joints only: computed once per model)."""
        return positions_cos_sin(self.q)

    @cached_property
    def _cos_sin_frames(self):
        """The same for the frames of the Jacobians (its own formula, so its own bits)."""
        return frames_cos_sin(self.robot.prismatic, self.q)

    def _positions(self, params, q=None, points=None) -> np.ndarray:
        """(3, N) positions for real robot parameter values (the fast kernel) at the samples'
        joints or the effective joints ``q`` (N, n), of the tool points ``points`` (N, 3)
        (default those of pose data, else the tool point), read-only.

        The last result is kept (the last few in ``_kept_positions.holding``): a solver
        asks for the positions of one parameter vector several times (the set-up fit,
        then the residual of the same point).
        """
        points = self._base_points if points is None else points
        key = None if params is None else np.asarray(params, dtype=float).tobytes()
        last_q = None if q is None else self._kept_joints.find(lambda kept: kept[2] is q)
        for extra in (q, points):
            if extra is not None and last_q is not None and extra is last_q[2]:
                key = (key, "effective joints", last_q[0])    # kept read-only: its values
            elif extra is not None:
                key = (key, np.asarray(extra, dtype=float).tobytes())
        got = self._kept_positions.get(key)
        if got is not None:
            return got
        if params is not None and not np.all(np.isfinite(params)):
            self.robot.with_params(params)           # raises its InputError: not finite
        # the segments of robot.with_params(params), without making that model
        segments = (workspace(self.robot).segments if params is None else
                    chain_segments(self.robot, np.asarray(params, dtype=float)))
        p = positions_kernel(segments, self.robot.prismatic,
                             self.q if q is None else q,
                             self._cos_sin_positions if q is None else None, points).T
        p.setflags(write=False)
        self._kept_positions.put(key, p)
        return p

    def _evaluate(self, x_cols, nuisance, want_jac: bool, subset=None):
        x_cols = np.asarray(x_cols)
        params = self._full_params(x_cols)
        q = self.effective_joints(x_cols) if self.extensions else self.q
        moved = q is not self.q
        sub = None if subset is None else np.asarray(subset, int)
        if self.extensions:
            sub_all = np.arange(len(self.param_names)) if sub is None else sub
            sub_r, sub_e = sub_all[sub_all < self.n_robot], sub_all[sub_all >= self.n_robot]
            cols = self.columns[sub_r]
        else:
            cols = self.columns if sub is None else self.columns[sub]
        nuisance = np.asarray(nuisance)
        complex_ = np.iscomplexobj(params) or np.iscomplexobj(nuisance) or np.iscomplexobj(q)
        if complex_:
            params = params.astype(complex)     # complex frames for a complex step
        same = not complex_ and np.array_equal(params, self.robot.params)
        points = self.points_at(x_cols)
        if want_jac and not complex_ and full_rate.in_pieces(self, points):
            ext = (x_cols, q, sub_all, sub_e) if self.extensions else ()
            return full_rate.jacobians_in_pieces(self, None if same else params, cols,
                                                 nuisance, *ext)
        if want_jac or complex_:
            p, jac = position_jacobian(self.robot, q, params=None if same else params,
                                       columns=cols, validated=True,
                                       cos_sin=None if complex_ or moved
                                       else self._cos_sin_frames, points=points)
            if self.extensions and want_jac:
                jac = with_extension_columns(self, x_cols, q, None if same else params, p,
                                             jac, sub_all, sub_e)
        else:
            p = self._positions(None if same else params, q if moved else None, points)
            jac = None
        dtype = np.result_type(p.dtype, nuisance.dtype)
        pred = np.empty(self.n_rows, dtype=dtype)
        d_l = nuisance[-1] if self.bar_offset else 0.0
        if want_jac:
            jk = np.empty((self.n_rows, jac.shape[1]), dtype=dtype)
            jn = np.zeros((self.n_rows, len(self.nuisance_names)), dtype=dtype)
        plan = self._dbb_plan
        if plan is not None:
            # every dbb block at once: the arithmetic of DbbBlock.predict, kinematic_rows
            # and nuisance_rows, element by element the same
            poses, rows, row_idx, cen, bar = plan
            d = p[:, poses] - nuisance[cen]
            r = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
            pred[rows] = r - bar - d_l
            if want_jac:
                g = d / r
                js = jac[:, :, poses]
                jk[rows] = (g[0] * js[0] + g[1] * js[1] + g[2] * js[2]).T
                jn[row_idx, cen.T] = -g.T
                if self.bar_offset:
                    jn[rows, -1] = -1.0
        for i in self._other_blocks:
            b, ps, rs, ns = (self.blocks[i], self._pose_slices[i], self._row_slices[i],
                             self._nuis_slices[i])
            pred[rs], g = b.predict(p[:, ps], nuisance[ns], d_l)
            if want_jac:
                jk[rs] = b.kinematic_rows(jac[:, :, ps], g)
                jn[rs, ns] = b.nuisance_rows(g)
                if self.bar_offset and b.uses_bar_length:
                    jn[rs, -1] = -1.0
        if not want_jac:
            return pred, None, None
        w = self.weights[:, None]
        jk *= w
        jn *= w
        return pred, jk, jn

    @cached_property
    def _other_blocks(self) -> list[int]:
        """Indices of the blocks evaluated one by one (all but dbb)."""
        return [i for i, b in enumerate(self.blocks) if not isinstance(b, DbbBlock)]

    @cached_property
    def _dbb_plan(self):
        """The dbb blocks evaluated together (None without any): their poses and rows
        (slices when contiguous, else index arrays), the rows as an (n, 1) index array, the
        nuisance index of each sample's centre coordinates (3, n) and each sample's bar
        length (n,), mm."""
        idx = [i for i, b in enumerate(self.blocks) if isinstance(b, DbbBlock)]
        if not idx:
            return None

        def span(slices):
            a = np.concatenate([np.arange(s.start, s.stop) for s in slices])
            if a.size and np.array_equal(a, np.arange(a[0], a[0] + a.size)):
                return slice(int(a[0]), int(a[0]) + a.size)
            return a

        poses = span([self._pose_slices[i] for i in idx])
        rows = span([self._row_slices[i] for i in idx])
        row_idx = np.concatenate([np.arange(self._row_slices[i].start,
                                            self._row_slices[i].stop) for i in idx])[:, None]
        cen = np.concatenate([np.repeat(np.arange(self._nuis_slices[i].start,
                                                  self._nuis_slices[i].start + 3)[:, None],
                                        self.blocks[i].n_samples, axis=1) for i in idx], axis=1)
        bar = np.concatenate([np.full(self.blocks[i].n_samples, self.blocks[i].bar_length_mm)
                              for i in idx])
        return poses, rows, row_idx, cen, bar

    def predict(self, x_cols, nuisance) -> np.ndarray:
        """(m,) predicted readings (unweighted, mm) for parameter values ``x_cols``
        (len(columns),) and ``nuisance`` (K,); complex values allowed."""
        return self._evaluate(x_cols, nuisance, want_jac=False)[0]

    def residuals(self, x_cols, nuisance) -> np.ndarray:
        """(m,) weighted residuals ``(measured - predicted) / sigma``."""
        return (self.measured - self.predict(x_cols, nuisance)) * self.weights

    def jacobians(self, x_cols, nuisance, subset=None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Weighted residuals and model Jacobians at ``(x_cols, nuisance)``.

        ``subset`` (optional indices into the considered parameters) limits ``jk`` to
        those columns.

        Returns ``(r (m,), jk (m, len(columns)), jn (m, K))`` with
        ``jk = d(predicted)/d(params) / sigma`` and ``jn`` likewise for the nuisance, so
        that the residual Jacobian is ``-[jk, jn]`` and the paper's ``J eta = S`` reads
        ``jk eta = r``.
        """
        pred, jk, jn = self._evaluate(x_cols, nuisance, want_jac=True, subset=subset)
        return (self.measured - pred) * self.weights, jk, jn

    def setup_rows(self, k: int):
        """Residual rows of set-up ``k`` (``setup_names`` order): a slice for a set-up of
        one block, else an index array."""
        members = self._setups[k][2]
        if len(members) == 1:
            return self._row_slices[members[0]]
        return np.concatenate([np.arange(self._row_slices[i].start, self._row_slices[i].stop)
                               for i in members])

    def setup_poses(self, k: int) -> np.ndarray:
        """Pose indices of set-up ``k`` (in the order of its rows)."""
        return np.concatenate([np.arange(self._pose_slices[i].start, self._pose_slices[i].stop)
                               for i in self._setups[k][2]])

    def plane_normal_nuisance(self) -> np.ndarray:
        """(K,) True for a centre-ball component normal to every circle plane of its
        set-up: the bar sees it only at second order (about dz^2 / 2L) and through the
        path's departure from the plane (servo lag), far below what a set-up error of a
        few tenths of a mm would need to be fitted; the fit holds it at nominal."""
        held = np.zeros(len(self.nuisance_names), bool)
        for _, ns, members in self._setups:
            if not isinstance(self.blocks[members[0]], DbbBlock):
                continue
            normals = {self.blocks[i].plane_normal for i in members}
            if len(normals) == 1:
                held[ns.start + normals.pop()] = True
        return held

    def setup_of_block(self) -> dict[str, str]:
        """``{block name: set-up name}`` (a block without nuisance is its own set-up)."""
        return {b.name: b.setup for b in self.blocks}

    def nuisance_groups(self) -> tuple[list[tuple[slice, np.ndarray]], np.ndarray]:
        """Block structure of the nuisance Jacobian.

        Returns ``(groups, global_idx)``: per set-up with nuisance parameters its residual
        rows (a slice, or an index array when several blocks share the set-up) and its
        nuisance indices (those columns are zero outside these rows), and the indices of
        the nuisance shared by several set-ups (the bar-length offset).
        """
        groups = [(self.setup_rows(k), np.arange(ns.start, ns.stop))
                  for k, (_, ns, _) in enumerate(self._setups)]
        glob = np.array([len(self.nuisance_names) - 1] if self.bar_offset else [], dtype=int)
        return groups, glob

    def fit_local_nuisance(self, x_cols, nuisance, free, max_iter: int = 50,
                           tol_mm: float = 1e-12, gtol: float = 1e-10,
                           return_status: bool = False, row_weights=None):
        """Best set-up parameters for fixed robot parameters:
        :func:`dbbcal.identification.setup_fit.fit_local_nuisance`."""
        return fit_local_nuisance(self, x_cols, nuisance, free, max_iter=max_iter,
                                  tol_mm=tol_mm, gtol=gtol, return_status=return_status,
                                  row_weights=row_weights)

    def block_residuals(self, r: np.ndarray) -> dict[str, np.ndarray]:
        """Split a residual vector into ``{set-up name: residual rows}``."""
        return {b.name: r[rs] for b, rs in zip(self.blocks, self._row_slices, strict=True)}

    def nuisance_of(self, nuisance: np.ndarray) -> dict[str, np.ndarray]:
        """``{block name: its set-up's nuisance values}`` (centres (3,) mm, zeros (1,) mm)."""
        return {b.name: nuisance[ns] for b, ns in zip(self.blocks, self._nuis_slices,
                                                      strict=True) if ns.stop > ns.start}

    def nuisance_from(self, by_name: dict, bar_offset_mm: float = 0.0) -> np.ndarray:
        """(K,) nuisance vector from ``{block or set-up name: values}``; missing set-ups
        keep their nominal values."""
        nu = self.nuisance0.copy()
        for b, ns in zip(self.blocks, self._nuis_slices, strict=True):
            k = ns.stop - ns.start
            for key in (b.setup, b.name):
                if k and key in by_name:
                    nu[ns] = np.asarray(by_name[key], float).reshape(k)
        if self.bar_offset:
            nu[-1] = bar_offset_mm
        return nu
