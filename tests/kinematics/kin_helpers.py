"""Shared helpers of the kinematics tests: random joint values and models."""

from __future__ import annotations

import numpy as np

import dbbcal


def finite_limits(model) -> tuple[np.ndarray, np.ndarray]:
    lo = np.maximum(np.where(np.isfinite(model.limits[:, 0]), model.limits[:, 0], -np.pi), -np.pi)
    hi = np.minimum(np.where(np.isfinite(model.limits[:, 1]), model.limits[:, 1], np.pi), np.pi)
    return lo, hi


def random_q(model, n: int, rng) -> np.ndarray:
    lo, hi = finite_limits(model)
    return rng.uniform(lo, hi, (n, model.n_joints))


def perturbed_model(name: str, rng, scale: float = 0.01):
    """A preset with every parameter moved (so no term of the chain is exactly zero)."""
    model = dbbcal.load_robot(name)
    return model.with_params(model.params + rng.normal(0.0, scale, model.params.size))


def custom_models():
    """Models exercising every convention, a prismatic joint and base/tool transforms."""
    from dbbcal.kinematics.model import Joint, RobotModel

    mixed = RobotModel(
        (Joint("dh", theta=0.1, d=300.0, a=50.0, alpha=np.pi / 2),
         Joint("hayati", theta=0.2, a=400.0, alpha=0.01, d=None, beta=0.02),
         Joint("mdh", theta=-0.3, d=10.0, a=30.0, alpha=-np.pi / 2),
         Joint("dh", theta=0.0, d=100.0, a=0.0, alpha=0.3, joint_type="prismatic",
               limits=(-200.0, 200.0)),
         Joint("mdh", theta=0.4, d=80.0, a=5.0, alpha=np.pi / 2)),
        base=[10.0, -20.0, 30.0, 0.1, -0.2, 0.3], tool=[1.0, 2.0, 150.0, 0.05, 0.1, -0.15],
        name="mixed")
    return [mixed]
