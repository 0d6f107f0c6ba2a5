"""The changes of a calibration's circle figures, the figures that do not flatter first
(results.json ``headline`` and the headline of the report).

Per direction (CCW, CW): mean ISO 230-4 G and paper RE before (measured) and after
(predicted), how many circles got worse; the hysteresis H of the set-ups; the part of the
RE change that is re-centring (the eccentric part ``RE - G``: RE includes the offset of the
centre ball, G does not, so ``RE_b - RE_a = (G_b - G_a) + ((RE_b - G_b) - (RE_a - G_a))``,
the second term being what the new centre ball alone changes; reported as the change
after minus before, negative when re-centring lowers RE); and, where held-out
predictions exist, the same figures over the held-out circles only.
"""

from __future__ import annotations

import numpy as np

from dbbcal.workflow.verdict import change_pct, is_worse

__all__ = ["circle_figure_changes"]


def _mean(v) -> float | None:
    v = [x for x in v if x is not None]
    return float(np.mean(v)) if v else None


def _block(outs) -> dict:
    gb = [o.g_before_mm for o in outs]
    ga = [o.g_after_mm for o in outs]
    rb = [o.re_before_mm for o in outs]
    ra = [o.re_after_mm for o in outs]
    worse_g = [o.name for o in outs if is_worse(o.g_before_mm, o.g_after_mm)]
    worse_re = [o.name for o in outs if is_worse(o.re_before_mm, o.re_after_mm)]
    recentring = None if not outs else float(
        np.mean([(o.re_after_mm - o.g_after_mm) - (o.re_before_mm - o.g_before_mm)
                 for o in outs]))
    return {"circles": len(outs),
            "G_mean_before_mm": _mean(gb), "G_mean_after_mm": _mean(ga),
            "G_change_pct": change_pct(_mean(gb), _mean(ga)),
            "RE_mean_before_mm": _mean(rb), "RE_mean_after_mm": _mean(ra),
            "RE_change_pct": change_pct(_mean(rb), _mean(ra)),
            "G_worse": worse_g, "RE_worse": worse_re,
            "recentring_part_of_RE_change_mm": recentring,
            # deprecated (CHANGELOG.md): the same with the opposite sign
            "recentring_share_of_RE_change_mm": None if recentring is None else -recentring}


def circle_figure_changes(outcomes, setups) -> dict:
    """Headline figures (mm) of :func:`~dbbcal.workflow.outcomes.circle_outcomes` and
    :func:`~dbbcal.workflow.outcomes.group_setups`.

    Returns ``{"by_direction": {"ccw": block, "cw": block}, "all": block,
    "held_out": block or None, "after_source": text, "H_mean_before_mm",
    "H_mean_after_mm", "H_worse"}``; a block holds the means of G and RE before/after,
    their signed changes (``G_change_pct``, ``RE_change_pct``), the circles that got
    worse in each, and the mean re-centring part of the RE change (after minus before:
    negative when re-centring lowers RE). What got worse, as sentences, is the
    verdict's (:mod:`dbbcal.workflow.verdict`; the calibration's outcomes add it as
    ``worse_first``).
    """
    by_dir = {d: _block([o for o in outcomes if o.direction == d]) for d in ("ccw", "cw")}
    by_dir = {d: b for d, b in by_dir.items() if b["circles"]}
    held = [o for o in outcomes if o.held_out]
    hb = [s.H_before_mm for s in setups if s.H_before_mm is not None]
    ha = [s.H_after_mm for s in setups if s.H_after_mm is not None]
    h_worse = [s.name for s in setups if s.H_before_mm is not None
               and is_worse(s.H_before_mm, s.H_after_mm)]
    sources = sorted({o.after_source for o in outcomes})
    return {"by_direction": by_dir, "all": _block(list(outcomes)),
            "held_out": _block(held) if held else None,
            "after_source": "; ".join(sources),
            "H_mean_before_mm": _mean(hb), "H_mean_after_mm": _mean(ha), "H_worse": h_worse}
