"""Predicted figures after compensation, with their uncertainty.

A calibrated model predicts what a re-measurement with compensated commands will read:
the readings of the measurement *before*, minus what the model explains of them (the
residual of the before-readings under the calibrated model, with the item's own set-up
re-fitted: a circle's centre ball in its plane, a line's zero). For a circle that is
``bar length + residual`` (position data: ``commanded point + residual``), for an
interferometer line the deviations ``residual``; for an ISO 9283 pose the barycentre of
the attained positions before minus the calibrated model's position of the joints run
(what compensation cannot change). The figures of that prediction (RE, G; a line's range
and std; a pose's AP) are the predicted figures.

Their uncertainty has two parts, added in quadrature:

* **parameters**: the covariance of the identified parameter changes (results.json
  ``params[].std`` and ``correlation``: for the default rule the set-up-clustered
  covariance of the fitted combinations, so it covers what the model cannot explain from
  set-up to set-up), propagated to first order: for each eigendirection ``d_j`` of that
  covariance (scaled by the square root of its eigenvalue) the figure is evaluated with
  the prediction moved by ``-J d_j`` and ``+J d_j`` (``J`` the item's reading Jacobian
  with its set-up's columns projected out); the parameter part is
  ``sqrt(sum_j ((f(+) - f(-)) / 2)^2)``;
* **readings**: the figure's scatter under the reading noise of the item, ``sigma`` from
  the residual itself (successive differences, ``std(diff(e)) / sqrt 2``: an upper bound of
  the noise, as :mod:`dbbcal.identification.uncertainty` says; a line's from the scatter
  between its runs), by :data:`NOISE_DRAWS` seeded draws of white noise added to the
  prediction, times sqrt 2 (the before-measurement's noise is in the prediction, the
  after-measurement's is new); with 48 draws that part is known to about 10 %. A pose's
  is the scatter of the barycentre (its cycles' covariance, before and after).

The sum is floored at :data:`PREDICTION_FLOOR_MM`. A calibration that states no finite
standard errors (e.g. one set-up, whose set-up-clustered covariance is undefined) gives a
prediction whose uncertainty is unknown (NaN, null in JSON), judged ``uncertainty
unknown``. What the uncertainty does not cover:
what the data never determined (for a ball bar the rigid placement of the cell, which a
pose's AP includes), and changes of the cell between the two measurements (temperature,
a centre ball placed anew).

The verdict of an item (:func:`judge_prediction`): the measured figure lies within 2
standard uncertainties of the prediction (``as predicted``), above (``did not
deliver``) or below (``better than predicted``); ``uncertainty unknown`` when the
prediction has no finite uncertainty.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.noise import BAR_SPEC_CONSTANT_MM
from dbbcal.identification.observations import ObservationModel
from dbbcal.metrology.circle import lsc
from dbbcal.metrology.circle_io import plane_axes
from dbbcal.metrology.interferometer import PositioningData, paper_range_std
from dbbcal.workflow.outcomes import after_profile

__all__ = [
    "NOISE_DRAWS",
    "PREDICTION_FLOOR_MM",
    "FigurePrediction",
    "ParameterCovariance",
    "judge_prediction",
    "pose_predictions",
    "predicted_figures",
]

NOISE_DRAWS = 48
"""Seeded draws of reading noise per item (the std of a figure over 48 draws is known to
about 1 / sqrt(2 * 47) = 10 %)."""
PREDICTION_FLOOR_MM = BAR_SPEC_CONSTANT_MM
"""The smallest prediction uncertainty stated: the constant part of the bar's accuracy
(0.7 um), below which no reading of the cell is known."""
WITHIN = 2.0
"""A measured figure within this many standard uncertainties of the prediction is "as
predicted" (about 95 % of the outcomes of a correct prediction)."""


