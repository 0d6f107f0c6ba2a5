"""Weights of a campaign that mixes kinds of readings: each kind by its own noise model.

Ball-bar deviations, interferometer readings and the positions of a laser tracker are
different instruments with different noise, and each leaves its own misfit (what the
geometric model cannot explain). One unweighted least squares over all of them would let
whichever has the most readings, or the largest numbers, decide. So a mixed campaign
(pose data beside circles or lines) is fitted twice:

1. with every reading weighted by its instrument's stated noise (the bar's constant
   accuracy :data:`~dbbcal.identification.noise.BAR_SPEC_CONSTANT_MM` for ball-bar,
   position and line readings; a pose set's ``noise_mm``, or its instrument kind's
   default);
2. with every noise group (a kind of circle reading, the lines, each pose set) weighted by
   its own noise measured on the first fit's residuals: the readings-weighted RMS of its
   set-ups' effective noise (:func:`~dbbcal.identification.noise.setup_noise`: residual
   RMS times the square root of its autocorrelation time, floored at the instrument's
   noise).

The second fit is the result; :func:`group_sigmas` gives the weights it used, which
``results.json`` records (``weights_by_kind_mm``). A campaign of one kind is fitted once,
as before.
"""

from __future__ import annotations

import numpy as np

from dbbcal.identification.noise import BAR_SPEC_CONSTANT_MM, setup_noise

__all__ = ["first_pass_sigmas", "group_of", "group_sigmas", "is_mixed"]


def is_mixed(campaign) -> bool:
    """True for pose data beside circles or lines (kinds with different instruments)."""
    return bool(getattr(campaign, "poses", None)) and bool(campaign.circles or campaign.lines)


def group_of(block) -> str:
    """The noise group of a block: its kind (``dbb``, ``xy``, ``xyz``, ``axis``) or, for pose
    data, ``pose:SET`` (each pose set is its own instrument)."""
    return f"pose:{block.pose_set}" if block.kind == "pose" else block.kind


def first_pass_sigmas(campaign) -> dict[str, float]:
    """Every noise group's stated noise, mm (1 sigma per reading)."""
    out = {k: BAR_SPEC_CONSTANT_MM for k in ("dbb", "xy", "xyz", "axis")}
    for s in campaign.poses:
        out[f"pose:{s.name}"] = float(s.noise_mm)
    return out


def group_sigmas(obs, residual_mm: np.ndarray) -> dict[str, float]:
    """``{noise group: sigma (mm)}`` from an unweighted residual (m,): the readings-weighted
    RMS of the effective noise of the group's set-ups."""
    group_of_setup = {}
    for b in obs.blocks:
        group_of_setup[b.setup] = group_of(b)
        group_of_setup[b.name] = group_of(b)
    acc: dict[str, list[float]] = {}
    for n in setup_noise(obs, residual_mm):
        g = group_of_setup[n.name]
        acc.setdefault(g, [0.0, 0.0])
        acc[g][0] += n.n * n.sigma_eff ** 2
        acc[g][1] += n.n
    return {g: float(np.sqrt(s / max(c, 1))) for g, (s, c) in acc.items()}
