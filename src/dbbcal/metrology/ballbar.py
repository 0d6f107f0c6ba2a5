"""The double-ball-bar (DBB) instrument as a function of positions and times.

A DBB measures one number per sample: the distance between the centres of the tool
ball and the centre ball, reported as a deviation from the calibrated nominal length
(docs/paper.md section 4)::

    reading_k = (|p_k - c| - L) * (1 + scale_error) + noise_k,   quantised to the resolution

Defaults (:class:`DbbInstrument`) are those of a Renishaw QC20-W class bar: resolution
0.1 um, accuracy about +-(0.7 um + 0.3 % of the reading), measuring range +-1 mm,
sampling 1 kHz. The accuracy specification is modelled as two parts a user sets
explicitly: a random noise of standard deviation ``noise_mm`` (default 0.35 um, i.e.
the 0.7 um constant term read as a 2-sigma bound) and a fixed gain error
``scale_error`` (default 0; the specification bounds it by 0.003).
:meth:`DbbInstrument.with_random_scale` draws one within that bound.

Without an ``rng`` no random noise is added (the reading is then deterministic:
gain error and quantisation only), so a simulation is repeatable by construction; pass
``numpy.random.default_rng(seed)`` for a noisy, seeded one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from dbbcal.errors import InputError
from dbbcal.metrology.circle_io import CircleData, plane_axes

__all__ = [
    "DbbInstrument",
    "ReadingOutOfRangeError",
    "bar_angle_deg",
    "dbb_readings",
    "sample_trajectory",
    "simulate_dbb_test",
]


class ReadingOutOfRangeError(InputError):
    """A bar length is outside the instrument's measuring range (the set-up is wrong).

    Attributes
    ----------
    indices:
        0-based sample indices whose reading is out of range.
    """

    def __init__(self, message: str, indices) -> None:
        super().__init__(message)
        self.indices = np.asarray(indices, dtype=np.int64)


@dataclass(frozen=True)
class DbbInstrument:
    """Double-ball-bar instrument parameters (units: mm, Hz).

    Attributes
    ----------
    resolution_mm:
        Quantisation step of the readings, mm (0.1 um). 0 disables quantisation.
    noise_mm:
        Standard deviation of the random reading noise, mm.
    scale_error:
        Relative gain error of the transducer (reading multiplied by 1 + scale_error).
    range_mm:
        Measuring range: readings must lie in [-range_mm, +range_mm], mm.
    sample_rate_hz:
        Sampling frequency, Hz.
    accuracy_const_mm, accuracy_rel:
        The specification +-(accuracy_const_mm + accuracy_rel * |reading|), used by
        :meth:`accuracy_bound_mm` and :meth:`with_random_scale`.
    on_out_of_range:
        ``"raise"`` (default: :class:`ReadingOutOfRangeError`) or ``"nan"`` (the
        out-of-range samples read NaN, as a bar that lost its signal).
    """

    resolution_mm: float = 1e-4
    noise_mm: float = 0.35e-3
    scale_error: float = 0.0
    range_mm: float = 1.0
    sample_rate_hz: float = 1000.0
    accuracy_const_mm: float = 0.7e-3
    accuracy_rel: float = 0.003
    on_out_of_range: str = "raise"

    def __post_init__(self) -> None:
        for name in ("resolution_mm", "noise_mm", "accuracy_const_mm", "accuracy_rel"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"DbbInstrument: {name} must be >= 0; got {v!r}.")
        for name in ("range_mm", "sample_rate_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"DbbInstrument: {name} must be > 0; got {v!r}.")
        if not math.isfinite(self.scale_error) or abs(self.scale_error) >= 1:
            raise InputError(
                f"DbbInstrument: scale_error must be a small fraction; got {self.scale_error!r}."
            )
        if self.on_out_of_range not in ("raise", "nan"):
            raise InputError(
                f"DbbInstrument: on_out_of_range must be 'raise' or 'nan'; "
                f"got {self.on_out_of_range!r}."
            )

    def accuracy_bound_mm(self, reading_mm) -> np.ndarray:
        """Specified accuracy bound +-(const + rel * |reading|) for readings (any shape), mm."""
        return self.accuracy_const_mm + self.accuracy_rel * np.abs(np.asarray(reading_mm))

    def with_random_scale(self, rng: np.random.Generator) -> DbbInstrument:
        """A copy with a gain error drawn uniformly in +-accuracy_rel (one instrument)."""
        return replace(self, scale_error=float(rng.uniform(-self.accuracy_rel, self.accuracy_rel)))


def dbb_readings(
    tool_positions_mm,
    centre_mm,
    nominal_length_mm: float,
    instrument: DbbInstrument | None = None,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """DBB readings for tool-ball positions.

    Parameters
    ----------
    tool_positions_mm:
        (N, 3) tool-ball centres, mm, in the frame of ``centre_mm``.
    centre_mm:
        (3,) centre-ball centre, mm.
    nominal_length_mm:
        Calibrated nominal bar length L, mm.
    instrument:
        Instrument model; default :class:`DbbInstrument()`.
    rng:
        Random generator for the noise; None adds no random noise.

    Returns
    -------
    numpy.ndarray
        (N,) readings, mm: ``(|p - c| - L)(1 + scale_error) + noise``, quantised to
        ``resolution_mm``; NaN where out of range if ``on_out_of_range == "nan"``.

    Raises
    ------
    ReadingOutOfRangeError
        If a true deviation ``|p - c| - L`` lies outside +-range_mm (with
        ``on_out_of_range == "raise"``); the message names the samples.
    InputError
        On badly shaped or non-finite input.
    """
    inst = instrument or DbbInstrument()
    p = np.asarray(tool_positions_mm, dtype=float)
    c = np.asarray(centre_mm, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"dbb_readings: tool_positions_mm must have shape (N, 3); got {p.shape}.")
    if c.shape != (3,):
        raise InputError(f"dbb_readings: centre_mm must have shape (3,); got {c.shape}.")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(c))):
        raise InputError("dbb_readings: positions and centre must be finite numbers.")
    L = float(nominal_length_mm)
    if not (math.isfinite(L) and L > 0):
        raise InputError(f"dbb_readings: nominal_length_mm must be positive; got {L!r}.")
    true = np.linalg.norm(p - c, axis=1) - L
    out = np.abs(true) > inst.range_mm
    if np.any(out) and inst.on_out_of_range == "raise":
        idx = np.flatnonzero(out)
        k = int(idx[0])
        raise ReadingOutOfRangeError(
            f"DBB reading out of range at {idx.size} of {true.size} samples (first: sample "
            f"{k}, deviation {true[k]:+.4f} mm; range +-{inst.range_mm:g} mm). The tool ball "
            "is not at the bar length from the centre ball: check the centre, the nominal "
            "length and the commanded circle, or use on_out_of_range='nan'.",
            idx,
        )
    reading = true * (1.0 + inst.scale_error)
    if rng is not None and inst.noise_mm > 0:
        reading = reading + rng.normal(0.0, inst.noise_mm, size=reading.shape)
    if inst.resolution_mm > 0:
        reading = np.round(reading / inst.resolution_mm) * inst.resolution_mm
    if np.any(out):
        reading[out] = np.nan
    return reading


def sample_trajectory(
    times_s,
    positions_mm,
    sample_rate_hz: float = 1000.0,
    t_start_s: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Resample a timed trajectory at an instrument rate (linear interpolation per axis).

    Parameters
    ----------
    times_s:
        (M,) strictly increasing times, s.
    positions_mm:
        (M, D) positions at those times, mm (D = 2 or 3, or any).
    sample_rate_hz:
        Instrument sampling rate, Hz.
    t_start_s:
        Time of the first sample, s; default ``times_s[0]``.

    Returns
    -------
    (t, p):
        (K,) sample times ``t_start + k / rate`` within ``[times_s[0], times_s[-1]]``
        and (K, D) interpolated positions, mm. Linear interpolation is exact for
        trajectories that are piecewise linear between the given times; for a circle
        sampled at spacing h the chord error is at most R (1 - cos(h / 2R)) ~ h^2 / (8R).
    """
    t = np.asarray(times_s, dtype=float)
    p = np.asarray(positions_mm, dtype=float)
    if t.ndim != 1 or t.size < 2:
        raise InputError(f"sample_trajectory: times_s must be 1-D with >= 2 times; got {t.shape}.")
    if p.ndim != 2 or p.shape[0] != t.size:
        raise InputError(
            f"sample_trajectory: positions_mm must have shape ({t.size}, D); got {p.shape}."
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
        raise InputError("sample_trajectory: times and positions must be finite.")
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        raise InputError(
            f"sample_trajectory: times_s must be strictly increasing; index {int(bad[0]) + 1} "
            f"({t[bad[0] + 1]!r} s) does not exceed the previous time."
        )
    if not (math.isfinite(sample_rate_hz) and sample_rate_hz > 0):
        raise InputError(f"sample_trajectory: sample_rate_hz must be > 0; got {sample_rate_hz!r}.")
    t0 = t[0] if t_start_s is None else float(t_start_s)
    if t0 < t[0] or t0 > t[-1]:
        raise InputError(
            f"sample_trajectory: t_start_s={t0!r} lies outside the trajectory "
            f"[{t[0]!r}, {t[-1]!r}] s."
        )
    # a tiny slack so that an end time that is a whole number of periods is included
    k = math.floor((t[-1] - t0) * sample_rate_hz * (1 + 1e-12) + 1e-9)
    ts = t0 + np.arange(k + 1) / sample_rate_hz
    ts = np.minimum(ts, t[-1])
    ps = np.column_stack([np.interp(ts, t, p[:, j]) for j in range(p.shape[1])])
    return ts, ps


def bar_angle_deg(tool_positions_mm, centre_mm, plane: str = "xy") -> np.ndarray:
    """Bar angle in the circle plane, degrees in (-180, 180], for (N, 3) positions, mm.

    Measured from the plane's u axis towards its v axis (``xy``: from +x towards +y).
    """
    iu, iv, _ = plane_axes(plane)
    d = np.asarray(tool_positions_mm, dtype=float) - np.asarray(centre_mm, dtype=float)
    return np.degrees(np.arctan2(d[:, iv], d[:, iu]))


def simulate_dbb_test(
    times_s,
    tool_positions_mm,
    centre_mm,
    nominal_length_mm: float,
    instrument: DbbInstrument | None = None,
    rng: np.random.Generator | None = None,
    plane: str = "xy",
):
    """A timed tool-ball trajectory as the DBB would log it.

    Resamples ``(times_s (M,), tool_positions_mm (M, 3))`` at the instrument rate and
    returns a :class:`~dbbcal.metrology.circle_io.CircleData` with ``time_s``,
    ``angle_deg`` (bar angle in ``plane``, unwrapped so it is continuous),
    ``deviation_mm`` (instrument readings) and ``xyz_mm`` (the true resampled positions).
    """
    inst = instrument or DbbInstrument()
    ts, ps = sample_trajectory(times_s, tool_positions_mm, inst.sample_rate_hz)
    dev = dbb_readings(ps, centre_mm, nominal_length_mm, inst, rng)
    return CircleData(
        angle_deg=np.degrees(np.unwrap(np.radians(bar_angle_deg(ps, centre_mm, plane)))),
        deviation_mm=dev,
        time_s=ts,
        xyz_mm=ps,
        source="<simulated>",
    )
