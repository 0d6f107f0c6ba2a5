"""The judgements of ``dbbcal verify`` beside the figures of
:mod:`dbbcal.workflow.verification`: whether before and after hold the same kinds of
measurement, what got worse, and the ISO 9283 pose figures of a repeated-pose file.
"""

from __future__ import annotations

import os

from dbbcal.errors import InputError

__all__ = ["check_comparable", "iso9283_figures", "worse_after"]


def check_comparable(after, before) -> None:
    """:class:`~dbbcal.errors.InputError` when ``after`` holds circle tests (or
    interferometer runs) and ``before`` none to compare them with (both
    :class:`~dbbcal.workflow.verification.VerificationInputs`; ``before`` may be None)."""
    if before is None:
        return
    if (after.circles and not before.circles) or (after.lines and not before.lines):
        raise InputError("--before: " + ("no circle tests" if after.circles and not
                                         before.circles else "no interferometer runs")
                         + " to compare the AFTER measurements with; give the same kind of "
                         "measurement before and after")


def iso9283_figures(path: str | os.PathLike) -> dict:
    """ISO 9283 pose accuracy / repeatability AP, RP per pose and distance accuracy /
    repeatability AD, RD of a repeated-pose CSV (docs/formats.md), mm."""
    from dbbcal.metrology.iso9283 import iso9283, read_iso9283_csv

    return iso9283(read_iso9283_csv(path))


def worse_after(results: dict) -> list[str]:
    """What is worse after than before in ``results`` (the figures of
    :func:`~dbbcal.workflow.verification.evaluate_verification`): the mean roundness
    error, each interferometer axis's range; one sentence each, [] when nothing."""
    out = []
    s = results["summary"]
    if "re_mean_before_mm" in s and s["re_mean_after_mm"] > s["re_mean_before_mm"]:
        out.append(f"mean RE {1e3 * s['re_mean_after_mm']:.2f} um after > "
                   f"{1e3 * s['re_mean_before_mm']:.2f} um before")
    for name, e in results["interferometer"].items():
        if "range_before_mm" in e and e["range_after_mm"] > e["range_before_mm"]:
            out.append(f"{name} range {1e3 * e['range_after_mm']:.2f} um after > "
                       f"{1e3 * e['range_before_mm']:.2f} um before")
    return out
