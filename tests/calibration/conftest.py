"""Shared fixtures: the paper's campaign joints computed once per session.

OpenBLAS's threads oversubscribe a busy 2-core machine (small dense SVDs then take
100x longer); the identification tests are single-threaded by design, so the thread count
is pinned here before numpy is imported (it has no effect if numpy already was).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from dataclasses import replace

import numpy as np
import pytest

import dbbcal
from dbbcal.calibration.paper import paper_campaign

SAMPLES = 36  # per circle in the tests (10 deg steps); the benchmark uses 360


@pytest.fixture(scope="session")
def epson():
    return dbbcal.load_robot("epson-c4-a901")


@pytest.fixture(scope="session")
def paper_base(epson):
    """The 30-circle campaign (dbb kind, nominal data) with its nominal joints."""
    return paper_campaign(robot=epson, samples=SAMPLES, kind="dbb").resolved()


def campaign_from(base, true_robot, kind: str, centre_offsets_mm=None, noise_mm: float = 0.0,
                  rng=None):
    """The base campaign's joints, with the data ``true_robot`` produces (noise-free unless
    ``noise_mm`` and ``rng``), as a new Campaign of ``kind`` dbb / xy / xyz."""
    from dbbcal.metrology.circle_io import CircleData

    circles = []
    for k, c in enumerate(base.circles):
        p = true_robot.fk_positions(c.joints_rad)
        if kind == "dbb":
            cen = c.centre_mm + (0 if centre_offsets_mm is None else centre_offsets_mm[k])
            dev = np.linalg.norm(p - cen, axis=1) - base.bar_length_mm
            if noise_mm:
                dev = dev + rng.normal(0.0, noise_mm, dev.shape)
            data = CircleData(angle_deg=c.data.angle_deg, deviation_mm=dev,
                              joints_deg=c.data.joints_deg)
        else:
            xyz = p[:, :2] if kind == "xy" else p
            if noise_mm:
                xyz = xyz + rng.normal(0.0, noise_mm, xyz.shape)
            data = CircleData(angle_deg=c.data.angle_deg, xyz_mm=xyz.copy(),
                              joints_deg=c.data.joints_deg)
        circles.append(replace(c, data=data))
    return replace(base, circles=circles)
