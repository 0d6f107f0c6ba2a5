"""The independent clusters of the readings when a campaign has pose data.

Every point measured at one pose shares the pose's joint errors (repeatability, the
drives' state), so the readings of a pose are not independent of each other while poses
are: for the cluster-robust covariance (:mod:`dbbcal.identification.uncertainty`) a pose
is a cluster, as a ball-bar set-up is. The poses are those the cross-validation holds out
together (:func:`~dbbcal.identification.cv_folds.pose_units`).
"""

from __future__ import annotations

import numpy as np

from dbbcal.identification.combinations import _setup_rows
from dbbcal.identification.cv_folds import pose_units
from dbbcal.identification.pose_block import PoseBlock

__all__ = ["clusters"]


def clusters(obs) -> list[tuple[str, np.ndarray]]:
    """``(name, residual rows)`` of the independent clusters: every set-up but the pose
    data's stations and blocks, then every pose (:func:`pose_units`)."""
    poses = pose_units(obs)
    if not poses:
        return _setup_rows(obs)
    skip = {b.name for b in obs.blocks if isinstance(b, PoseBlock)}
    skip |= {name for name, _, members in obs._setups
             if isinstance(obs.blocks[members[0]], PoseBlock)}
    return [(n, r) for n, r in _setup_rows(obs) if n not in skip] + poses
