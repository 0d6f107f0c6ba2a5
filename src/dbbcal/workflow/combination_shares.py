"""What each fitted combination does to each circle: its share of the circle's predicted
change of shape.

A calibration by the default rule (:mod:`dbbcal.identification.default_fit`) fits a few
*combinations* of the kinematic parameters, each a direction ``v_i`` of the scaled
parameter space with a value ``z_i`` (mm-equivalent). To first order, combination ``i``
changes the readings of the campaign by ``c_i = J (v_i s) z_i`` (J the reading Jacobian
of the nominal model, s the column scale), mm. What a re-centred circle shows of it is
what its set-up's centre ball cannot absorb: ``c_i`` with the set-up's centre columns
projected out (in the weighted least-squares metric of the fit). For each circle the
share of combination ``i`` is ``||c_i||^2 / sum_j ||c_j||^2`` over its rows: the shares
of the individual contributions, which add to 1; they ignore the cross terms of
combinations that act on the same pattern, so they say which combination shapes a circle,
not an exact variance decomposition. A linear estimate, as the combinations themselves
(the non-linear change differs at second order in the parameter change, far below the
readings' resolution for changes of a few tenths of a millimetre).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.identify import campaign_extensions
from dbbcal.identification.observations import ObservationModel

__all__ = ["CombinationShare", "combination_shares"]


@dataclass(frozen=True)
class CombinationShare:
    """Combination ``combination`` (1-based, as in results.json ``trust.combinations``) on
    one circle: ``rms_mm`` the RMS of its re-centred contribution to the readings, mm,
    and ``share`` (0..1) of the circle's summed squares."""

    combination: int
    rms_mm: float
    share: float

    def to_json_dict(self) -> dict:
        return {"combination": self.combination, "rms_mm": self.rms_mm, "share": self.share}


def combination_shares(result, campaign) -> dict[str, list[CombinationShare]]:
    """``{circle name: [CombinationShare per fitted combination]}`` of ``result`` (a
    :class:`~dbbcal.identification.identify.CalibrationResult` of the default rule) on
    ``campaign``; {} when no combination was fitted or applied (the noise rule fits
    parameters, not combinations)."""

    fit = getattr(result, "combination_fit", None)
    if (fit is None or not fit.applied or not fit.k or fit.z is None
            or not campaign.circles):
        return {}

    camp = campaign.resolved()
    nominal = camp.robot
    cols = np.array([nominal.param_names.index(n) for n in fit.names
                     if n in nominal.param_index], dtype=int)
    obs = ObservationModel(nominal, blocks_from_campaign(camp), columns=cols,
                           extensions=campaign_extensions(camp))
    # the combinations' loadings on the parameter families' parameters have no column
    # here: a family moves the joints, not the geometry the shares are of
    known = set(obs.param_names)
    geo = [j for j, n in enumerate(fit.names) if n in known]
    if [fit.names[j] for j in geo] != list(obs.param_names):
        return {}
    _, jk, jn = obs.jacobians(obs.x0(), obs.nuisance0)
    k = int(fit.k)
    step = fit.basis.physical(k)[geo] * np.asarray(fit.z, float)[None, :k]   # (P, k)
    contrib = jk @ step                                   # (m, k), weighted
    groups, _ = obs.nuisance_groups()
    for rows, c in groups:
        if c.size:
            q, _ = np.linalg.qr(jn[rows][:, c])
            contrib[rows] -= q @ (q.T @ contrib[rows])
    contrib /= obs.weights[:, None]                       # mm
    by_block = [obs.block_residuals(contrib[:, i]) for i in range(k)]
    out: dict[str, list[CombinationShare]] = {}
    for c in camp.circles:
        parts = [by_block[i][c.name] for i in range(k)]
        ss = np.array([float(p @ p) for p in parts])
        total = float(ss.sum())
        out[c.name] = [CombinationShare(i + 1, float(np.sqrt(ss[i] / max(parts[i].size, 1))),
                                        float(ss[i] / total) if total > 0 else 0.0)
                       for i in range(k)]
    return out
