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
  every weak direction;
* and, where the campaign runs a circle twice (the same set-up, plane, direction and
  program: :func:`repeat_pairs`), floored at the **measured** reading noise as well
  (:func:`repeat_noise`): the difference between the two runs cancels everything that
  repeats with the pose (geometry, compliance, gear ripple, quantisation), so what is
  left is the random part, which no single pass can separate from a rough but
  pose-repeatable residual.

Everything here is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbbcal.identification.blocks import DbbBlock

__all__ = [
    "BAR_SPEC_CONSTANT_MM",
    "BAR_SPEC_RELATIVE",
    "SetupNoise",
    "autocorrelation_time",
    "bar_spec_mm",
    "difference_noise_mm",
    "positive_autocovariance",
    "repeat_noise",
    "repeat_pairs",
    "setup_noise",
]

REPEAT_POSE_TOL = 0.05
"""Two circles of one set-up are repeats when their nominal tool positions agree sample by
sample to within this fraction of the mean spacing between neighbouring samples, and so do
their joint values (the same fraction of the mean joint step): the same program. A CCW
and a CW circle, a program shifted by one sample, or the same ball path with another tool
orientation (other joints: a designed campaign's circles about one pivot) are far
outside."""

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


def repeat_pairs(obs) -> list[tuple[int, int]]:
    """Pairs of block indices of ``obs`` that repeat one circle: ``dbb`` blocks of one
    set-up with the same bar length and number of samples whose nominal tool positions and
    joint values agree sample by sample (:data:`REPEAT_POSE_TOL`). Each block is in at most one pair
    (the first match in campaign order); a third run pairs with a later fourth."""
    pos = obs._positions(obs.robot.params)
    pairs: list[tuple[int, int]] = []
    for _, _, members in obs._setups:
        used: set[int] = set()
        for a_i, a in enumerate(members):
            ba = obs.blocks[a]
            if a in used or not isinstance(ba, DbbBlock) or ba.n_samples < 3:
                continue
            pa = pos[:, obs._pose_slices[a]]
            spacing = float(np.mean(np.linalg.norm(np.diff(pa, axis=1), axis=0)))
            for b in members[a_i + 1:]:
                bb = obs.blocks[b]
                if b in used or not isinstance(bb, DbbBlock) or bb.n_samples != ba.n_samples \
                        or bb.bar_length_mm != ba.bar_length_mm:
                    continue
                pb = pos[:, obs._pose_slices[b]]
                if float(np.linalg.norm(pa - pb, axis=0).max()) > REPEAT_POSE_TOL * spacing:
                    continue
                if _same_joints(ba.q, bb.q):
                    pairs.append((a, b))
                    used.update((a, b))
                    break
    return pairs


def _same_joints(qa: np.ndarray, qb: np.ndarray) -> bool:
    """True when two (N, n) joint paths (rad) agree sample by sample to within
    :data:`REPEAT_POSE_TOL` of their mean step between neighbouring samples."""
    step = float(np.mean(np.linalg.norm(np.diff(qa, axis=0), axis=1)))
    return float(np.linalg.norm(qa - qb, axis=1).max()) <= REPEAT_POSE_TOL * step


@dataclass
class RepeatNoise:
    """The reading noise measured from repeated circles (mm).

    ``pairs``: (circle, circle) names; ``sigma_by_pair``: each pair's noise;
    ``sigma_by_setup``: pooled over a set-up's pairs; ``sigma``: pooled over all pairs,
    from ``n_differences`` successive differences.
    """

    pairs: list[tuple[str, str]]
    sigma_by_pair: list[float]
    sigma_by_setup: dict[str, float]
    sigma: float
    n_differences: int

    def for_setup(self, name: str) -> float:
        """The set-up's own measured noise, else the campaign's pooled one (the bar and
        the robot's repeatability are one property of the cell)."""
        return self.sigma_by_setup.get(name, self.sigma)

    def to_json_dict(self) -> dict:
        return {"pairs": [list(p) for p in self.pairs], "sigma_by_pair_mm": self.sigma_by_pair,
                "sigma_by_setup_mm": self.sigma_by_setup, "sigma_mm": self.sigma,
                "n_differences": self.n_differences,
                "method": "d = residual of run 1 - run 2 at the same sample; sigma^2 = "
                          "sum (d_(j+1) - d_j)^2 / (4 (n - 1)) pooled (successive "
                          "differences of d: a slow drift between the runs cancels)"}


