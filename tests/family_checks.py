"""A family's Jacobian columns checked against complex-step derivatives of the model."""

from __future__ import annotations

import numpy as np

H = 1e-30
"""The complex step: exact to rounding (no subtraction), so 1e-30 costs nothing."""


def assert_family_columns_match_complex_step(obs) -> None:
    """Every family column (the parameters after the robot's) of ``obs``'s weighted
    Jacobian equals the complex-step derivative of its prediction to 1e-9 of its size, at
    a seeded random point, and moves some reading."""
    rng = np.random.default_rng(5)
    x = obs.x0()
    x[:obs.n_robot] += rng.normal(size=obs.n_robot) * 1e-3
    x[obs.n_robot:] = rng.normal(size=x.size - obs.n_robot) * 50.0
    nu = obs.nuisance0 + rng.normal(size=obs.nuisance0.size) * 0.05
    _, jk, _ = obs.jacobians(x, nu)
    for k in range(obs.n_robot, x.size):
        dx = np.zeros(x.size, complex)
        dx[k] = 1j * H
        d = obs.predict(x + dx, nu).imag / H * obs.weights
        assert np.abs(d - jk[:, k]).max() <= 1e-9 * max(1.0, np.abs(jk[:, k]).max()), \
            obs.param_names[k]
        assert np.abs(jk[:, k]).max() > 0, obs.param_names[k]
