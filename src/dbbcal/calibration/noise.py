"""Reading noise from the data: post-fit residuals, their correlation along a circle, and
the bar's specification as a floor.

A fitted combination's standard error is only as honest as the noise level it is divided
by. Residuals along a circle are not white: what the geometric model cannot explain
(compliance, gear ripple, servo lag) is smooth in the bar angle, so neighbouring readings
share most of their error and a circle of n readings carries the information of far fewer
independent ones. This module measures that per set-up:

* ``s2``: mean square of the set-up's residual (mm^2, after the fit);
* ``tau``: the integrated autocorrelation time of the residual along each circle,
  ``1 + 2 sum_k rho_k`` over the lags ``k = 1, 2, ...`` up to the first non-positive
  autocorrelation (Geyer's initial positive sequence, applied to the lag sequence), so
  ``n_eff = n / tau`` readings are effectively independent;
* the effective per-reading variance ``s2 * tau``: the variance that, treated as white,
  gives a mean of the set-up's readings its true variance;
* floored at the bar's specification :func:`bar_spec_mm` (0.7 um + 0.3 % of the reading,
  the usual accuracy statement of a double ball bar), so that noise-free data do not admit
  every weak direction.

Everything here is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "BAR_SPEC_CONSTANT_MM",
    "BAR_SPEC_RELATIVE",
    "SetupNoise",
    "autocorrelation_time",
    "bar_spec_mm",
    "difference_noise_mm",
    "positive_autocovariance",
    "setup_noise",
]

BAR_SPEC_CONSTANT_MM = 0.7e-3
"""Constant part of the bar's accuracy statement, mm (0.7 um)."""
BAR_SPEC_RELATIVE = 3e-3
"""Relative part of the bar's accuracy statement (0.3 % of the reading)."""


def bar_spec_mm(readings_mm: np.ndarray) -> float:
    """The bar's accuracy for a set of readings (deviations from L, mm): 0.7 um + 0.3 % of
    their RMS size, mm."""
    r = np.asarray(readings_mm, dtype=float)
    size = float(np.sqrt(np.mean(r * r))) if r.size else 0.0
    return BAR_SPEC_CONSTANT_MM + BAR_SPEC_RELATIVE * size


def autocorrelation_time(e: np.ndarray) -> float:
    """Integrated autocorrelation time ``tau >= 1`` of a residual series (ordered along the
    path): ``1 + 2 sum rho_k`` up to the first lag whose autocorrelation is not positive.

    The autocorrelation is the biased estimate (sum over the overlap divided by n), computed
    by FFT; a series of fewer than 3 values, or zero, gives 1.
    """
    e = np.asarray(e, dtype=float)
    n = e.size
    if n < 3:
        return 1.0
    x = e - e.mean()
    c0 = float(x @ x)
    if c0 <= 0.0:
        return 1.0
    acov = positive_autocovariance(x)
    return max(1.0, 1.0 + 2.0 * float(acov[1:].sum()) * n / c0)


def positive_autocovariance(x: np.ndarray) -> np.ndarray:
    """(K+1,) biased autocovariance ``c_k = sum_i x_i x_{i+k} / n`` of a centred (n,)
    series for the lags 0..K before the first lag (below n / 2) whose autocovariance is
    not positive, by FFT (zero-padded to 2n: no wrap-around)."""
    n = x.size
    f = np.fft.rfft(x, 2 * n)
    acov = np.fft.irfft(f * np.conj(f))[:n] / n
    kmax = 0
    for k in range(1, n // 2):
        if acov[k] <= 0.0:
            break
        kmax = k
    return acov[:kmax + 1]


def difference_noise_mm(e: np.ndarray) -> float:
    """The random (reading) part of a residual series along a path: the standard deviation
    from successive differences, ``sqrt(sum (e_(j+1) - e_j)^2 / (2 (n - 1)))``. A smooth
    systematic misfit (correlated over many readings) cancels in the differences, white
    noise does not (its differences have twice its variance); what varies from one reading
    to the next faster than white noise would (none here) is counted as noise."""
    e = np.asarray(e, dtype=float)
    if e.size < 2:
        return 0.0
    d = np.diff(e)
    return float(np.sqrt(np.sum(d * d) / (2.0 * (e.size - 1))))


@dataclass
class SetupNoise:
    """Noise of one set-up (mm).

    ``rms``: RMS of its post-fit residual; ``tau``: autocorrelation time (readings);
    ``n``, ``n_eff``: readings and effectively independent readings; ``spec``: the bar's
    accuracy for its readings; ``sigma_eff``: the effective per-reading standard deviation
    ``max(rms sqrt(tau), spec)`` the standard errors use.
    """

    name: str
    rms: float
    tau: float
    n: int
    spec: float

    @property
    def n_eff(self) -> float:
        return self.n / self.tau

    @property
    def sigma_eff(self) -> float:
        return max(self.rms * np.sqrt(self.tau), self.spec)

    @property
    def floored(self) -> bool:
        return self.rms * np.sqrt(self.tau) < self.spec

    def to_json_dict(self) -> dict:
        return {"rms_mm": self.rms, "tau": self.tau, "n": self.n, "n_eff": self.n_eff,
                "spec_mm": self.spec, "sigma_eff_mm": self.sigma_eff,
                "floored_at_spec": bool(self.floored)}


def setup_noise(obs, residual_mm: np.ndarray) -> list[SetupNoise]:
    """Per set-up (``obs.setup_names`` order, then the set-ups without nuisance, one per
    block) the noise of an unweighted post-fit residual vector (m,), mm.

    The autocorrelation time of a set-up of several circles is the readings-weighted mean
    of its circles' (each circle is a path of its own). Position data (``xy``/``xyz``) get
    the same floor (the constant term of the bar's specification).
    """
    out: list[SetupNoise] = []
    meas = obs.measured
    seen: set[int] = set()
    groups = []
    for name, _, members in obs._setups:
        groups.append((name, members))
        seen.update(members)
    for i, b in enumerate(obs.blocks):
        if i not in seen:
            groups.append((b.name, [i]))
    for name, members in groups:
        taus, ns, parts, readings = [], [], [], []
        for i in members:
            b = obs.blocks[i]
            rs = obs._row_slices[i]
            e = residual_mm[rs]
            nc = e.size // b.n_samples
            # component-major rows (xy/xyz): the autocorrelation of each component's path
            t = np.mean([autocorrelation_time(e[j * b.n_samples:(j + 1) * b.n_samples])
                         for j in range(nc)])
            taus.append(t)
            ns.append(e.size)
            parts.append(e)
            readings.append(meas[rs] if b.kind in ("dbb", "axis") else np.zeros(1))
        e = np.concatenate(parts)
        n = int(e.size)
        tau = float(np.average(taus, weights=ns))
        out.append(SetupNoise(name=name, rms=float(np.sqrt(np.mean(e * e))), tau=tau, n=n,
                              spec=bar_spec_mm(np.concatenate(readings))))
    return out
