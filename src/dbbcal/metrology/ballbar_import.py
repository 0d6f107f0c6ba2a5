"""A ball-bar time series plus a controller joint log -> one circle CSV.

The two recorders have their own clocks. Their relation is modelled as
``t_bar = offset + (1 + drift) * t_log`` and found from the radial **feed-in and
feed-out moves** at the two ends of the test (ball-bar convention, about 1.5 mm): they
are the only parts of the record where the commanded motion changes the bar length, so
they are seen in both files. From the log the nominal forward kinematics gives the
radial deviation the commands would produce, ``r_log(t_log) = |FK(q) - c| - L``; the bar
reads the actual one. (Along the circle ``r_log`` is constant: the arc carries no timing
information.)

1. **Coarse**: in each signal the times where it crosses half-way between its rest
   level and its level on the circle, at the feed-in (first crossing) and the feed-out
   (last crossing); two pairs of times give offset and drift.
2. **Refine by correlation**, at each end separately: the shift ``s`` that best lays
   ``r_log`` (a cubic spline of the log's samples) over the bar's readings in a window
   around the feed move, with a free level (the robot's own radial error at that point):
   least squares ``min_{s, c} sum (d_bar(t) - r_log(map(t) - s) - c)^2``, a grid at a
   quarter of the bar's sample interval then a bounded scalar minimisation. The two
   refined events give offset and drift again. With the bar's noise (0.35 um) against a
   1.5 mm move the shift is determined to microseconds.
3. **Resample** each joint at the bar's sample times (mapped to the log's clock) by a
   cubic spline of the log.
4. **Cut**: keep the samples whose nominal tool point is on the circle (between the two
   feed moves), and of those the central ``arc_deg`` (360) of bar angle: the overshoot
   arcs at each end are dropped in equal parts (ball-bar convention: equal lead-in and
   lead-out arcs).

If the log holds *commanded* positions, the servo's delay looks like a clock offset
and is included in it: the joints are then paired with the readings as the actual
positions would be. If it holds the actual (encoder) positions, the offset is the
clocks' own.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize_scalar

from dbbcal.errors import InputError
from dbbcal.metrology.circle_io import CircleData, CircleMeta, plane_axes

__all__ = ["ClockFit", "estimate_clock", "import_ballbar"]

_MIN_FEED_MM = 0.3
"""A feed move must change the bar length by at least this (the convention is ~1.5 mm)."""


class ClockFit(dict):
    """The clock relation and how it was found (a JSON-able dict): ``offset_s``,
    ``drift_ppm``, ``coarse`` {offset_s, drift_ppm}, ``feed_in`` / ``feed_out``
    {t_log_s, t_bar_s, shift_s, level_difference_mm, residual_rms_mm, samples}."""

    def to_log(self, t_bar) -> np.ndarray:
        return (np.asarray(t_bar, float) - self["offset_s"]) / (1.0 + 1e-6 * self["drift_ppm"])


def _crossings(t: np.ndarray, d: np.ndarray, what: str) -> tuple[float, float, float, float]:
    """(first falling crossing time, last rising crossing time, rest level, arc level) of
    a signal that starts and ends at a rest level and sits at another level in between."""
    m = max(3, min(50, d.size // 50))
    rest_start, rest_end = float(np.median(d[:m])), float(np.median(d[-m:]))
    arc = float(np.median(d))
    if min(abs(rest_start - arc), abs(rest_end - arc)) < _MIN_FEED_MM:
        raise InputError(
            f"{what}: no feed-in/feed-out move found (rest levels {rest_start:+.3f} / "
            f"{rest_end:+.3f} mm, circle level {arc:+.3f} mm). The record must start before "
            "the radial feed-in move and end after the feed-out move (ball-bar convention, "
            "about 1.5 mm), with the robot at rest at both ends.")

    def cross(level: float, rest: float, first: bool) -> float:
        s = np.sign(rest - arc) * (d - level)          # > 0 on the rest side
        idx = np.flatnonzero((s[:-1] > 0) & (s[1:] <= 0)) if first else \
            np.flatnonzero((s[:-1] <= 0) & (s[1:] > 0))
        if idx.size == 0:
            raise InputError(f"{what}: the feed move does not cross half its height.")
        k = int(idx[0] if first else idx[-1])
        f = s[k] / (s[k] - s[k + 1])
        return float(t[k] + f * (t[k + 1] - t[k]))

    t_in = cross(0.5 * (rest_start + arc), rest_start, True)
    t_out = cross(0.5 * (rest_end + arc), rest_end, False)
    if not t_in < t_out:
        raise InputError(f"{what}: the feed-out move comes before the feed-in move.")
    return t_in, t_out, 0.5 * (rest_start + rest_end), arc


def _affine(tl_in, tb_in, tl_out, tb_out) -> tuple[float, float]:
    k = (tb_out - tb_in) / (tl_out - tl_in)
    return tb_in - k * tl_in, k - 1.0


def _progress_times(t, d, rest, arc, t_cross, entering: bool, lo=0.2, hi=0.95):
    """Times (s) where the feed move around ``t_cross`` has gone ``lo`` and ``hi`` of the
    way (feed-in: from the rest level to the circle; feed-out: from the circle to rest)."""
    a, b = (rest, arc) if entering else (arc, rest)
    frac = (d - a) / (b - a)
    k = int(np.searchsorted(t, t_cross))
    out = []
    for level in (lo, hi):
        if frac[k] >= level:          # walk back to where the move had not reached it
            j = k
            while j > 0 and frac[j - 1] >= level:
                j -= 1
            j -= 1
        else:
            j = k
            while j < t.size - 1 and frac[j + 1] < level:
                j += 1
        j = int(np.clip(j, 0, t.size - 2))
        f = (level - frac[j]) / (frac[j + 1] - frac[j]) if frac[j + 1] != frac[j] else 0.0
        out.append(float(t[j] + np.clip(f, 0.0, 1.0) * (t[j + 1] - t[j])))
    return min(out), max(out)


def _refine(t_bar, d_bar, spline, offset, drift, window_log, h_bar):
    """Shift s (s) at one feed move, the fit's level difference, residual RMS, samples.

    Only the steep part of the move (``window_log``, log clock) is fitted: the start of a
    move takes up the joints' lost motion (the bar's trace then lags the log's by a
    constant), which a free level absorbs only once it is taken up."""
    search = 0.02
    tb_lo = offset + (1.0 + drift) * window_log[0]
    tb_hi = offset + (1.0 + drift) * window_log[1]
    sel = np.flatnonzero((t_bar >= tb_lo) & (t_bar <= tb_hi))
    if sel.size < 4:
        sel = np.flatnonzero(np.abs(t_bar - 0.5 * (tb_lo + tb_hi)) <= 2.5 * h_bar)
    if sel.size < 2:
        raise InputError("the joint log's feed move falls outside the ball bar's record; "
                         "check that both files are of the same test and that --robot is "
                         "the robot that logged the joints.")
    tb, db = t_bar[sel], d_bar[sel]
    t_lo, t_hi = spline.x[0], spline.x[-1]

    def cost(s: float) -> float:
        tl = (tb - offset - s) / (1.0 + drift)
        if tl[0] < t_lo or tl[-1] > t_hi:
            return np.inf
        e = db - spline(tl)
        return float(np.sum((e - e.mean()) ** 2))

    grid = np.arange(-search, search + 1e-12, 0.25 * h_bar)
    costs = np.array([cost(s) for s in grid])
    if not np.isfinite(costs).any():
        raise InputError("the joint log does not cover the ball bar's feed move; record the "
                         "log from before the feed-in to after the feed-out.")
    k = int(np.argmin(costs))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    s = float(minimize_scalar(cost, bounds=(lo, hi), method="bounded",
                              options={"xatol": 1e-9}).x)
    e = db - spline((tb - offset - s) / (1.0 + drift))
    return s, float(e.mean()), float(np.std(e)), int(sel.size)


def estimate_clock(t_bar, d_bar, t_log, r_log, *, what: str = "ball-bar record") -> ClockFit:
    """Offset and drift of ``t_bar = offset + (1 + drift) t_log`` from the feed moves.

    Parameters
    ----------
    t_bar, d_bar:
        (M,) the bar's times (s) and readings (mm).
    t_log, r_log:
        (K,) the log's times (s, its own clock) and the radial deviation its joints give
        through the nominal model (mm).
    """
    tb_in, tb_out, _, _ = _crossings(t_bar, d_bar, what)
    tl_in, tl_out, rest, arc = _crossings(t_log, r_log, f"{what} (joint log)")
    off_c, drift_c = _affine(tl_in, tb_in, tl_out, tb_out)
    h_bar = float(np.median(np.diff(t_bar)))
    spline = CubicSpline(t_log, r_log)
    fits = {}
    for key, tl in (("feed_in", tl_in), ("feed_out", tl_out)):
        win = _progress_times(t_log, r_log, rest, arc, tl, key == "feed_in")
        s, level, rms, n = _refine(t_bar, d_bar, spline, off_c, drift_c, win, h_bar)
        fits[key] = {"t_log_s": tl, "t_bar_s": off_c + s + (1.0 + drift_c) * tl,
                     "shift_s": s, "level_difference_mm": level, "residual_rms_mm": rms,
                     "samples": n, "window_log_s": list(win)}
    off, drift = _affine(tl_in, fits["feed_in"]["t_bar_s"], tl_out, fits["feed_out"]["t_bar_s"])
    return ClockFit(offset_s=off, drift_ppm=1e6 * drift,
                    coarse={"offset_s": off_c, "drift_ppm": 1e6 * drift_c}, **fits)


def _joint_units(model, q_deg: np.ndarray) -> np.ndarray:
    return np.where(model.prismatic, q_deg, np.radians(q_deg))


def _check_on_the_sphere(r_log: np.ndarray, L: float, model, source: str,
                         log_source: str) -> None:
    """InputError unless the logged joints put the tool ball on the bar's sphere (the
    median of ``|FK(q) - c| - L`` within max(5 mm, 3 % of L), the tolerance of the
    logged-joint check of ``calibrate``): else the robot is not the one that logged them."""
    off = float(np.median(np.abs(r_log))) if r_log.size else float("inf")
    tol = max(5.0, 0.03 * L)
    if not off <= tol:
        raise InputError(
            f"{source}: the forward kinematics of the joint log {log_source} through "
            f"{model.name!r} puts "
            f"the tool ball {off:.4g} mm from the bar's sphere about the centre (median; "
            f"tolerance max(5 mm, 3 % of L) = {tol:g} mm): --robot is not the robot that "
            "logged these joints (another model, joint order, zero offsets or units), or the "
            "'# centre_mm' / '# nominal_length_mm' lines are wrong. Check --robot and the "
            "q1..qN columns.")


def import_ballbar(t_bar, d_bar, meta: CircleMeta, t_log, q_log_deg, model, *,
                   arc_deg: float = 360.0, samples: int = 0, source: str = "<import>",
                   direction: str | None = None, log_source: str = "<joint log>"
                   ) -> tuple[CircleData, dict]:
    """Synchronise, resample and cut one circle test (see the module docstring).

    Parameters
    ----------
    t_bar, d_bar, meta:
        The ball-bar time series (s, mm) and its metadata (centre, bar length required).
    t_log, q_log_deg:
        The joint log: (K,) s on the controller's clock, (K, n) deg.
    model:
        The nominal robot model (its tool point is the tool ball).
    source, log_source:
        The two records' names for messages.
    direction:
        ``"ccw"`` / ``"cw"`` if the ball-bar file states it (checked against the joints);
        None: taken from the joints.
    arc_deg:
        Bar angle kept, centred in the sweep between the feed moves.
    samples:
        Readings written, evenly decimated (0 keeps all).

    Returns
    -------
    (CircleData, record):
        The circle (``time_s`` from its first sample, ``angle_deg`` the nominal bar angle
        of the joints about the nominal centre, unwrapped) and the record of what was
        done (clock fit, cut, counts; JSON-able).
    """
    t_bar = np.asarray(t_bar, float)
    d_bar = np.asarray(d_bar, float)
    t_log = np.asarray(t_log, float)
    q_log = np.asarray(q_log_deg, float)
    if q_log.ndim != 2 or q_log.shape[1] != model.n_joints:
        raise InputError(f"{source}: the joint log has {q_log.shape[-1]} joint columns; the "
                         f"robot has {model.n_joints}.")
    c = np.asarray(meta.centre_mm, float)
    L = float(meta.nominal_length_mm)
    p_log = model.fk_positions(_joint_units(model, q_log))
    r_log = np.linalg.norm(p_log - c, axis=1) - L
    _check_on_the_sphere(r_log, L, model, source, log_source)
    clock = estimate_clock(t_bar, d_bar, t_log, r_log, what=source)
    q, tb, db = _joints_at_bar_times(clock, t_bar, d_bar, t_log, q_log)
    p = model.fk_positions(_joint_units(model, q))
    r = np.linalg.norm(p - c, axis=1) - L
    feed = abs(float(np.median(r_log[:3])) - float(np.median(r_log)))
    on = np.flatnonzero(np.abs(r - np.median(r)) < 0.05 * feed)
    i0, i1 = int(on[0]), int(on[-1])
    iu, iv, _ = plane_axes(meta.plane)
    d = p[i0:i1 + 1] - c
    phi = np.degrees(np.unwrap(np.arctan2(d[:, iv], d[:, iu])))
    sweep = float(phi[-1] - phi[0])
    sweep_dir = _check_sweep(sweep, direction, arc_deg, source)
    keep, trim = _kept_samples(phi, sweep, arc_deg, samples)
    idx = i0 + keep
    data = CircleData(angle_deg=phi[keep], deviation_mm=db[idx], time_s=tb[idx] - tb[idx[0]],
                      joints_deg=q[idx], source=source,
                      meta=CircleMeta(name=meta.name, centre_mm=c, nominal_length_mm=L,
                                      plane=meta.plane, direction=sweep_dir))
    h_bar = float(np.median(np.diff(t_bar)))
    record = {
        "clock": {"model": "t_ballbar = offset_s + (1 + drift_ppm * 1e-6) * t_log", **clock},
        "ballbar": {"samples": int(t_bar.size), "rate_hz": 1.0 / h_bar},
        "joint_log": {"samples": int(t_log.size),
                      "rate_hz": 1.0 / float(np.median(np.diff(t_log)))},
        "resampling": "cubic spline of each joint at the ball bar's sample times",
        "cut": {"on_circle_from_s": float(tb[i0]), "on_circle_to_s": float(tb[i1]),
                "sweep_deg": abs(sweep), "kept_arc_deg": float(arc_deg),
                "overshoot_dropped_each_end_deg": trim, "direction": sweep_dir,
                "first_kept_s": float(tb[idx[0]]), "last_kept_s": float(tb[idx[-1]])},
        "samples_written": int(idx.size),
    }
    return data, record


def _joints_at_bar_times(clock: ClockFit, t_bar, d_bar, t_log, q_log):
    """The joint log (K, n) deg resampled by a cubic spline of each joint at the ball
    bar's sample times (s, put on the log's clock by ``clock``) inside the log's span.
    Returns (joints (M, n) deg, those bar times (M,) s, bar readings (M,) mm)."""
    tl = clock.to_log(t_bar)
    inside = (tl >= t_log[0]) & (tl <= t_log[-1])
    q = CubicSpline(t_log, q_log, axis=0)(tl[inside])
    return q, t_bar[inside], d_bar[inside]


def _check_sweep(sweep: float, direction: str | None, arc_deg: float, source: str) -> str:
    """The direction ("ccw"/"cw") of a sweep of ``sweep`` deg between the feed moves;
    InputError if it contradicts the stated ``direction`` or is shorter than ``arc_deg``."""
    sweep_dir = "ccw" if sweep > 0 else "cw"
    if direction is not None and direction != sweep_dir:
        raise InputError(f"{source}: '# direction: {direction}' but the joints sweep the "
                         f"circle {sweep_dir}; fix the metadata line.")
    if abs(sweep) < arc_deg:
        raise InputError(f"{source}: the circle sweeps {abs(sweep):.1f} deg between the feed "
                         f"moves, less than the {arc_deg:g} deg to keep; record a full turn "
                         "with overshoot arcs, or keep less (--arc).")
    return sweep_dir


def _kept_samples(phi: np.ndarray, sweep: float, arc_deg: float, samples: int):
    """Indices into the on-circle angles ``phi`` (deg) of the ``arc_deg`` centred in the
    sweep, evenly decimated to ``samples`` (0 keeps all), and the overshoot dropped at each
    end (deg)."""
    trim = 0.5 * (abs(sweep) - arc_deg)
    rel = np.sign(sweep) * (phi - phi[0])
    keep = np.flatnonzero((rel >= trim) & (rel <= abs(sweep) - trim))
    if samples and samples < keep.size:
        keep = keep[np.unique(np.round(np.linspace(0, keep.size - 1, samples,
                                                   endpoint=False)).astype(int))]
    return keep, trim
