"""The base class of every observation block (:mod:`dbbcal.identification.blocks`,
:mod:`dbbcal.identification.pose_block`): what a block of readings of one set-up holds
and the interface the solvers use.

It stands apart from the kinds it serves so that the pose block and the other kinds'
module (which builds the pose blocks of a campaign) do not import each other.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from dbbcal.errors import InputError

__all__ = ["ObservationBlock"]


class ObservationBlock:
    """The readings of one set-up (a circle or an interferometer line); see the
    subclasses.

    Attributes common to every kind: ``name`` (set-up name, used in the nuisance names),
    ``q`` (N, n) joint values of the samples (rad), ``measured`` the readings (mm),
    ``sigma_mm`` the standard deviation of one reading (residual weight 1/sigma) and
    ``setup`` (blocks of one set-up share its nuisance; every kind but ``dbb`` is its own
    set-up) and ``context`` (a :class:`~dbbcal.identification.context.SampleContext` of
    its samples: time, velocity, approach directions, payload; None: static, nothing
    known), which the parameter families use.
    """

    kind: ClassVar[str] = ""
    n_comp: ClassVar[int] = 1
    """Rows per sample."""
    reads_along: ClassVar[bool] = False
    """True when the reading is a scalar along a direction per pose (dbb, axis)."""
    uses_bar_length: ClassVar[bool] = False
    """True when the shared bar-length offset enters the reading (dbb)."""

    name: str
    q: np.ndarray
    measured: np.ndarray
    sigma_mm: float
    setup: str
    context = None

    def _check(self) -> None:
        """Shapes, finiteness and sigma (called by every subclass after its fields)."""
        self.q = np.asarray(self.q, dtype=float)
        self.measured = np.asarray(self.measured, dtype=float)
        n = self.q.shape[0]
        want = (n,) if self.n_comp == 1 else (n, self.n_comp)
        if self.measured.shape != want:
            raise InputError(f"set-up {self.name!r}: {self.kind} data have shape "
                             f"{self.measured.shape}; expected {want} for {n} joint samples.")
        if not np.all(np.isfinite(self.measured)):
            raise InputError(f"set-up {self.name!r}: the readings contain NaN or inf; remove "
                             "those samples.")
        if not (np.isfinite(self.sigma_mm) and self.sigma_mm > 0):
            raise InputError(f"set-up {self.name!r}: sigma_mm must be positive.")
        ctx = self.context
        if ctx is not None and (ctx.n_samples != n or ctx.approach.shape[1] != self.q.shape[1]):
            raise InputError(f"set-up {self.name!r}: its context has {ctx.n_samples} samples "
                             f"of {ctx.approach.shape[1]} joints; the block has {n} of "
                             f"{self.q.shape[1]}.")

    @property
    def n_samples(self) -> int:
        return int(self.q.shape[0])

    @property
    def n_rows(self) -> int:
        return self.n_samples * self.n_comp

    def nuisance_names(self) -> list[str]:
        """Names of this block's nuisance parameters ([] for none)."""
        return []

    def nuisance_start(self) -> np.ndarray:
        """Their starting (nominal) values, mm."""
        return np.zeros(0)

    def measured_rows(self) -> np.ndarray:
        """(n_rows,) measured values in residual-row order (component-major)."""
        return self.measured

    def predict(self, p: np.ndarray, nu: np.ndarray, d_l):
        """Predicted readings from the (3, N) positions ``p`` (mm), this block's nuisance
        values ``nu`` and the shared bar offset ``d_l`` (mm).

        Returns ``(pred (n_rows,), g)`` with ``g`` (3, N) the direction each scalar
        reading is taken along (d reading / d p), None for position readings.
        """
        raise NotImplementedError

    def kinematic_rows(self, jac: np.ndarray, g) -> np.ndarray:
        """(n_rows, P) d reading / d params from the (3, P, N) position Jacobian."""
        return (g[:, None, :] * jac).sum(axis=0).T

    def nuisance_rows(self, g) -> np.ndarray:
        """(n_rows, k) d reading / d (this block's nuisance)."""
        return np.zeros((self.n_rows, 0))
