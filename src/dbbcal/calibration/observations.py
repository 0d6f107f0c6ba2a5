"""Observation models: residuals and exact Jacobians of circle and interferometer data.

Every kind predicts what an instrument reads from the tool-ball position ``p(q; params)``
(mm) at the logged/commanded joints ``q``:

* ``xy`` / ``xyz``: the position itself, ``p_x, p_y`` (``xy``) or all three (``xyz``), mm.
  No nuisance parameters (the data are taken to be in the robot base frame).
* ``dbb``: the bar deviation ``||p - c_k|| - (L + dL)``, mm, with the centre-ball position
  ``c_k`` of set-up k (three nuisance parameters ``SETUP:cx, SETUP:cy, SETUP:cz``, base
  frame; circles of one set-up, e.g. the CCW and CW runs of one ball placement, share them)
  and optionally one bar-length offset ``dL`` shared by all set-ups (``bar_length_offset``).
  The component of ``c_k`` normal to the circle plane enters only at second order
  (d reading / d c_normal = -(p - c)_normal / ||p - c||, which is zero for a circle in the
  plane of its centre): it is kept as a parameter, so that the identifiability analysis
  reports it as unrecognised and the solvers hold it at its nominal value, and the
  second-order trace it leaves, about dz^2 / 2L, shows in the residuals (docs/method.md).
* ``axis``: 1-D laser-interferometer reading ``u . (p - o) + z_j`` along the unit direction
  ``u`` from the line origin ``o``, with the reading's own zero ``z_j`` as nuisance
  (``NAME:zero``), mm.

Residuals are ``(measured - predicted) / sigma`` with the block's ``sigma_mm`` (1 by
default, so unweighted residuals are in mm); several kinds combine in one vector. Rows of
a block are component-major: for ``xy`` first the x of every sample, then the y.

The Jacobians are analytic: the position Jacobian of every parameter is ``u x (p - o)``
(rotation about a local axis ``u`` through ``o``) or ``u`` (translation), as in
``dbbcal.kinematics.jacobian`` but laid out with the poses last for speed, and the chain
rule through each kind's reading. :meth:`ObservationModel.jacobians` returns
d(predicted)/d(params) and d(predicted)/d(nuisance), both divided by sigma (the
Jacobian of the residuals is their negative).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dbbcal.errors import InputError

__all__ = [
    "KINDS",
    "ObservationBlock",
    "ObservationModel",
    "blocks_from_campaign",
    "position_jacobian",
]

KINDS = ("xy", "xyz", "dbb", "axis")
_NCOMP = {"xy": 2, "xyz": 3, "dbb": 1, "axis": 1}


def position_jacobian(model, q: np.ndarray, params=None, columns=None, *,
                      validated: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Tool positions and their parameter Jacobian with the poses last.

    Parameters
    ----------
    model:
        The robot.
    q:
        (N, n) joint values, rad.
    params:
        Optional (P,) parameter values overriding the model's (complex allowed, for
        complex-step checks).
    columns:
        Indices of the parameters wanted (default all P).
    validated:
        ``q`` is already a checked float (N, n) array (skips the validation).

    Returns
    -------
    (p, jac):
        ``p`` (3, N) tool positions, mm; ``jac`` (3, len(columns), N), mm per mm or rad.
    """
    from dbbcal.kinematics.fk import as_joint_array, fk_frames_t

    qa = q if validated else as_joint_array(model, q)[0]
    fr, tool = fk_frames_t(model, qa, params)          # (n+1, 3, 4, N), (3, 4, N)
    ops = model._param_ops if params is None else model.chain(params)[1]
    cols = np.arange(len(ops)) if columns is None else np.asarray(columns, dtype=int)
    n_pose = qa.shape[0]
    p = np.ascontiguousarray(tool[:, 3])
    jac = np.empty((3, cols.size, n_pose), dtype=p.dtype)
    seg_of = np.array([ops[c].segment for c in cols])
    for s in np.unique(seg_of):
        pos = np.flatnonzero(seg_of == s)           # positions in the output
        k = cols[pos]
        a = np.array([ops[i].prefix[:3, ops[i].axis] for i in k])   # (k, 3) local axes
        b = np.array([ops[i].prefix[:3, 3] for i in k])             # (k, 3) local origins
        fs = fr[s]                                                  # (3, 4, N)
        u = a[None] @ fs[:, :3]                                     # (3, k, N)
        rot = np.array([ops[i].kind == "R" for i in k])
        if np.any(~rot):
            jac[:, pos[~rot]] = u[:, ~rot]
        if np.any(rot):
            o = b[rot][None] @ fs[:, :3] + fs[:, 3][:, None, :]
            d = p[:, None, :] - o
            ur = u[:, rot]
            pr = pos[rot]
            jac[0, pr] = ur[1] * d[2] - ur[2] * d[1]
            jac[1, pr] = ur[2] * d[0] - ur[0] * d[2]
            jac[2, pr] = ur[0] * d[1] - ur[1] * d[0]
    return p, jac


