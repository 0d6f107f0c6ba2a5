"""The judgements of ``dbbcal verify`` beside the figures of
:mod:`dbbcal.workflow.verification`: whether before and after hold the same kinds of
measurement, what got worse, and the ISO 9283 pose figures of a repeated-pose file.
"""

from __future__ import annotations

import os

from dbbcal.errors import InputError
from dbbcal.metrology.iso9283 import iso9283, read_iso9283_csv

__all__ = ["check_comparable", "iso9283_figures", "worse_after"]

def check_comparable(after, before) -> None:
    """:class:`~dbbcal.errors.InputError` when ``after`` holds circle tests (or
    interferometer runs) and ``before`` none to compare them with (both
    :class:`~dbbcal.workflow.verification.VerificationInputs`; ``before`` may be None)."""
    if before is None:
        return
    for what, a, b in (("circle tests", after.circles, before.circles),
                       ("interferometer runs", after.lines, before.lines),
                       ("ISO 9283 pose files", after.poses, before.poses)):
        if a and not b:
            raise InputError(f"--before: no {what} to compare the AFTER measurements with; "
                             "give the same kind of measurement before and after")


def iso9283_figures(path: str | os.PathLike) -> dict:
    """ISO 9283 pose accuracy / repeatability AP, RP per pose and distance accuracy /
    repeatability AD, RD of a repeated-pose CSV (docs/formats.md), mm."""
    return iso9283(read_iso9283_csv(path))


def worse_after(results: dict) -> list[str]:
    """What is worse after than before in ``results`` (the figures of
    :func:`~dbbcal.workflow.verification.evaluate_verification`): one sentence per judged
    class that got worse (the verdict's: circles' RE and G, the spread of RE, each
    interferometer axis's range and std, the poses' AP and RP), [] when nothing."""
    return [c["warning"] for c in results.get("judged", []) if c["worse"]]
