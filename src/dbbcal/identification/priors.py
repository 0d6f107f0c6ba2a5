"""Manufacturing-tolerance priors: MAP / Tikhonov for the default fit.

A priors file (TOML, docs/formats.md "Priors") gives, per parameter, the standard
deviation ``sigma`` of its deviation from the nominal value (mm for lengths, deg for
angles) and optionally the expected deviation ``delta`` (the prior mean minus the
nominal, default 0); ``[default]`` gives the sigma of every other length and angle::

    [default]
    length_sigma_mm = 0.5
    angle_sigma_deg = 0.05
    [param.d3]
    sigma = 0.2
    delta = 0.05

How the default rule uses it (docs/method.md, "Priors"): with ``Sigma`` the prior
standard deviations (mm, rad), ``mu`` the prior means and ``s`` the reading noise the data
show (the readings-weighted RMS of every set-up's effective noise), the fitted model adds
the whitened prior rows ``s Sigma^-1 (mu - x)`` to the residual (the MAP estimate for
Gaussian readings of noise ``s`` and a Gaussian prior; the solve stays QR/SVD-based,
no normal equations), and the part of the parameters the fitted combinations leave free
is chosen by the **prior-weighted norm** ``||Sigma^-1 (x - mu)||`` instead of the
L_c-scaled norm. The standard errors combine the data covariance of the fitted
combinations with the prior's information.
"""

from __future__ import annotations

import difflib
import math
import os
from dataclasses import dataclass, field

import numpy as np

from dbbcal.errors import InputError
from dbbcal.fileio import check_keys, read_toml

__all__ = ["PriorRows", "Priors", "posterior_covariance", "prior_basis", "prior_noise_mm",
           "read_priors"]

_TOP = ("default", "param")
_DEFAULT = ("length_sigma_mm", "angle_sigma_deg")
_PARAM = ("sigma", "delta")


MAX_PRIOR = 1000.0
"""Largest sigma or |delta| of a prior, mm or deg: manufacturing tolerances are tenths of
a millimetre and hundredths of a degree; a larger value is a unit mistake."""


def _number(v, where: str, positive: bool) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or (
            positive and not v > 0):
        raise InputError(f"{where} must be a {'positive' if positive else 'finite'} number; "
                         f"got {v!r}.")
    if abs(v) > MAX_PRIOR:
        raise InputError(f"{where}: {v:g} is beyond the plausible range +-{MAX_PRIOR:g} (mm "
                         "for lengths, deg for angles); check the units.")
    return float(v)


def _keys(table, allowed, where: str) -> None:
    if not isinstance(table, dict):
        raise InputError(f"{where} must be a table; got {table!r}.")
    check_keys(table, allowed, where)


@dataclass(frozen=True)
class Priors:
    """A priors file, read (units of the file: mm and deg).

    Attributes
    ----------
    source:
        The file (for messages and results.json).
    params:
        ``{parameter name: (sigma, delta)}`` as written (mm or deg).
    length_sigma_mm, angle_sigma_deg:
        The ``[default]`` sigmas (None where not given).
    """

    source: str
    params: dict = field(default_factory=dict)
    length_sigma_mm: float | None = None
    angle_sigma_deg: float | None = None

    def for_model(self, robot, names) -> tuple[np.ndarray, np.ndarray]:
        """``(sigma (P,), delta (P,))`` in mm and rad for the parameters ``names`` of
        ``robot``. Raises InputError naming the file and the key when a name is not a
        parameter of the robot or a considered parameter has no sigma."""
        for n in self.params:
            if n not in robot.param_index:
                close = difflib.get_close_matches(n, robot.param_names, n=1, cutoff=0.5)
                hint = f" Did you mean {close[0]!r}?" if close else ""
                raise InputError(f"{self.source}: [param.{n}]: {robot.name} has no parameter "
                                 f"{n!r}.{hint} Parameters: {', '.join(robot.param_names)}.")
        sigma = np.empty(len(names))
        delta = np.zeros(len(names))
        for i, n in enumerate(names):
            if n not in robot.param_index:     # an extension's parameter: no prior
                sigma[i] = np.inf
                continue
            is_len = bool(robot.is_length[robot.param_index[n]])
            f = 1.0 if is_len else math.pi / 180.0
            if n in self.params:
                s, d = self.params[n]
            else:
                s = self.length_sigma_mm if is_len else self.angle_sigma_deg
                d = 0.0
                if s is None:
                    key = "length_sigma_mm" if is_len else "angle_sigma_deg"
                    raise InputError(
                        f"{self.source}: no sigma for parameter {n!r}: add [param.{n}] "
                        f"sigma = ... ({'mm' if is_len else 'deg'}) or [default] {key} = ...")
            sigma[i], delta[i] = s * f, d * f
        return sigma, delta

    def to_json_dict(self) -> dict:
        return {"source": self.source,
                "default": {"length_sigma_mm": self.length_sigma_mm,
                            "angle_sigma_deg": self.angle_sigma_deg},
                "params": {n: {"sigma": s, "delta": d} for n, (s, d) in self.params.items()},
                "units": "mm for lengths, deg for angles; delta = prior mean - nominal"}