@dataclass(frozen=True)
class FigurePrediction:
    """A predicted figure (mm) and its standard uncertainty: ``std_mm`` the total,
    ``parameter_std_mm`` and ``noise_std_mm`` its parts, ``source`` what the prediction
    is (``"predicted, held out"``, ``"predicted from the before-measurement"``)."""

    value_mm: float
    std_mm: float
    parameter_std_mm: float
    noise_std_mm: float
    source: str = ""

    def __repr__(self) -> str:
        return (f"FigurePrediction({1e3 * self.value_mm:.2f} +- {1e3 * self.std_mm:.2f} um, "
                f"{self.source})")

    def to_json_dict(self) -> dict:
        return {"value_mm": self.value_mm, "std_mm": self.std_mm,
                "parameter_std_mm": self.parameter_std_mm, "noise_std_mm": self.noise_std_mm,
                "source": self.source}

    @classmethod
    def from_json_dict(cls, d: dict) -> FigurePrediction:
        """From :meth:`to_json_dict` (a null uncertainty, unknown, becomes NaN)."""
        def num(v, default: float = float("nan")) -> float:
            return default if v is None else float(v)

        std = num(d.get("std_mm"))
        return cls(float(d["value_mm"]), std, num(d.get("parameter_std_mm"), std),
                   num(d.get("noise_std_mm"), 0.0), str(d.get("source", "")))


@dataclass(frozen=True)
class ParameterCovariance:
    """The covariance (P, P) of the identified parameter changes over ``names`` (mm, rad)."""

    names: tuple[str, ...]
    cov: np.ndarray

    def __repr__(self) -> str:
        return f"ParameterCovariance({len(self.names)} parameters)"

    @classmethod
    def from_result(cls, result) -> ParameterCovariance:
        """From a :class:`~dbbcal.identification.identify.CalibrationResult`."""
        idx = [result.param_names.index(n) for n in result.correlation_names]
        std = np.asarray(result.std, float)[idx]
        corr = np.asarray(result.correlation, float).reshape(len(idx), len(idx))
        with np.errstate(invalid="ignore", over="ignore"):
            return cls(tuple(result.correlation_names), corr * np.outer(std, std))

    @classmethod
    def from_results_json(cls, res: dict) -> ParameterCovariance:
        """From a calibration's results.json (``params[].std`` and ``correlation``)."""
        names = list((res.get("correlation") or {}).get("names") or [])
        if not names:
            return cls((), np.zeros((0, 0)))
        std = np.array([np.nan if res["params"].get(n, {}).get("std") is None
                        else res["params"][n]["std"] for n in names], float)
        corr = np.array([[np.nan if v is None else v for v in row]
                         for row in res["correlation"]["matrix"]], float)
        with np.errstate(invalid="ignore", over="ignore"):
            return cls(tuple(names), corr * np.outer(std, std))

    @property
    def finite(self) -> bool:
        """Every entry is finite (a covariance with an infinite or undefined standard error
        cannot be propagated: the prediction's uncertainty is then unknown)."""
        return bool(np.isfinite(self.cov).all())

    def directions(self, param_names: list[str]) -> np.ndarray:
        """(P_all, r) parameter changes of one standard deviation along each
        eigendirection of the covariance, in the order of ``param_names``; none (r = 0)
        when the covariance is empty or not :attr:`finite`."""
        if not self.names or not self.finite:
            return np.zeros((len(param_names), 0))
        w, v = np.linalg.eigh(0.5 * (self.cov + self.cov.T))
        keep = w > max(float(w.max()), 0.0) * 1e-12
        d = v[:, keep] * np.sqrt(w[keep])
        out = np.zeros((len(param_names), d.shape[1]))
        pos = {n: i for i, n in enumerate(param_names)}
        for i, n in enumerate(self.names):
            if n in pos:
                out[pos[n]] = d[i]
        return out


def _total(param: float, noise: float, value: float, source: str, *,
           known: bool = True) -> FigurePrediction:
    """The prediction with its total uncertainty (NaN when the parameter part is not
    ``known``)."""
    if not known:
        param = float("nan")
    std = float(np.hypot(param, noise))
    std = max(std, PREDICTION_FLOOR_MM) if np.isfinite(std) else float("nan")
    return FigurePrediction(float(value), std, float(param), float(noise), source)


