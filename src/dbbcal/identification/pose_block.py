"""The observation block of pose data: named tool points measured at static poses.

A :class:`PoseBlock` holds the rows of one pose set measured from one station. Each sample
is one tool point (its index ``point_index`` into ``point_names``); the observation model
computes the point's position ``p`` in the base frame (the robot's tool frame, its
``[tool]`` held, applied to the point's nominal value plus its fitted offset:
:class:`~dbbcal.identification.tool_points.ToolPointOffsets`). The reading is

* ``frame = "base"``: ``y = p`` (no nuisance: the absolute placement of the robot is what
  the data determine);
* ``frame = "instrument"``: ``y = T_s p`` with the station's placement
  ``T_s = Trans(tx, ty, tz) Rz(rz) Ry(ry) Rx(rx) R0`` (instrument <- base), six nuisance
  parameters ``SETUP:tx .. SETUP:rz`` (mm, rad) shared by the rows of the station; ``R0``
  (3, 3) is the rotation of the rigid fit of the nominal model (:func:`kabsch`), so the
  angles stay small and the Euler angles far from their singularity wherever the
  instrument stands.

Rows are component-major (the x of every sample, then y, then z), as the position blocks'.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from dbbcal.errors import InputError
from dbbcal.identification.observation_block import ObservationBlock
from dbbcal.kinematics.chain import workspace
from dbbcal.kinematics.fk import positions_kernel
from dbbcal.kinematics.transforms import rot

__all__ = ["STATION_PARAMS", "PoseBlock", "kabsch", "moved_points", "pose_blocks",
           "sample_points", "station_matrix", "station_placements"]

STATION_PARAMS = ("tx", "ty", "tz", "rx", "ry", "rz")
"""The station's nuisance parameters: translation (mm), then roll, pitch, yaw (rad)."""


