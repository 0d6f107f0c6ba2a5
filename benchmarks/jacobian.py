"""Parameter-Jacobian timing: analytic (dbbcal) against finite differences, one run.

Run: ``python3 benchmarks/jacobian.py``. 10,800 poses (30 circles x 360 samples) and all
parameters of the EPSON model. Peers: central differences through our own batched FK,
and forward differences through pinocchio (one FK per pose per perturbed parameter,
the model's joint placements rebuilt for each parameter), on a subset of poses scaled up.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

import dbbcal
from _peers import best_of, pinocchio_model

N_POSES = 10_800


def central_differences(model, q, h=1e-6):
    jac = np.empty((q.shape[0], 3, model.params.size))
    for k in range(model.params.size):
        d = np.zeros(model.params.size)
        d[k] = h
        jac[:, :, k] = (model.with_params(model.params + d).fk_positions(q)
                        - model.with_params(model.params - d).fk_positions(q)) / (2 * h)
    return jac


def main() -> None:
    model = dbbcal.load_robot("epson-c4-a901")
    rng = np.random.default_rng(0)
    q = rng.uniform(-np.pi, np.pi, (N_POSES, model.n_joints))
    n_par = model.params.size

    t_ours = best_of(lambda: model.param_jacobian(q))
    t_fd = best_of(lambda: central_differences(model, q), 3)
    err = np.abs(central_differences(model, q) - model.param_jacobian(q)).max()

    rows = [("dbbcal analytic param_jacobian", t_ours),
            ("central differences through dbbcal FK", t_fd)]
    built = pinocchio_model(model)
    if built is not None:
        pin, _, _ = built
        sub = q[:300]
        h = 1e-6

        def pin_fd():
            base_models = []
            for k in range(n_par + 1):
                d = np.zeros(n_par)
                if k < n_par:
                    d[k] = h
                _, pm, fid = pinocchio_model(model.with_params(model.params + d))
                base_models.append((pm, pm.createData(), fid))
            out = np.empty((len(sub), n_par + 1, 3))
            for k, (pm, data, fid) in enumerate(base_models):
                for i in range(len(sub)):
                    pin.forwardKinematics(pm, data, sub[i])
                    pin.updateFramePlacement(pm, data, fid)
                    out[i, k] = data.oMf[fid].translation
            return (out[:, :-1] - out[:, -1:]) / h

        t_pin = best_of(pin_fd, 2) * N_POSES / len(sub)
        rows.append((f"forward differences through pinocchio {pin.__version__} "
                     f"(x{N_POSES // len(sub)} of 300 poses)", t_pin))
    print(f"Parameter Jacobian, {model.name}: {N_POSES:,} poses x {n_par} parameters, one core")
    print(f"{'method':70s} {'time':>10s} {'peer/ours':>10s}")
    for name, t in rows:
        print(f"{name:70s} {t * 1e3:8.1f} ms {t / t_ours:9.1f}x")
    print(f"max |analytic - central differences| = {err:.2e} mm per unit "
          "(the differences' own error)")


if __name__ == "__main__":
    main()
