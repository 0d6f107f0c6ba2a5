"""The result of :func:`dbbcal.verify`: figures of measurements taken after compensation,
against before and, with a calibration, against its prediction (the layout of
``dbbcal verify --json``, docs/formats.md)."""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from dbbcal.fileio import atomic_write_text, json_safe, json_text, prepare_output_dir
from dbbcal.plots import figures as F
from dbbcal.workflow.verdict import CHANGE_SIGN_NOTE, format_change

if TYPE_CHECKING:
    from dbbcal.workflow.verification import VerificationInputs

__all__ = ["Verification"]


def _um(v: float | None) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{1e3 * v:.2f} um"


@dataclass(frozen=True, repr=False)
class Verification:
    """Figures of measurements taken after compensation, against before (:func:`dbbcal.verify`).

    ``results`` holds the figures as ``dbbcal verify --json`` prints them (docs/formats.md):
    ``circles``, ``summary``, ``interferometer``, ``poses``, ``judged`` (the classes the
    verdict judged), ``warnings`` and, with a calibration, the predictions and
    ``verdict``. Changes are signed (``change_pct``: negative when the error fell).
    """

    results: dict
    after: VerificationInputs | None = field(default=None)
    before: VerificationInputs | None = field(default=None)

    @property
    def circles(self) -> list[dict]:
        return list(self.results["circles"])

    @property
    def change_pct(self) -> float | None:
        """The signed change of the mean RE, % (negative: it fell)."""
        return self.results["summary"].get("change_pct")

    @property
    def improvement_pct(self) -> float | None:
        """Deprecated (use :attr:`change_pct`, the opposite sign)."""
        warnings.warn("Verification.improvement_pct is deprecated: use change_pct (negative "
                      "when the error fell)", DeprecationWarning, stacklevel=2)
        return self.results["summary"].get("improvement_pct")

    @property
    def warnings(self) -> list[str]:
        """Every warning: reading notes, each judged class that got worse, a model that did
        not deliver."""
        return list(self.results.get("warnings", []))

    @property
    def verdict(self) -> str | None:
        """With a calibration: ``"as predicted"``, ``"did not deliver"`` or ``"better than
        predicted"`` (the mean figures against the prediction); else None."""
        return self.results.get("verdict")

    def __repr__(self) -> str:
        s = self.results["summary"]
        text = f"Verification({len(self.results['circles'])} circle(s)"
        if "re_mean_after_mm" in s:
            text += f", mean RE after {_um(s['re_mean_after_mm'])}"
        if "re_mean_before_mm" in s:
            text += (f" (before {_um(s['re_mean_before_mm'])}, "
                     f"{format_change(s.get('change_pct'))})")
        if self.results["interferometer"]:
            text += f", {len(self.results['interferometer'])} interferometer axis/axes"
        if self.results.get("poses"):
            text += f", {len(self.results['poses'])} pose file(s)"
        if self.verdict:
            text += f", {self.verdict}"
        if self.warnings:
            text += f", {len(self.warnings)} warning(s)"
        return text + ")"

    def summary(self) -> str:
        lines = [repr(self), CHANGE_SIGN_NOTE]
        for c in self.results["circles"][:20]:
            before = (f" (before {_um(c['re_before_mm'])}, {format_change(c['change_pct'])})"
                      if "re_before_mm" in c else "")
            pred = (f", predicted {_um(c['re_predicted_mm'])} +- "
                    f"{_um(c['re_predicted_std_mm'])}: {c['verdict']}"
                    if c.get("re_predicted_mm") is not None else "")
            lines.append(f"  {c['name']:12s} RE {_um(c['re_after_mm'])}{before}{pred}, G "
                         f"{_um(c['G_after_mm'])}")
        for ax, e in self.results["interferometer"].items():
            before = (f" (before {_um(e['range_before_mm'])})" if "range_before_mm" in e
                      else "")
            lines.append(f"  axis {ax}: range {_um(e['range_after_mm'])}{before}, std "
                         f"{_um(e['std_after_mm'])}")
        lines += [f"warning: {w}" for w in self.results.get("warnings", [])]
        return "\n".join(lines)

    def to_json_dict(self) -> dict:
        return json_safe(self.results)

    def write(self, folder: str | os.PathLike, force: bool = False) -> dict[str, Path]:
        """Write ``results.json`` (these figures, as ``dbbcal verify --json`` prints them)
        into ``folder``; the report (``report.html``, ``figures/``) is
        :func:`dbbcal.write_report`'s, which calls this. Refuses a non-empty folder
        unless ``force``. Returns ``{"results.json": path}``."""
        out = prepare_output_dir(folder, force)
        return {"results.json": atomic_write_text(out / "results.json",
                                                  json_text(self.results, indent=2) + "\n",
                                                  force=True)}

    def plot(self):
        """RE per circle after (and before, when given), matplotlib figure."""
        c = self.results["circles"]
        before = [x.get("re_before_mm", math.nan) for x in c]
        return F.plane_bars([x["name"] for x in c], before, [x["re_after_mm"] for x in c],
                            title="Roundness error per circle (verification)")
