"""Thermal growth from circles a campaign repeats: detected and reported; fitted linearly in
time and removed from the readings only on request.

A circle with ``repeat_of = "P01"`` runs the path of circle P01 again later (typically one
at the start and one at the end of a campaign); its ``start_time`` and P01's date both
(``dbbcal.campaign``; docs/formats.md). Run twice over the same poses, everything the
model explains cancels in the difference of the readings; what is left is noise and
whatever changed with time: the arm warming up (its links grow), a centre ball that
settled.

The model of the change (:func:`detect_thermal`): the links grow uniformly in time, so the
tool point moves from ``p`` to ``p (1 + k t)`` about the robot's world origin (every
length of the chain scales: the tool positions scale about the origin), ``k`` the growth
rate (ppm per hour; steel grows 11.5 ppm/K, aluminium 23 ppm/K). A bar reading then
changes by ``k dt u . p``, ``u`` the bar's direction at the sample; a position reading by
``k dt p``. ``k`` is the least-squares fit of the paired differences, its standard error
from their scatter with the readings' correlation along each circle
(:func:`~dbbcal.identification.noise.autocorrelation_time`); the growth is reported as
**detected** when ``|k|`` exceeds three standard errors. The fit's RMS says how much of
the change the uniform growth explains.

Only on request (:func:`correct_thermal`, ``dbbcal calibrate --thermal``) are the readings
of every circle corrected to the campaign's first start time, ``reading - k (t - t0) u.p``
(``t`` the sample's time: its circle's ``start_time`` plus its ``time_s``): the growth is
then not absorbed into the geometry as a scale error.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from dbbcal.errors import InputError
from dbbcal.identification.noise import autocorrelation_time

__all__ = ["DETECTION_SIGMAS", "ThermalReport", "correct_thermal", "detect_thermal"]

DETECTION_SIGMAS = 3.0
"""The growth is reported as detected beyond this many standard errors."""


@dataclass
class ThermalReport:
    """What the repeated circles show (module docstring). ``pairs`` one entry per repeat
    (circle, repeat_of, dt_s (None without both start times), mean and RMS change of the
    readings, mm); ``rate_ppm_per_h`` and ``std_ppm_per_h`` the fitted growth (None
    without times), ``fit_rms_mm`` what it leaves of the changes, ``detected``."""

    pairs: list[dict]
    rate_ppm_per_h: float | None = None
    std_ppm_per_h: float | None = None
    fit_rms_mm: float | None = None
    detected: bool = False
    applied: bool = False
    notes: list[str] = field(default_factory=list)

    def summary(self) -> str:
        if self.rate_ppm_per_h is None:
            return (f"{len(self.pairs)} repeated circle(s); no start times, so no growth rate "
                    "(give each circle's start_time)")
        return (f"{len(self.pairs)} repeated circle(s): growth {self.rate_ppm_per_h:+.3g} +- "
                f"{self.std_ppm_per_h:.2g} ppm/h ({'detected' if self.detected else 'not detected'}"
                f"{'; removed from the readings' if self.applied else ''})")

    def to_json_dict(self) -> dict:
        return {"model": "uniform growth of the arm about its world origin, p (1 + k t)",
                "pairs": self.pairs, "rate_ppm_per_h": self.rate_ppm_per_h,
                "std_ppm_per_h": self.std_ppm_per_h, "fit_rms_mm": self.fit_rms_mm,
                "detected": bool(self.detected), "detection_sigmas": DETECTION_SIGMAS,
                "applied": bool(self.applied), "notes": list(self.notes),
                "summary": self.summary()}


def _times(c) -> np.ndarray | None:
    """(N,) the samples' times on the campaign's clock, s (None without a start time)."""
    if c.start_time_s is None:
        return None
    t = c.data.time_s
    return c.start_time_s + (np.zeros(c.n_samples) if t is None else np.asarray(t, float))


def _sensitivity(c, robot, bar_length_mm: float) -> np.ndarray:
    """(N,) or (N, k) d reading / d(k t) per unit growth: ``u . p`` (bar) or ``p``
    (positions), mm, at the circle's joints."""
    p = robot.fk_positions(c.joints_rad)
    if c.kind == "dbb":
        d = p - c.centre_mm[None]
        return np.sum(d * p, axis=1) / np.linalg.norm(d, axis=1)
    return p[:, :c.data.xyz_mm.shape[1]]


