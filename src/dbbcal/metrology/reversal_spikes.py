"""The reversal spikes' terms of the ball-bar diagnosis at a given decay, for every joint
at once: what :mod:`~dbbcal.metrology.circle_signatures`' ``_start_transient`` and
``_spike_term`` give joint by joint, with the parts that do not depend on the decay
(which samples follow which reversal, by how much bar travel, with which sign) worked
out once. The spike-width search evaluates the terms at a dozen decays per diagnosis.

Every value is the bits of the joint-by-joint terms' (tested): each decay is
``exp(lag / w)`` of the same lag element (``-inf`` up to its reversal), each joint's
shape the same sum of its reversals' signed decays in the same order (a joint with fewer
reversals than another adds ``0.0 * decay = +0.0``, which leaves every sum as it was: a
sum that starts at +0 and adds signed non-negative decays is never -0), and its column
the run's sensitivity times that shape.
"""

from __future__ import annotations

import math

import numpy as np

from dbbcal.metrology.effect_ranking import EffectTerm

__all__ = ["ReversalSpikes"]

ARCSEC_PER_RAD = 60.0 * (180.0 * 60.0 / math.pi)
"""As :data:`~dbbcal.metrology.circle_signatures.ARCSEC_PER_RAD` (that module imports this)."""


def _fmt(values) -> str:
    _, v, s, u = values[0]
    return f"amplitude {v:+.3g} {u} (s.e. {s:.2g})"


class ReversalSpikes:
    """The spikes of ``runs`` (RunSignals with sensitivities) at their reversals ``revs``
    (per run: joint, 1-based -> reversal samples), each joint's spike against its new
    direction of motion (``directions`` per run, (N, n) +1/-1), for the 0-based
    ``joints`` that reverse somewhere; ``travels`` per run the bar travel (N,) rad."""

    def __init__(self, runs, travels, revs, directions, joints) -> None:
        self.runs = runs
        self.joints = [j for j in joints if any(r.get(j + 1) for r in revs)]
        self.lags, self.rows, self.coefs = [], [], []
        for travel, by_joint, run, direction in zip(travels, revs, runs, directions,
                                                    strict=True):
            index = np.array(sorted({-1}.union(*by_joint.values())))
            start = np.where(index >= 0, travel[np.maximum(index, 0)], 0.0)
            after = np.arange(travel.size)[None, :] > index[:, None]
            self.lags.append(-np.where(after, travel[None, :] - start[:, None], np.inf))
            slot = {int(i): m for m, i in enumerate(index)}
            per_joint = [by_joint.get(j + 1, []) for j in self.joints]
            depth = max(map(len, per_joint), default=0)
            rows = np.zeros((depth, len(self.joints)), dtype=int)
            coefs = np.zeros((depth, len(self.joints)))
            for c, (j, samples) in enumerate(zip(self.joints, per_joint, strict=True)):
                for m, i in enumerate(samples):
                    rows[m, c] = slot[i]
                    coefs[m, c] = -direction[min(i + 1, run.n - 1), j]
            self.rows.append(rows)
            self.coefs.append(coefs)
        self.sens = [r.sensitivity_mm_per_rad[:, self.joints].T for r in runs]
        self.n = sum(r.n for r in runs)

    def terms(self, width_rad: float) -> tuple[EffectTerm, list[EffectTerm]]:
        """(the start transient, the spike term of each of :attr:`joints`) decaying over
        ``width_rad`` rad of bar travel."""
        start = np.zeros((self.n, len(self.runs)))
        spikes = []
        first = 0
        for k, (lag, rows, coefs, sens) in enumerate(zip(self.lags, self.rows, self.coefs,
                                                         self.sens, strict=True)):
            decays = np.exp(lag / width_rad)
            size = lag.shape[1]
            start[first:first + size, k] = decays[0]          # index -1: the first sample
            shape = np.zeros((len(self.joints), size))
            for row, coef in zip(rows, coefs, strict=True):
                shape += coef[:, None] * decays[row]
            spikes.append(sens * shape)
            first += size
        start_term = EffectTerm("start", "start transient", start,
                                tuple((f"run {k + 1}", "µm", 1e3) for k in range(len(self.runs))),
                                "a transient decaying from the first sample", nuisance=True)
        columns = np.concatenate(spikes, axis=1).T
        how = (f"a transient against the new direction at each reversal of the joint, "
               f"decaying over {math.degrees(width_rad):g} deg of bar travel, mapped through "
               "the joint's Jacobian")
        return start_term, [
            EffectTerm(f"spikes:{j + 1}", "reversal spikes", columns[:, [c]],
                       (("amplitude", "arcsec", ARCSEC_PER_RAD),), how, joint=j + 1,
                       summary=_fmt)
            for c, j in enumerate(self.joints)]
