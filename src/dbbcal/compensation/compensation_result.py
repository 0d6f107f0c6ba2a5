"""The result of a compensation: corrected joint commands, what remains, and why not.

:class:`CompensationResult` is what :func:`dbbcal.compensation.joint_correction.compensate_poses`
and :func:`~dbbcal.compensation.joint_correction.compensate_program` return (N targets of
an n-joint robot).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dbbcal.reprs import compact_repr

__all__ = ["CompensationResult"]


@dataclass
class CompensationResult:
    """Corrected joint commands for N targets.

    Attributes
    ----------
    q:
        (N, n) corrected joint commands, rad.
    q_nominal:
        (N, n) the commands before correction (the seeds), rad.
    pos_err_mm:
        (N,) remaining distance between the calibrated model's tool point at ``q`` and
        the target, mm.
    rot_err_rad:
        (N,) remaining orientation error, rad (0 for position-only targets).
    ok:
        (N,) True where the point was corrected to the tolerances and passed the safety
        checks (:data:`SINGULAR_TOL`, ``max_correction_deg``, :data:`CORRECTION_RATIO`).
    reasons:
        (N,) "" where ok, else why not ("out of reach", "joint limit", "near a
        singularity", "correction ... exceeds", ...).
    names:
        (N,) point labels (given, or "#i").
    sigma_min:
        (N,) smallest singular value of the scaled joint Jacobian (of what was matched)
        at the seed, dimensionless (see :data:`SINGULAR_TOL`).
    needed_rad:
        (N,) norm of the minimum-norm linear estimate ``J^+ e`` of the correction, rad
        (prismatic joints counted in units of the rotation weight).
    position_only:
        Whether only the tool-point position was matched.
    """

    __repr__ = compact_repr

    q: np.ndarray
    q_nominal: np.ndarray
    pos_err_mm: np.ndarray
    rot_err_rad: np.ndarray
    ok: np.ndarray
    reasons: list[str]
    names: list[str]
    sigma_min: np.ndarray | None = None
    needed_rad: np.ndarray | None = None
    position_only: bool = False

    @property
    def corrections(self) -> np.ndarray:
        """(N, n) per-joint corrections ``q - q_nominal``, rad."""
        return self.q - self.q_nominal

    @property
    def failures(self) -> list[tuple[int, str, str]]:
        """``(index, name, reason)`` of every point that could not be corrected."""
        return [(int(i), self.names[i], self.reasons[i]) for i in np.flatnonzero(~self.ok)]

    @classmethod
    def concatenate(cls, parts: list[CompensationResult]) -> CompensationResult:
        """One result of consecutive batches."""
        def cat(attr):
            vals = [getattr(p, attr) for p in parts]
            return None if any(v is None for v in vals) else np.concatenate(vals)

        return cls(q=cat("q"), q_nominal=cat("q_nominal"), pos_err_mm=cat("pos_err_mm"),
                   rot_err_rad=cat("rot_err_rad"), ok=cat("ok"),
                   reasons=[r for p in parts for r in p.reasons],
                   names=[n for p in parts for n in p.names], sigma_min=cat("sigma_min"),
                   needed_rad=cat("needed_rad"),
                   position_only=bool(parts and parts[0].position_only))

    def summary(self) -> str:
        """One paragraph for a terminal."""
        n = self.ok.size
        bad = self.failures
        corr = np.degrees(np.abs(self.corrections[self.ok])).max() if np.any(self.ok) else 0.0
        text = (f"{n - len(bad)} of {n} point(s) corrected"
                f"{' (position only)' if self.position_only else ''}; largest joint "
                f"correction {corr:.6g} deg; largest remaining position error "
                f"{float(self.pos_err_mm[self.ok].max()) if np.any(self.ok) else 0.0:.3g} mm")
        if bad:
            shown = ", ".join(f"{nm} ({why})" for _, nm, why in bad[:10])
            text += f"; not corrected: {shown}" + (" ..." if len(bad) > 10 else "")
        return text