@dataclass
class ObservationBlock:
    """The readings of one set-up (a circle or an interferometer line).

    Attributes
    ----------
    kind:
        ``"xy"``, ``"xyz"``, ``"dbb"`` or ``"axis"``.
    name:
        Set-up name, used in the nuisance names.
    q:
        (N, n) joint values of the samples, rad.
    measured:
        (N, 2) / (N, 3) positions (mm) for ``xy`` / ``xyz``; (N,) bar deviations (mm) for
        ``dbb``; (N,) interferometer readings along the axis (mm) for ``axis``.
    centre_mm:
        (3,) nominal centre-ball position (``dbb``), base frame, mm.
    bar_length_mm:
        Nominal bar length L (``dbb``), mm.
    origin_mm, direction:
        (3,) line origin (mm) and unit direction (``axis``).
    sigma_mm:
        Standard deviation of one reading, mm (residual weight 1/sigma).
    plane_normal:
        Index (0, 1, 2) of the base axis normal to the circle plane (``dbb``).
    setup:
        Set-up name (``dbb``): blocks of one set-up share one centre ball (nuisance
        ``SETUP:cx, :cy, :cz``) and must give the same ``centre_mm``; "" = ``name``.
    """

    kind: str
    name: str
    q: np.ndarray
    measured: np.ndarray
    centre_mm: np.ndarray | None = None
    bar_length_mm: float | None = None
    origin_mm: np.ndarray | None = None
    direction: np.ndarray | None = None
    sigma_mm: float = 1.0
    plane_normal: int = field(default=2)
    setup: str = ""

    def __post_init__(self) -> None:
        if not self.setup or self.kind != "dbb":
            self.setup = self.name
        if self.kind not in KINDS:
            raise InputError(f"set-up {self.name!r}: kind {self.kind!r} is not one of {KINDS}.")
        self.q = np.asarray(self.q, dtype=float)
        self.measured = np.asarray(self.measured, dtype=float)
        n = self.q.shape[0]
        want = {"xy": (n, 2), "xyz": (n, 3), "dbb": (n,), "axis": (n,)}[self.kind]
        if self.measured.shape != want:
            raise InputError(f"set-up {self.name!r}: {self.kind} data have shape "
                             f"{self.measured.shape}; expected {want} for {n} joint samples.")
        if not np.all(np.isfinite(self.measured)):
            raise InputError(f"set-up {self.name!r}: the readings contain NaN or inf; remove "
                             "those samples.")
        if self.kind == "dbb":
            if self.centre_mm is None or self.bar_length_mm is None:
                raise InputError(f"set-up {self.name!r}: dbb data need centre_mm and "
                                 "bar_length_mm.")
            self.centre_mm = np.asarray(self.centre_mm, dtype=float).reshape(3)
            self.bar_length_mm = float(self.bar_length_mm)
        if self.kind == "axis":
            if self.origin_mm is None or self.direction is None:
                raise InputError(f"set-up {self.name!r}: axis data need origin_mm and "
                                 "direction.")
            self.origin_mm = np.asarray(self.origin_mm, dtype=float).reshape(3)
            d = np.asarray(self.direction, dtype=float).reshape(3)
            self.direction = d / np.linalg.norm(d)
        if not (np.isfinite(self.sigma_mm) and self.sigma_mm > 0):
            raise InputError(f"set-up {self.name!r}: sigma_mm must be positive.")

    @property
    def n_samples(self) -> int:
        return int(self.q.shape[0])

    @property
    def n_rows(self) -> int:
        return self.n_samples * _NCOMP[self.kind]

    def nuisance_names(self) -> list[str]:
        if self.kind == "dbb":
            return [f"{self.setup}:cx", f"{self.setup}:cy", f"{self.setup}:cz"]
        if self.kind == "axis":
            return [f"{self.name}:zero"]
        return []

    def nuisance_start(self) -> np.ndarray:
        if self.kind == "dbb":
            return self.centre_mm.copy()
        if self.kind == "axis":
            return np.zeros(1)
        return np.zeros(0)

    def measured_rows(self) -> np.ndarray:
        """(n_rows,) measured values in residual-row order (component-major)."""
        if self.kind in ("xy", "xyz"):
            return self.measured.T.reshape(-1)
        return self.measured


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

    Attributes
    ----------
    param_names:
        Names of the considered robot parameters (``columns``).
    nuisance_names, nuisance0:
        Nuisance parameter names and starting values (nominal centres, zeros).
    n_rows:
        Number of residuals m.
    """

    def __init__(self, robot, blocks, columns=None, bar_offset: bool = False) -> None:
        if not blocks:
            raise InputError("no observations: give at least one circle or line.")
        self.robot = robot
        self.blocks = list(blocks)
        self.columns = (np.arange(robot.n_kinematic) if columns is None
                        else np.asarray(columns, dtype=int))
        self.param_names = [robot.param_names[i] for i in self.columns]
        for b in self.blocks:
            if b.q.shape[1] != robot.n_joints:
                raise InputError(f"set-up {b.name!r}: {b.q.shape[1]} joint values per sample "
                                 f"for a {robot.n_joints}-joint robot.")
        from dbbcal.kinematics.fk import as_joint_array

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
                if first.kind != b.kind or not np.allclose(first.centre_mm, b.centre_mm,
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
        self.bar_offset = bool(bar_offset) and any(b.kind == "dbb" for b in self.blocks)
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

    # ------------------------------------------------------------------ evaluation
    def _full_params(self, x_cols) -> np.ndarray:
        """Robot parameter vector with the considered ``columns`` set to ``x_cols``."""
        x_cols = np.asarray(x_cols)
        p = self.robot.params.astype(np.result_type(x_cols.dtype, float))
        p[self.columns] = x_cols
        return p

    def x0(self) -> np.ndarray:
        """Starting values of the considered robot parameters (the nominal model)."""
        return self.robot.params[self.columns].copy()

    def _positions(self, params) -> np.ndarray:
        """(3, N) tool positions for real parameter values (the fast kernel)."""
        from dbbcal.kinematics.fk import positions_kernel

        model = self.robot if params is None else self.robot.with_params(params)
        return positions_kernel(model._segments, model.prismatic, self.q).T

    def _evaluate(self, x_cols, nuisance, want_jac: bool, subset=None):
        params = self._full_params(x_cols)
        cols = self.columns if subset is None else self.columns[np.asarray(subset, int)]
        nuisance = np.asarray(nuisance)
        complex_ = np.iscomplexobj(params) or np.iscomplexobj(nuisance)
        same = not complex_ and np.array_equal(params, self.robot.params)
        if want_jac or complex_:
            p, jac = position_jacobian(self.robot, self.q, params=None if same else params,
                                       columns=cols, validated=True)
        else:
            p = self._positions(None if same else params)
            jac = None
        dtype = np.result_type(p.dtype, nuisance.dtype)
        n_pose = p.shape[1]
        pred = np.empty(self.n_rows, dtype=dtype)
        # per pose: the direction the scalar kinds (dbb, axis) read along
        g = np.zeros((3, n_pose), dtype=dtype)
        scalar = np.zeros(n_pose, bool)
        d_l = nuisance[-1] if self.bar_offset else 0.0
        jn = np.zeros((self.n_rows, len(self.nuisance_names)), dtype=dtype) if want_jac else None
        for b, ps, rs, ns in zip(self.blocks, self._pose_slices, self._row_slices,
                                 self._nuis_slices, strict=True):
            pb = p[:, ps]
            if b.kind in ("xy", "xyz"):
                pred[rs] = pb[:_NCOMP[b.kind]].reshape(-1)
                continue
            scalar[ps] = True
            if b.kind == "dbb":
                d = pb - nuisance[ns][:, None]
                r = np.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
                pred[rs] = r - b.bar_length_mm - d_l
                e = d / r
                g[:, ps] = e
                if want_jac:
                    jn[rs, ns] = -e.T
                    if self.bar_offset:
                        jn[rs, -1] = -1.0
            else:  # axis
                pred[rs] = b.direction @ (pb - b.origin_mm[:, None]) + nuisance[ns][0]
                g[:, ps] = b.direction[:, None]
                if want_jac:
                    jn[rs, ns] = 1.0
        if not want_jac:
            return pred, None, None
        jk = np.empty((self.n_rows, cols.size), dtype=dtype)
        if np.any(scalar):
            proj = (g[:, None, :] * jac).sum(axis=0).T       # (N, P): g . dp/dparam
        for b, ps, rs in zip(self.blocks, self._pose_slices, self._row_slices, strict=True):
            if b.kind in ("xy", "xyz"):
                nc = _NCOMP[b.kind]
                jk[rs] = jac[:nc, :, ps].transpose(0, 2, 1).reshape(-1, cols.size)
            else:
                jk[rs] = proj[ps]
        w = self.weights[:, None]
        return pred, jk * w, jn * w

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
            if self.blocks[members[0]].kind != "dbb":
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
                           return_status: bool = False):
        """Best set-up parameters for fixed robot parameters (Gauss-Newton per set-up).

        Minimises each set-up's residual over its own nuisance parameters whose ``free``
        entry is True (others, and the shared bar offset, stay as given), with the
        positions of the robot ``x_cols`` held fixed, starting from ``nuisance``. Each step
        is the Newton step with the exact Hessian of the set-up's cost when that is
        positive definite, else the Gauss-Newton step, the least-squares solution of the
        set-up's nuisance Jacobian by SVD (a nearly dependent column, such as a centre
        height seen only through a slightly non-planar path, then gives the minimum-norm
        step rather than an overflow); a step is only taken if it lowers that set-up's
        residual norm: it is halved until it does (up to 40 times, then the other step).
        The fit is therefore monotone (to the rounding of the cost, where a predicted
        reduction is too small to be checked on it): no set-up ends with a larger residual
        than it started with. A set-up has converged when its residual
        is orthogonal to its nuisance columns to ``gtol`` (the cosine
        ``||U^T r|| / ||r||``, scale-free; 1e-10 is far above the rounding level of a few
        hundred readings, about 1e-14, and far below any reduction worth a step), when
        that gradient or the residual is at its rounding level, or when the step is below
        ``tol_mm`` (rounding of mm coordinates of size 1e3 is about 1e-13 mm); one that
        stops otherwise (``max_iter`` reached, or no step lowers a residual that is not
        stationary) is reported.

        Returns the new (K,) nuisance vector, and with ``return_status`` also the list of
        ``(set-up name, reason)`` for the set-ups that did not converge.
        """
        nu = np.array(nuisance, dtype=float)
        free = np.asarray(free, dtype=bool)
        p = self._positions(self._full_params(x_cols))
        d_l = nu[-1] if self.bar_offset else 0.0
        failed: list[tuple[str, str]] = []
        for k, (sname, ns, members) in enumerate(self._setups):
            idx = np.arange(ns.start, ns.stop)[free[ns]]
            if idx.size == 0:
                continue
            b = self.blocks[members[0]]
            rs = self.setup_rows(k)
            w = self.weights[rs]
            meas = self.measured[rs]
            pb = p[:, self.setup_poses(k)]
            if b.kind == "axis":                 # linear in its zero: one exact step
                nu[idx] = np.mean(meas - b.direction @ (pb - b.origin_mm[:, None]))
                continue
            local = idx - ns.start
            bar = np.concatenate([np.full(self.blocks[i].n_rows, self.blocks[i].bar_length_mm)
                                  for i in members])
            # rounding error of one residual: eps times the size of the reading's terms
            # (|meas| + L, weighted); of the residual norm: the norm of those
            rnd = np.finfo(float).eps * float(np.linalg.norm((np.abs(meas) + bar) * w))

            def resid(c, pb=pb, meas=meas, w=w, bar=bar):
                d = pb - c[:, None]
                r = np.sqrt(np.sum(d * d, axis=0))
                return (meas - (r - bar - d_l)) * w, d, r

            c = nu[ns].copy()
            res, d, r = resid(c)
            cost = float(res @ res)
            why = f"not converged in {max_iter} Gauss-Newton iterations"
            for _ in range(max_iter):
                jb = (-(d / r).T)[:, local] * w[:, None]      # d predicted / d c
                u, s, vt = np.linalg.svd(jb, full_matrices=False)
                g = u.T @ res
                # stationary: residual orthogonal to the columns (cosine gtol), or a
                # gradient U^T r at its own rounding level (||U^T dr|| <= ||dr|| ~ rnd;
                # 10 for margin), which includes a residual zero to rounding
                gg = float(g @ g)
                if np.sqrt(gg) <= gtol * np.sqrt(cost) or np.sqrt(gg) <= 10.0 * rnd:
                    why = ""
                    break
                keep = s > s[0] * local.size * np.finfo(float).eps
                gn = vt[keep].T @ (g[keep] / s[keep])
                # Newton step with the exact Hessian of the set-up's cost, in the basis V
                # of the Jacobian's SVD: diag(s^2) + V^T S V with the second-order term
                # S = -sum_i r_i w_i (I - e_i e_i^T) / ||p_i - c|| (the curvature of the
                # bar length). Gauss-Newton alone drops S and crawls where it dominates:
                # a centre height seen only at second order, where the residual, not the
                # Jacobian, carries the curvature. Used when positive definite.
                e = (d / r)[local]
                sm = -(((res * w / r) * (np.eye(local.size)[:, :, None]
                                         - e[:, None, :] * e[None, :, :])).sum(axis=2))
                hv = np.diag(s * s) + vt @ sm @ vt.T
                lam, ev = np.linalg.eigh(hv)
                trials = [gn]
                if lam[0] > lam[-1] * local.size * np.finfo(float).eps:
                    trials.insert(0, vt.T @ (ev @ ((ev.T @ (s * g)) / lam)))
                # a reduction the Gauss-Newton step predicts, ||U^T r||^2, below what the
                # cost can resolve (its rounding, 2 ||r|| rnd, times 10) cannot be checked
                # on the cost: then the full step is taken if the cost does not rise by
                # more than that rounding (the problem is linear to that precision)
                slack = 20.0 * np.sqrt(cost) * rnd
                for step_l in trials:
                    t = 1.0
                    for _h in range(41):
                        c_try = c.copy()
                        c_try[local] += t * step_l
                        res_t, d_t, r_t = resid(c_try)
                        cost_t = float(res_t @ res_t)
                        if cost_t < cost or (t == 1.0 and gg <= slack
                                             and cost_t <= cost + slack):
                            break
                        t *= 0.5
                    else:
                        continue
                    break
                else:
                    cosine = float(np.sqrt(gg / cost))
                    why = f"no step lowers the residual (cosine {cosine:.3g} > gtol {gtol:g})"
                    break
                c, res, d, r, cost = c_try, res_t, d_t, r_t, cost_t
                if np.abs(t * step_l).max() < tol_mm:
                    why = ""
                    break
            nu[ns] = c
            if why:
                failed.append((sname, why))
        return (nu, failed) if return_status else nu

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


def blocks_from_campaign(campaign, sigma_dbb_mm: float = 1.0, sigma_xy_mm: float = 1.0,
                         sigma_axis_mm: float = 1.0) -> list[ObservationBlock]:
    """Observation blocks of a (resolved) campaign: one per circle and per line.

    The kind of a circle follows from its data (see ``campaign.py``); ``sigma_*`` weight
    the kinds against each other when they are combined (mm per reading).
    """
    from dbbcal.metrology.circle_io import plane_axes

    camp = campaign.resolved()
    blocks = []
    for c in camp.circles:
        kind = c.kind
        if kind == "dbb":
            meas = c.data.deviation_mm
            sigma = sigma_dbb_mm
        else:
            meas = c.data.xyz_mm
            sigma = sigma_xy_mm
        # each circle's own bar (extension bars), else the campaign's
        blocks.append(ObservationBlock(kind=kind, name=c.name, q=c.joints_rad, measured=meas,
                                       centre_mm=c.centre_mm,
                                       bar_length_mm=c.length(camp.bar_length_mm),
                                       sigma_mm=sigma, plane_normal=plane_axes(c.plane)[2],
                                       setup=getattr(c, "setup", "") or c.name))
    for ln in camp.lines:
        blocks.append(ObservationBlock(kind="axis", name=ln.name, q=ln.joints_rad,
                                       measured=ln.data.measured_mm, origin_mm=ln.origin_mm,
                                       direction=ln.direction, sigma_mm=sigma_axis_mm))
    return blocks