def repeat_noise(obs, residual_mm: np.ndarray | None = None) -> RepeatNoise | None:
    """The random reading noise from the repeated circles of ``obs`` (None without any).

    For a pair, ``d = e_1 - e_2`` is the difference of the two runs' residuals (mm; by
    default at the nominal model and the nominal centres: what repeats with the pose
    cancels whatever the model) sample by sample; everything that is the same function of
    the pose in both runs cancels, the random part of both stays: ``Var d = 2 sigma^2``.
    Successive differences of ``d`` also cancel a drift between the runs (temperature, a
    centre ball that settled), so ``sigma^2 = sum (d_(j+1) - d_j)^2 / (4 (n - 1))``,
    pooled over the pairs of a set-up and of the campaign."""
    pairs = repeat_pairs(obs)
    if not pairs:
        return None
    if residual_mm is None:
        residual_mm = obs.measured - obs.predict(obs.x0(), obs.nuisance0)
    setup_of = obs.setup_of_block()
    names, sig, by_setup = [], [], {}
    tot_ss = 0.0
    tot_n = 0
    for a, b in pairs:
        d = residual_mm[obs._row_slices[a]] - residual_mm[obs._row_slices[b]]
        dd = np.diff(d)
        ss, n = float(dd @ dd), dd.size
        na, nb = obs.blocks[a].name, obs.blocks[b].name
        names.append((na, nb))
        sig.append(float(np.sqrt(ss / (4.0 * n))))
        acc = by_setup.setdefault(setup_of[na], [0.0, 0])
        acc[0] += ss
        acc[1] += n
        tot_ss += ss
        tot_n += n
    return RepeatNoise(pairs=names, sigma_by_pair=sig,
                       sigma_by_setup={k: float(np.sqrt(v[0] / (4.0 * v[1])))
                                       for k, v in by_setup.items()},
                       sigma=float(np.sqrt(tot_ss / (4.0 * tot_n))), n_differences=tot_n)


@dataclass
class SetupNoise:
    """Noise of one set-up (mm).

    ``rms``: RMS of its post-fit residual; ``tau``: autocorrelation time (readings);
    ``n``, ``n_eff``: readings and effectively independent readings; ``spec``: the bar's
    accuracy for its readings; ``repeat``: the reading noise measured from repeated
    circles (:func:`repeat_noise`; the set-up's own, else the campaign's pooled value; 0
    without repeats); ``sigma_eff``: the effective per-reading standard deviation
    ``max(rms sqrt(tau), spec, repeat)`` the standard errors use.
    """

    name: str
    rms: float
    tau: float
    n: int
    spec: float
    repeat: float = 0.0

    @property
    def n_eff(self) -> float:
        return self.n / self.tau

    @property
    def floor(self) -> float:
        return max(self.spec, self.repeat)

    @property
    def sigma_eff(self) -> float:
        return max(self.rms * np.sqrt(self.tau), self.floor)

    @property
    def floored(self) -> bool:
        return self.rms * np.sqrt(self.tau) < self.floor

    def to_json_dict(self) -> dict:
        d = {"rms_mm": self.rms, "tau": self.tau, "n": self.n, "n_eff": self.n_eff,
             "spec_mm": self.spec, "sigma_eff_mm": self.sigma_eff,
             "floored_at_spec": bool(self.floored)}
        if self.repeat > 0.0:
            d["repeat_noise_mm"] = self.repeat
            d["floored_at"] = ("repeats" if self.repeat > self.spec else "spec") \
                if self.floored else "none"
        return d


def setup_noise(obs, residual_mm: np.ndarray) -> list[SetupNoise]:
    """Per set-up (``obs.setup_names`` order, then the set-ups without nuisance, one per
    block) the noise of an unweighted post-fit residual vector (m,), mm.

    The autocorrelation time of a set-up of several circles is the readings-weighted mean
    of its circles' (each circle is a path of its own); pose data have none (1: static
    poses, the correlation of the points of a pose is handled by clustering by pose,
    :func:`~dbbcal.identification.combinations.combination_std_hac`). Position data
    (``xy``/``xyz``) get the same floor (the constant term of the bar's specification);
    pose data the noise of their instrument (``noise_floor_mm``: its ``noise_mm`` or the
    kind's default). Where the campaign has repeated circles the floor is also their
    measured noise (:func:`repeat_noise`).
    """
    out: list[SetupNoise] = []
    rep = repeat_noise(obs)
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
            # component-major rows (xy/xyz): the autocorrelation of each component's path;
            # static poses run along no path (their order in the file means nothing): 1,
            # their correlation within a pose is in the pose clusters of the standard errors
            t = 1.0 if b.kind == "pose" else np.mean(
                [autocorrelation_time(e[j * b.n_samples:(j + 1) * b.n_samples])
                 for j in range(nc)])
            taus.append(t)
            ns.append(e.size)
            parts.append(e)
            readings.append(meas[rs] if b.reads_along else np.zeros(1))
        e = np.concatenate(parts)
        n = int(e.size)
        tau = float(np.average(taus, weights=ns))
        dbb = any(isinstance(obs.blocks[i], DbbBlock) for i in members)
        spec = bar_spec_mm(np.concatenate(readings))
        for i in members:                    # pose data: the instrument's stated noise
            spec = max(spec, float(getattr(obs.blocks[i], "noise_floor_mm", 0.0)))
        out.append(SetupNoise(name=name, rms=float(np.sqrt(np.mean(e * e))), tau=tau, n=n,
                              spec=spec,
                              repeat=rep.for_setup(name) if rep is not None and dbb else 0.0))
    return out