def read_priors(path: str | os.PathLike) -> Priors:
    """Read a priors TOML (module docstring). Raises InputError naming the file and the
    key for anything that does not follow the format."""
    src = str(path)
    doc = read_toml(path, "priors file")
    _keys(doc, _TOP, src)
    dflt = doc.get("default", {})
    _keys(dflt, _DEFAULT, f"{src}: [default]")
    ls = dflt.get("length_sigma_mm")
    as_ = dflt.get("angle_sigma_deg")
    ls = None if ls is None else _number(ls, f"{src}: [default] length_sigma_mm", True)
    as_ = None if as_ is None else _number(as_, f"{src}: [default] angle_sigma_deg", True)
    params = {}
    table = doc.get("param", {})
    _keys(table, list(table) if isinstance(table, dict) else [], f"{src}: [param]")
    for name, t in table.items():
        where = f"{src}: [param.{name}]"
        _keys(t, _PARAM, where)
        if "sigma" not in t:
            raise InputError(f"{where}: missing key 'sigma'; add e.g. sigma = 0.1 (mm for "
                             "lengths, deg for angles).")
        params[name] = (_number(t["sigma"], f"{where} sigma", True),
                        _number(t.get("delta", 0.0), f"{where} delta", False))
    if not params and ls is None and as_ is None:
        raise InputError(f"{src}: no priors: give [default] length_sigma_mm / "
                         "angle_sigma_deg or [param.NAME] sigma = ... tables.")
    return Priors(source=src, params=params, length_sigma_mm=ls, angle_sigma_deg=as_)


@dataclass(frozen=True)
class PriorRows:
    """The prior of one fit, in the library's units.

    ``x(z) = x0 + offset + basis z`` is the parameter vector of the fitted variables
    ``z``; the prior rows are ``noise_mm * (mu - x(z)) / sigma`` (whitened, P rows).
    """

    sigma: np.ndarray
    mu: np.ndarray
    noise_mm: float
    offset: np.ndarray

    def residual(self, x: np.ndarray) -> np.ndarray:
        """(P,) prior rows at parameters ``x``."""
        return self.noise_mm * (self.mu - x) / self.sigma

    def jacobian(self, basis: np.ndarray) -> np.ndarray:
        """(P, k) d(prior rows)/dz."""
        return -self.noise_mm * basis / self.sigma[:, None]


def prior_basis(v_k: np.ndarray, scale: np.ndarray, sigma: np.ndarray, x0: np.ndarray,
                mu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The fitted model's map with the free part fixed by the prior-weighted norm.

    The k fitted combinations fix ``M^T (x - x0) = z`` with ``M = D^-1 V_k`` (``D`` the
    column ``scale``); among the ``x`` that satisfy it, the one closest to the prior mean
    in ``||Sigma^-1 (x - mu)||`` is ``x0 + c + B z`` with ``B = Sigma^2 M (M^T Sigma^2
    M)^-1`` and ``c = (I - B M^T)(mu - x0)``, computed from the QR factors of
    ``Sigma M`` (no normal equations). Returns ``(B (P, k), c (P,))``.
    """
    m = v_k / scale[:, None]
    k = m.shape[1]
    if k == 0:
        return np.zeros((v_k.shape[0], 0)), mu - x0
    q, r = np.linalg.qr(sigma[:, None] * m)
    # B = Sigma Q R^-T: then M^T B = R^T Q^T Q R^-T = I
    b = sigma[:, None] * (q @ np.linalg.inv(r).T)
    c = (mu - x0) - b @ (m.T @ (mu - x0))
    return b, c


def prior_noise_mm(obs, noise) -> float:
    """The reading noise ``s`` that weights the prior rows against the readings: the
    readings-weighted RMS of every set-up's effective noise
    (:class:`~dbbcal.identification.noise.SetupNoise` ``sigma_eff``, mm), times the rows'
    weight (1/sigma_mm of the blocks, 1 by default)."""
    w = {b.setup: 1.0 / b.sigma_mm for b in obs.blocks}
    num = sum(n.n * (n.sigma_eff * w.get(n.name, 1.0)) ** 2 for n in noise)
    den = sum(n.n for n in noise)
    return float(np.sqrt(num / den)) if den else 0.0


def posterior_covariance(c_data: np.ndarray, rows: PriorRows, basis: np.ndarray) -> np.ndarray:
    """Covariance of the fitted variables with the prior's information added:
    ``(C^-1 + F^T F)^-1`` with ``F = Sigma^-1 B``, computed as ``(L R^-1)(L R^-1)^T``
    from ``C = L L^T`` (eigendecomposition, C may be singular) and the QR factor ``R`` of
    ``[I; F L]`` (no normal equations)."""
    k = c_data.shape[0]
    if k == 0:
        return c_data
    e, u = np.linalg.eigh(0.5 * (c_data + c_data.T))
    ell = u * np.sqrt(np.clip(e, 0.0, None))
    f = basis / rows.sigma[:, None]
    _, r = np.linalg.qr(np.vstack([np.eye(k), f @ ell]))
    g = np.linalg.solve(r.T, ell.T).T            # L R^-1
    return g @ g.T
