"""A family as an extension of the observation model (IDENTIFICATION.md A).

:class:`FamilyExtension` binds a family specification (:mod:`.spec`) to an observation
model: its basis ``B`` (N, n, k) over the model's stacked samples is computed once from
the joints and the blocks' contexts; ``dq = B x`` is added to the joints before the
forward kinematics and the position columns are the joint Jacobian at the effective joints
contracted with ``B`` (exact: ``B`` does not depend on the parameters).
"""

from __future__ import annotations

import numpy as np

from dbbcal.identification.blocks import DbbBlock
from dbbcal.identification.context import stack_contexts
from dbbcal.identification.extensions import basis_columns, basis_offsets
from dbbcal.identification.families.choose import choose_families
from dbbcal.identification.identifiability import characteristic_length

__all__ = ["FamilyExtension", "family_extensions_for", "model_context"]


def model_context(obs):
    """The stacked :class:`~dbbcal.identification.context.SampleContext` of an
    observation model's blocks (None when no block has one)."""
    ctx = [getattr(b, "context", None) for b in obs.blocks]
    if all(c is None for c in ctx):
        return None
    return stack_contexts(ctx, [b.n_samples for b in obs.blocks], obs.robot.n_joints)


class FamilyExtension:
    """A family specification bound to an observation model's samples.

    Parameters
    ----------
    spec:
        A family specification (:class:`~.spec.ComplianceFamily`, ...).
    """

    group = "family"
    offsets_from_basis = True
    """Linear in :attr:`basis` pose by pose (the full-rate paths take its rows)."""

    def __init__(self, spec):
        self.spec = spec
        self.name = spec.name
        self.names = tuple(spec.names)
        self.basis: np.ndarray | None = None

    def __repr__(self) -> str:
        return f"FamilyExtension({self.name!r}, {len(self.names)} parameters)"

    def start(self) -> np.ndarray:
        return np.zeros(len(self.names))

    def unit_mm(self, length_scale_mm: float) -> np.ndarray:
        """(k,) mm-equivalent of one unit: the RMS joint offset of the unit over the
        samples (rad) times L_c; a unit that moves nothing counts as 1 mm (its column is
        zero, so its scale does not matter)."""
        if self.basis is None:
            return np.full(len(self.names), 1e-6 * float(length_scale_mm))
        rms = np.sqrt(np.mean(np.sum(self.basis ** 2, axis=1), axis=0))
        return np.where(rms > 0, rms * float(length_scale_mm), 1.0)

    def bind(self, obs) -> None:
        self.basis = np.ascontiguousarray(self.spec.basis(obs.robot, obs.q, model_context(obs)))

    def with_spec(self, spec, obs) -> FamilyExtension:
        """The same extension (its names unchanged) with another specification of the
        same size, bound to ``obs`` (e.g. the lost motion's torque weights once the
        compliance is known)."""
        if tuple(spec.names) != self.names:
            raise ValueError("with_spec: the parameter names must not change.")
        self.spec = spec
        self.bind(obs)
        return self

    def joint_offsets(self, x) -> np.ndarray | None:
        """(N, n) joint offsets ``B x`` at the values ``x`` (k,), rad (mm for a prismatic
        joint); None when every value is 0 (:func:`~dbbcal.identification.extensions.
        basis_offsets`)."""
        return basis_offsets(self.basis, x)

    def position_columns(self, x, state) -> np.ndarray:
        return basis_columns(state.joint_jacobian(), self.basis)      # (3, k, N)


def family_extensions_for(robot, blocks, options) -> list[FamilyExtension]:
    """The family extensions a campaign's ``blocks`` are tried with
    (:func:`~dbbcal.identification.families.choose.choose_families` on their stacked
    joints and contexts; the servo's on the ball-bar samples with a known velocity)."""
    if not blocks:
        return []
    q = np.concatenate([b.q for b in blocks])
    ctx = [getattr(b, "context", None) for b in blocks]
    context = (None if all(c is None for c in ctx) else
               stack_contexts(ctx, [b.n_samples for b in blocks], robot.n_joints))
    dynamic = np.concatenate([np.full(b.n_samples, isinstance(b, DbbBlock)) for b in blocks])
    lc = characteristic_length(robot.fk_positions(q))
    return [FamilyExtension(s) for s in choose_families(robot, q, context, lc, options,
                                                        dynamic_rows=dynamic)]