def kabsch(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation ``R`` (3, 3) and translation ``t`` (3,) minimising ``sum ||R a_i + t - b_i||^2``
    over the rows of ``a``, ``b`` (N, 3) (Kabsch's SVD solution, a proper rotation)."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.diag([1.0, 1.0, np.sign(np.linalg.det(vt.T @ u.T)) or 1.0])
    r = vt.T @ d @ u.T
    return r, cb - r @ ca


def station_matrix(nu: np.ndarray, r0: np.ndarray) -> np.ndarray:
    """(4, 4) instrument <- base of the station values ``nu`` (6,) and base rotation ``r0``."""
    out = np.eye(4, dtype=np.result_type(nu, float))
    out[:3, :3] = (rot(2, nu[5]) @ rot(1, nu[4]) @ rot(0, nu[3]))[:3, :3] @ r0
    out[:3, 3] = nu[:3]
    return out


@dataclass(eq=False)
class PoseBlock(ObservationBlock):
    """``pose``: measured positions of named tool points (``measured`` (N, 3) mm).

    ``point_index`` (N,) index of each sample's point in ``point_names``, ``points_mm``
    (K, 3) their nominal values in the tool frame (mm; the observation model adds the
    fitted offsets); ``pose_ids``
    (N,) the pose of each sample (the folds of cross-validation keep a pose together);
    ``frame`` ``"base"`` or ``"instrument"``; ``setup`` the station (its placement is the
    nuisance, ``frame = "instrument"`` only); ``r0`` (3, 3) and ``t0`` (3,) the starting
    placement (the rigid fit of the nominal model; identity in the base frame);
    ``instrument`` the kind; ``noise_mm`` its noise, 1 sigma per axis (the floor of the
    noise the standard errors use; default ``sigma_mm``); ``sigma_mm`` the residual weight
    (the noise, or in a mixed campaign the noise measured on the data); ``time_s``,
    ``payload_kg`` (N,)
    or None; ``pose_set`` and ``station`` the names of the set and the station ("" in the
    base frame).
    """

    kind: ClassVar[str] = "pose"
    n_comp: ClassVar[int] = 3

    name: str
    q: np.ndarray
    measured: np.ndarray
    point_index: np.ndarray | None = None
    point_names: tuple[str, ...] = ()
    points_mm: np.ndarray | None = None
    pose_ids: tuple[str, ...] = ()
    frame: str = "base"
    instrument: str = ""
    noise_mm: float | None = None
    sigma_mm: float = 1.0
    setup: str = ""
    r0: np.ndarray | None = None
    t0: np.ndarray | None = None
    time_s: np.ndarray | None = None
    payload_kg: np.ndarray | None = None
    pose_set: str = ""
    station: str = ""

    def __post_init__(self) -> None:
        if not self.setup:
            self.setup = self.name
        self._check()
        n = self.n_samples
        self.point_index = np.asarray(self.point_index, dtype=int).reshape(-1)
        if self.point_index.shape != (n,) or (n and not (
                0 <= self.point_index.min() and self.point_index.max() < len(self.point_names))):
            raise InputError(f"set-up {self.name!r}: every sample needs the index of its "
                             f"tool point among {len(self.point_names)} names.")
        k = len(self.point_names)
        self.points_mm = np.zeros((k, 3)) if self.points_mm is None else np.asarray(
            self.points_mm, dtype=float).reshape(k, 3)
        self.pose_ids = tuple(self.pose_ids) if len(self.pose_ids) else tuple(
            str(i) for i in range(n))
        if len(self.pose_ids) != n:
            raise InputError(f"set-up {self.name!r}: {len(self.pose_ids)} pose ids for {n} "
                             "samples.")
        if self.frame not in ("base", "instrument"):
            raise InputError(f"set-up {self.name!r}: frame {self.frame!r} is not 'base' or "
                             "'instrument'.")
        self.r0 = np.eye(3) if self.r0 is None else np.asarray(self.r0, float).reshape(3, 3)
        self.t0 = np.zeros(3) if self.t0 is None else np.asarray(self.t0, float).reshape(3)

    @property
    def noise_floor_mm(self) -> float:
        """The floor of this block's noise estimate: its instrument's noise, mm."""
        return float(self.sigma_mm if self.noise_mm is None else self.noise_mm)

    @property
    def placed(self) -> bool:
        """True when the station's placement is fitted (``frame = "instrument"``)."""
        return self.frame == "instrument"

    def nuisance_names(self) -> list[str]:
        return [f"{self.setup}:{c}" for c in STATION_PARAMS] if self.placed else []

    def nuisance_start(self) -> np.ndarray:
        return np.concatenate([self.t0, np.zeros(3)]) if self.placed else np.zeros(0)

    def measured_rows(self) -> np.ndarray:
        return self.measured.T.reshape(-1)

    def _rotations(self, nu):
        """The station's rotation ``R = Rz Ry Rx R0`` and its three derivatives."""
        rx, ry, rz = (rot(i, nu[3 + i])[:3, :3] for i in range(3))
        d = [np.array([[0, 0, 0], [0, 0, -1], [0, 1, 0]]),     # d Rx / d a = Rx [x]
             np.array([[0, 0, 1], [0, 0, 0], [-1, 0, 0]]),
             np.array([[0, -1, 0], [1, 0, 0], [0, 0, 0]])]
        r = rz @ ry @ rx @ self.r0
        drs = (rz @ ry @ rx @ d[0] @ self.r0, rz @ ry @ d[1] @ rx @ self.r0,
               rz @ d[2] @ ry @ rx @ self.r0)
        return r, drs

    def predict(self, p, nu, d_l):
        """Placed: ``g`` is ``(R, d y / d nu)``: the station's rotation and its nuisance
        rows (3N, 6) at this point; in the base frame None."""
        if not self.placed:
            return p.reshape(-1), None
        y, r, jn = self.predict_with_nuisance_jac(p, nu)
        return y, (r, jn)

    def kinematic_rows(self, jac, g) -> np.ndarray:
        if g is not None:                                  # the station's rotation
            jac = np.einsum("ij,jkn->ikn", g[0], jac)
        return jac.transpose(0, 2, 1).reshape(-1, jac.shape[1])

    def nuisance_rows(self, g) -> np.ndarray:
        if g is None:
            return np.zeros((self.n_rows, 0))
        return g[1]

    def moved_station(self, nu: np.ndarray, r: np.ndarray, t: np.ndarray) -> np.ndarray:
        """The station values after the cell moved rigidly by ``p -> r p + t`` (the robot's
        base frame composed with it): ``T_s g^-1``, so every reading is unchanged."""
        ts = station_matrix(np.asarray(nu, float), self.r0)
        g_inv = np.eye(4)
        g_inv[:3, :3] = r.T
        g_inv[:3, 3] = -r.T @ t
        tn = ts @ g_inv
        return np.concatenate([tn[:3, 3], _rpy(tn[:3, :3] @ self.r0.T)])

    def predict_with_nuisance_jac(self, p, nu):
        """:meth:`predict` and d y / d nu (3N, 6), rows component-major."""
        r, drs = self._rotations(nu)
        y = r @ p + nu[:3, None]
        n = p.shape[1]
        jn = np.zeros((3, n, 6), dtype=np.result_type(p, nu))
        for i in range(3):
            jn[i, :, i] = 1.0
        for k, dr in enumerate(drs):
            jn[:, :, 3 + k] = (dr @ p)
        return y.reshape(-1), r, jn.reshape(3 * n, 6)

    def fit_station(self, p: np.ndarray, nu: np.ndarray, free: np.ndarray,
                    samples: np.ndarray | None = None, max_iter: int = 20) -> np.ndarray:
        """The station values minimising the residual of ``samples`` (default all) for the
        fixed positions ``p`` (3, N) mm, starting from ``nu`` (6,); only the ``free``
        components change. All free: the rigid fit in closed form (:func:`kabsch`); else
        Gauss-Newton on the free ones, each step taken only if it lowers the residual."""
        nu = np.array(nu, dtype=float)
        if not self.placed or not np.any(free):
            return nu
        sel = np.arange(self.n_samples) if samples is None else np.asarray(samples)
        if sel.size == 0:
            return nu
        pm, ym = p[:, sel], self.measured[sel].T
        if np.all(free) and sel.size >= 3:
            r, t = kabsch(pm.T, ym.T)
            ang = _rpy(r @ self.r0.T)
            return np.concatenate([t, ang])
        free = np.asarray(free, bool)
        cost = _cost(self, pm, ym, nu)
        for _ in range(max_iter):
            y, _, jn = self.predict_with_nuisance_jac(pm, nu)
            res = ym.reshape(-1) - y
            step = np.linalg.lstsq(jn[:, free], res, rcond=None)[0]
            trial = nu.copy()
            trial[free] += step
            c = _cost(self, pm, ym, trial)
            if not c < cost:
                break
            nu, cost = trial, c
            if np.abs(step).max() < 1e-13:
                break
        return nu


def _cost(b: PoseBlock, pm, ym, nu) -> float:
    y = b.predict_with_nuisance_jac(pm, nu)[0]
    e = ym.reshape(-1) - y
    return float(e @ e)


def _rpy(r: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) of ``r = Rz(yaw) Ry(pitch) Rx(roll)``, rad."""
    pitch = np.arcsin(np.clip(-r[2, 0], -1.0, 1.0))
    return np.array([np.arctan2(r[2, 1], r[2, 2]), pitch, np.arctan2(r[1, 0], r[0, 0])])


def pose_blocks(campaign, sigma_mm: dict | None = None) -> list[PoseBlock]:
    """The pose blocks of a campaign's pose sets: one per set and station (a set in the
    base frame is one block). A station's starting placement is the rigid fit of the
    nominal model's points to its readings (:func:`kabsch`). ``sigma_mm`` ({set: mm}):
    the weights of the sets (default each set's noise)."""
    sigma_mm = sigma_mm or {}

    robot = campaign.robot
    names = tuple(campaign.tool_points)
    nominal = np.array([np.asarray(campaign.tool_points[n], float) for n in names])
    out = []
    for s in campaign.poses:
        stations = s.station_names() if s.frame == "instrument" else [""]
        for st in stations:
            rows = (np.arange(s.n_samples) if not st else
                    np.flatnonzero(np.array(s.stations) == st))
            idx = np.array([names.index(p) for p in np.array(s.points)[rows]], dtype=int)
            q = s.joints_rad[rows]
            setup = f"{s.name}:{st}" if st else s.name
            r0, t0 = np.eye(3), np.zeros(3)
            if s.frame == "instrument":
                p = positions_kernel(workspace(robot).segments, robot.prismatic, q,
                                     points=nominal[idx])
                if rows.size >= 3:
                    r0, t0 = kabsch(p, s.xyz_mm[rows])
            out.append(PoseBlock(
                name=setup, q=q, measured=s.xyz_mm[rows], point_index=idx, point_names=names,
                points_mm=nominal, pose_ids=tuple(f"{s.name}:{p}" for p in
                                                  np.array(s.poses)[rows]),
                frame=s.frame, instrument=s.instrument, noise_mm=s.noise_mm,
                sigma_mm=float(sigma_mm.get(s.name, s.noise_mm)), setup=setup,
                pose_set=s.name, station=st,
                r0=r0, t0=t0, time_s=None if s.time_s is None else s.time_s[rows],
                payload_kg=None if s.payload_kg is None else s.payload_kg[rows]))
    return out


def sample_points(blocks, pose_slices, n_samples: int) -> np.ndarray | None:
    """(N, 3) the nominal point in the tool frame of every sample of the stacked ``blocks``
    (mm): a pose block's tool points, zeros (the tool point itself) elsewhere; None
    without pose data."""
    if not any(getattr(b, "points_mm", None) is not None for b in blocks):
        return None
    out = np.zeros((n_samples, 3))
    for b, ps in zip(blocks, pose_slices, strict=True):
        pts = getattr(b, "points_mm", None)
        if pts is not None:
            out[ps] = pts[b.point_index]
    out.setflags(write=False)
    return out


def moved_points(base: np.ndarray | None, extensions, ext_slices, x_cols) -> np.ndarray | None:
    """(N, 3) every sample's point in the tool frame (mm) at the considered-parameter
    values ``x_cols``: the nominal points ``base`` (:func:`sample_points`) plus the offsets
    of the extensions that move them (their ``point_offsets``); None for None."""
    if base is None:
        return None
    pts = base
    x_cols = np.asarray(x_cols)
    for e, s in zip(extensions, ext_slices, strict=True):
        off = getattr(e, "point_offsets", None)
        if off is not None:
            pts = pts + off(x_cols[s])
    return pts


def station_placements(names, values) -> dict[str, np.ndarray]:
    """``{station set-up: (6,) placement tx, ty, tz (mm), rx, ry, rz (rad)}`` from nuisance
    names ``SET:STATION:tx`` ... and their values (stations with all six only)."""
    stations: dict[str, dict[str, float]] = {}
    for n, v in zip(names, values, strict=True):
        name, _, comp = n.rpartition(":")
        if comp in STATION_PARAMS:
            stations.setdefault(name, {})[comp] = float(v)
    return {name: np.array([c[k] for k in STATION_PARAMS]) for name, c in stations.items()
            if len(c) == len(STATION_PARAMS)}