def _readings(c) -> np.ndarray:
    return c.data.deviation_mm if c.kind == "dbb" else c.data.xyz_mm


def detect_thermal(campaign) -> ThermalReport | None:
    """The :class:`ThermalReport` of a (resolved) campaign's ``repeat_of`` circles, or
    None when it repeats none (module docstring)."""
    camp = campaign.resolved()
    by_name = {c.name: c for c in camp.circles}
    rep = ThermalReport(pairs=[])
    rows_a, rows_b, weights = [], [], []
    for c in camp.circles:
        if not c.repeat_of:
            continue
        o = by_name[c.repeat_of]
        entry = {"circle": c.name, "repeat_of": o.name, "dt_s": None}
        if o.kind != c.kind or o.n_samples != c.n_samples or not np.allclose(
                o.joints_rad, c.joints_rad, rtol=0.0, atol=1e-6):
            rep.notes.append(f"circle {c.name!r} does not run the samples of {o.name!r} "
                             "(other kind, count or joints): not compared")
            rep.pairs.append(dict(entry, comparable=False))
            continue
        change = _readings(c) - _readings(o)
        entry.update(comparable=True, mean_change_mm=float(np.mean(change)),
                     rms_change_mm=float(np.sqrt(np.mean(change * change))))
        t_o, t_c = _times(o), _times(c)
        if t_o is not None and t_c is not None:
            dt = t_c - t_o
            entry["dt_s"] = float(np.mean(dt))
            s = _sensitivity(c, camp.robot, camp.bar_length_mm)
            col = (s * (dt[:, None] if s.ndim == 2 else dt)).reshape(-1) * 1e-6 / 3600.0
            rows_a.append(col)
            rows_b.append(change.reshape(-1))
            tau = autocorrelation_time(change.reshape(-1) - change.mean())
            weights.append(tau)
        rep.pairs.append(entry)
    if not rep.pairs:
        return None
    if rows_a:
        a, b = np.concatenate(rows_a), np.concatenate(rows_b)
        if float(a @ a) > 0:
            k = float(a @ b / (a @ a))
            e = b - k * a
            # scatter of the fit with the readings' correlation (tau readings per pair)
            var = sum(float(np.sum(ra * ra * (rb - k * ra) ** 2)) * tau
                      for ra, rb, tau in zip(rows_a, rows_b, weights, strict=True))
            std = float(np.sqrt(var) / (a @ a))
            rep.rate_ppm_per_h, rep.std_ppm_per_h = k, std
            rep.fit_rms_mm = float(np.sqrt(np.mean(e * e)))
            rep.detected = bool(abs(k) > DETECTION_SIGMAS * std)
    else:
        rep.notes.append("no circle pair has both start times: the change is reported, "
                         "not its rate")
    return rep


def correct_thermal(campaign, report: ThermalReport):
    """The campaign with every circle's readings corrected to its first start time by the
    fitted growth (module docstring); InputError when the report has no rate (no start
    times) or a circle lacks its start time."""
    if report is None or report.rate_ppm_per_h is None:
        raise InputError("the thermal correction needs a growth rate: repeat circles "
                         "(repeat_of) with each circle's start_time.")
    camp = campaign.resolved()
    missing = [c.name for c in camp.circles if c.start_time_s is None]
    if missing:
        raise InputError(f"the thermal correction needs every circle's start_time; missing "
                         f"for {', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}.")
    t0 = min(c.start_time_s for c in camp.circles)
    k = report.rate_ppm_per_h * 1e-6 / 3600.0
    out = []
    for c in camp.circles:
        s = _sensitivity(c, camp.robot, camp.bar_length_mm)
        dt = _times(c) - t0
        shift = k * (s * (dt[:, None] if s.ndim == 2 else dt))
        data = (replace(c.data, deviation_mm=c.data.deviation_mm - shift) if c.kind == "dbb"
                else replace(c.data, xyz_mm=c.data.xyz_mm - shift))
        out.append(replace(c, data=data))
    report.applied = True
    return replace(camp, circles=out)
