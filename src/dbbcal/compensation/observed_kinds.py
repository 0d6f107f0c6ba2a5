"""What a campaign observed: the kinds of its readings, as the calibrated model's metadata
``observation_kinds`` records them (``compensate`` reads them to decide whether the data
measured the tool's orientation)."""

from __future__ import annotations

import numpy as np

__all__ = ["observation_kinds"]


def observation_kinds(campaign) -> list[str]:
    """Sorted observation kinds of a campaign's tests (``dbb``, ``xy``, ``xyz``, ``axis``,
    and for pose data ``pose`` or ``pose-position``): the model metadata's
    ``observation_kinds``, which tells ``compensate`` whether the data measured
    orientation. Of these only ``pose`` does: a pose set whose poses each measured at
    least three tool points off one line (their positions fix the tool frame's
    orientation); a set of one point (or collinear points) is ``pose-position``."""
    kinds = {c.kind for c in campaign.circles} | {ln.kind for ln in campaign.lines}
    for s in getattr(campaign, "poses", ()):
        kinds.add("pose" if _orientation_seen(s, campaign.tool_points) else "pose-position")
    return sorted(kinds)


def _orientation_seen(pose_set, tool_points) -> bool:
    """True when every pose of the set measured three or more tool points off one line."""
    idx = pose_set.pose_index()
    for k in range(len(pose_set.pose_names())):
        names = sorted({pose_set.points[i] for i in np.flatnonzero(idx == k)})
        if len(names) < 3:
            return False
        p = np.array([tool_points[n] for n in names], dtype=float)
        if np.linalg.matrix_rank(p[1:] - p[0], tol=1e-6 * max(1.0, float(np.abs(p).max()))) < 2:
            return False
    return True