def _noise_sigma(e: np.ndarray) -> float:
    return float(np.std(np.diff(e)) / np.sqrt(2.0)) if e.size > 2 else 0.0


def _figure_std(figs, profile: np.ndarray, deltas: np.ndarray, sigma: float, seed_name: str,
                values: dict[str, float] | None = None
                ) -> tuple[dict[str, float], dict[str, float], dict[str, float]]:
    """Values, parameter parts and noise parts of the figures ``figs`` ({name: (f, fb)}:
    ``f(e)`` the figure of a prediction from the residual ``e`` (n,), ``fb(E)`` the same
    for a batch (k, n), first order in the deviation from ``profile`` where ``f`` is
    not linear) at ``profile`` with the parameter perturbations ``deltas`` (n, r) and
    reading noise ``sigma``; ``values`` the figures ``f(profile)`` when the caller has
    them."""
    if values is None:
        values = {k: float(f(profile)) for k, (f, _) in figs.items()}
    r = deltas.shape[1]
    batch = np.vstack([profile + deltas.T, profile - deltas.T]) if r else None
    noise_batch = None
    if sigma > 0:
        rng = np.random.default_rng(zlib.crc32(seed_name.encode()))
        noise_batch = profile + rng.normal(scale=sigma, size=(NOISE_DRAWS, profile.size))
    par, noise = {}, {}
    for k, (_, fb) in figs.items():
        if r:
            v = fb(batch)
            par[k] = float(np.sqrt(np.sum(((v[:r] - v[r:]) / 2.0) ** 2)))
        else:
            par[k] = 0.0
        noise[k] = (float(np.sqrt(2.0) * np.std(fb(noise_batch), ddof=1))
                    if noise_batch is not None else 0.0)
    return values, par, noise


def _known_values(known: tuple | None, t: np.ndarray, radius: np.ndarray
                  ) -> dict[str, float] | None:
    """``{"re", "G"}`` of a circle's predicted profile ``radius`` at angles ``t`` from
    ``known`` (angle, radius, RE, G), when those are the same values to the bit."""
    if known is None:
        return None
    angle, r, re, g = known
    if not (_same_bits(angle, t) and _same_bits(r, radius)):
        return None
    return {"re": float(re), "G": float(g)}


def _same_bits(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _kept_for_batches(f):
    """``f`` of a batch (k, n) remembered for the last two batches it was given (by
    identity): :func:`_figure_std` hands each batch to every figure, and the figures of a
    circle share its profiles (what ``f`` gives is not written to)."""
    kept: list[tuple[np.ndarray, np.ndarray]] = []

    def g(ee):
        for x, v in kept:
            if x is ee:
                return v
        v = f(ee)
        kept.append((ee, v))
        del kept[:-2]
        return v

    return g


def _lsc_roundness_batch(t: np.ndarray):
    """ISO 230-4 G of profiles ``R`` (k, n) about their least-squares centres, to first
    order in the centre offset (the limacon fit: the radial deviation minus its best
    ``c0 + a cos t + b sin t``; exact to (offset / radius)^2, below a nanometre for the
    tenths of a millimetre of a calibration's changes on a 100 mm bar)."""
    a = np.stack([np.ones_like(t), np.cos(t), np.sin(t)], axis=1)
    q, _ = np.linalg.qr(a)

    def g(rr: np.ndarray) -> np.ndarray:
        res = rr - (rr @ q) @ q.T
        return res.max(axis=1) - res.min(axis=1)

    return g


def _item_model(campaign, model):
    """The observation model of ``campaign`` (resolved) over every robot parameter, its
    set-ups fitted with ``model`` held: (obs, x, nuisance, residual mm, J_proj mm/unit)."""
    nominal = campaign.robot
    obs = ObservationModel(nominal, blocks_from_campaign(campaign),
                           columns=np.arange(len(nominal.params)))
    x = np.asarray(model.params, float)
    free = ~obs.plane_normal_nuisance()
    if obs.bar_offset:
        free[-1] = False
    nu = obs.fit_local_nuisance(x, obs.nuisance0, free)
    r = (obs.measured - obs.predict(x, nu))
    _, jk, jn = obs.jacobians(x, nu)
    jk = np.array(jk)             # the full-rate path hands back its kept, read-only copy
    groups, _ = obs.nuisance_groups()
    for rows, cols in groups:
        c = cols[free[cols]]
        if c.size:
            q, _ = np.linalg.qr(jn[rows][:, c])
            jk[rows] -= q @ (q.T @ jk[rows])
    jk /= obs.weights[:, None]
    return obs, r, jk


def predicted_figures(campaign, model, covariance: ParameterCovariance, *,
                      residuals: dict[str, np.ndarray] | None = None,
                      sources: dict[str, str] | None = None,
                      known: dict[str, tuple] | None = None) -> dict[str, dict]:
    """``{item name: {figure: FigurePrediction}}`` for every circle (``re``, ``G``) and
    interferometer line (``range``, ``std``) of ``campaign`` (the measurement before,
    resolved) predicted by the calibrated ``model`` (module docstring).

    ``residuals``: ``{name: (rows,) mm}`` to predict from instead of the model's residual
    (a calibration's held-out predictions); ``sources``: what each prediction is;
    ``known``: ``{circle: (angle (N,) rad, radius (N,) mm, RE mm, G mm)}``, the figures of
    predicted profiles the caller has already (the calibration's outcomes): used where
    the angles and the predicted profile are these very values, else computed.
    """
    residuals, sources, known = dict(residuals or {}), dict(sources or {}), dict(known or {})
    obs, r, jp = _item_model(campaign, model)
    dirs = covariance.directions(list(campaign.robot.param_names))
    r_by = obs.block_residuals(r)
    j_by = {b.name: jp[rs] for b, rs in zip(obs.blocks, obs._row_slices, strict=True)}
    out: dict[str, dict] = {}
    for c in campaign.circles:
        L = c.length(campaign.bar_length_mm)
        e = np.asarray(residuals.get(c.name, r_by[c.name]), float).reshape(-1)
        t, _ = c.data.profile(nominal_length_mm=L, centre_mm=c.centre_mm, plane=c.plane)
        cmd = c.commanded_points(L)

        def radius(ee, c=c, L=L, cmd=cmd):
            return after_profile(c, L, ee, cmd, plane_axes)

        g_lin = _lsc_roundness_batch(np.asarray(t, float))

        def radii(ee, radius=radius, kind=c.kind, L=L):
            if kind == "dbb":          # the bar reads L + e: the rows at once, the same sums
                return L + ee
            return np.array([radius(row) for row in ee])

        radii = _kept_for_batches(radii)

        figs = {"re": (lambda ee, radius=radius: np.ptp(radius(ee)),
                       lambda ee, radii=radii: np.ptp(radii(ee), axis=1)),
                "G": (lambda ee, t=t, radius=radius: lsc(t, radius(ee)).roundness_mm,
                      lambda ee, radii=radii, g_lin=g_lin: g_lin(radii(ee)))}
        deltas = -(j_by[c.name] @ dirs)
        vals, par, noise = _figure_std(figs, e, deltas, _noise_sigma(e), c.name,
                                       _known_values(known.get(c.name), t, radius(e)))
        src = sources.get(c.name, "predicted from the before-measurement")
        out[c.name] = {k: _total(par[k], noise[k], vals[k], src, known=covariance.finite)
                       for k in figs}
    for ln in campaign.lines:
        e = np.asarray(residuals.get(ln.name, r_by[ln.name]), float).reshape(-1)
        d = ln.data

        def dev(ee, d=d):
            return PositioningData(d.target_mm, d.target_mm + ee, d.direction, d.run)

        figs = {"range": (lambda ee, dev=dev: paper_range_std(dev(ee))[0],
                          lambda ee: np.ptp(ee, axis=1)),
                "std": (lambda ee, dev=dev: paper_range_std(dev(ee))[1],
                        lambda ee: np.std(ee, axis=1, ddof=1))}
        deltas = -(j_by[ln.name] @ dirs)
        vals, par, noise = _figure_std(figs, e, deltas, _line_sigma(d, e), ln.name)
        src = sources.get(ln.name, "predicted from the before-measurement")
        out[ln.name] = {k: _total(par[k], noise[k], vals[k], src, known=covariance.finite)
                        for k in figs}
    return out


def _line_sigma(data, e: np.ndarray) -> float:
    """The reading noise of a line: the pooled scatter of its runs at each target and
    direction (successive differences with one run)."""
    keys = np.stack([np.round(data.target_mm, 9), data.direction], axis=1)
    _, inv, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    if counts.max() < 2:
        return _noise_sigma(e)
    ss, dof = 0.0, 0
    for g in np.flatnonzero(counts > 1):
        v = e[inv == g]
        ss += float(np.sum((v - v.mean()) ** 2))
        dof += v.size - 1
    return float(np.sqrt(ss / dof))


def pose_predictions(data, model, covariance: ParameterCovariance) -> dict[str, FigurePrediction]:
    """``{pose: FigurePrediction of AP}`` after compensation from the ISO 9283 file
    measured *before* (``data``, an :class:`~dbbcal.metrology.iso9283.Iso9283Data` with
    joint columns) and the calibrated ``model``: compensated commands make the
    calibrated model's position of the original joints the commanded one, so the pose
    accuracy that remains is the barycentre before minus the calibrated model's position
    (module docstring). {} when the file has no joints."""
    if data.joints_deg is None:
        return {}
    q = np.where(model.prismatic, data.joints_deg, np.radians(data.joints_deg))
    p_model = model.fk_positions(q)
    jac = model.param_jacobian(q)                          # (N, 3, P)
    dirs = covariance.directions(list(model.param_names))
    names = np.array(data.pose)
    out = {}
    for p in data.pose_order():
        sel = np.flatnonzero(names == p)
        att = data.attained[sel]
        err = att.mean(axis=0) - p_model[sel].mean(axis=0)
        ap = float(np.linalg.norm(err))
        dp = -(jac[sel].mean(axis=0) @ dirs)                # (3, r)
        par = float(np.sqrt(sum(((np.linalg.norm(err + dp[:, j]) - np.linalg.norm(
            err - dp[:, j])) / 2.0) ** 2 for j in range(dp.shape[1]))))
        u = err / ap if ap > 0 else np.zeros(3)
        cov = np.cov(att.T, ddof=1) if sel.size > 1 else np.zeros((3, 3))
        noise = float(np.sqrt(2.0 * max(u @ cov @ u, 0.0) / sel.size))
        out[p] = _total(par, noise, ap, "predicted from the before-measurement's joints",
                        known=covariance.finite)
    return out


def judge_prediction(measured_mm: float, pred: FigurePrediction) -> tuple[str, str]:
    """``(verdict, sentence)``: ``"as predicted"`` when ``measured_mm`` lies within
    :data:`WITHIN` standard uncertainties of the prediction, ``"did not deliver"`` above,
    ``"better than predicted"`` below; ``"uncertainty unknown"`` when the prediction's
    uncertainty is not finite."""
    if not np.isfinite(pred.std_mm):
        return "uncertainty unknown", (
            f"measured {1e3 * measured_mm:.2f} um, predicted {1e3 * pred.value_mm:.2f} um "
            "with an unknown uncertainty (the calibration states no finite standard "
            "errors): not judged")
    d = float(measured_mm) - pred.value_mm
    k = d / pred.std_mm
    what = (f"measured {1e3 * measured_mm:.2f} um, predicted {1e3 * pred.value_mm:.2f} +- "
            f"{1e3 * pred.std_mm:.2f} um")
    if abs(k) <= WITHIN:
        return "as predicted", f"{what}: within the prediction's uncertainty ({k:+.1f} std)"
    if k > 0:
        return "did not deliver", (f"{what}: the model did not deliver (the measured "
                                   f"figure is {k:.1f} std above the prediction)")
    return "better than predicted", f"{what}: better than predicted ({k:+.1f} std)"
