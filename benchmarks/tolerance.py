"""Can the default tolerance of the combinations be derived from the bar's accuracy?

Issue 9 item 1 asks for the tolerance (``DEFAULT_MAX_STD_MM``, 0.05 mm at the arm's reach
``L_c``) to be "derived from the bar's accuracy". The candidate examined here: a
combination is worth fitting when its random error, propagated to the quantity the
calibration is for, is below the bar's accuracy ``a = 0.7 um + 0.3 % of the RMS reading``,
so that the instrument itself could verify the change. Two such quantities, per
combination i (unit direction ``v_i`` in the L_c-scaled parameters, standard error
``std_i`` at the noise of the data, as the default rule computes it):

* the **tool displacement over the validity domain**: ``g_i`` = RMS over the campaign's
  poses of ``|J_p(q) D v_i|`` after removing its best-fit rigid motion (which the gauge
  removes and the bar cannot see); propagated ``std_i g_i``;
* a **ball-bar reading** of a verification circle inside the domain: RMS of the
  set-up-projected reading pattern, ``s_i / ||w||``; propagated ``std_i s_i / ||w||``.

Rule B fits the leading combinations whose displacement error ``std_i g_i < a``. The
script prints, per campaign (the example and virtual-cell campaigns of
``benchmarks/trust.py``: default effects, 60 readings per circle, 30 set-ups), today's
candidates, cross-validation choice and held-out RMS, the per-combination figures and
what rule B gives.

Usage: ``python benchmarks/tolerance.py [--seeds 0 1 2 3]`` (about 2 s CPU per campaign).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

HERE = Path(__file__).resolve().parent
EXAMPLE = HERE.parent / "examples" / "epson-30-planes" / "campaign.toml"


def _rigid_basis(p: np.ndarray) -> np.ndarray:
    """(3N, 6) orthonormal basis of the rigid displacements ``omega x p + t`` of (N, 3)
    points (about their centroid)."""
    c = p - p.mean(axis=0)
    n = c.shape[0]
    a = np.zeros((n, 3, 6))
    z = np.zeros(n)
    a[:, :, :3] = -np.stack([np.stack([z, -c[:, 2], c[:, 1]], -1),
                             np.stack([c[:, 2], z, -c[:, 0]], -1),
                             np.stack([-c[:, 1], c[:, 0], z], -1)], 1)
    a[:, :, 3:] = np.eye(3)
    q, _ = np.linalg.qr(a.reshape(-1, 6))
    return q


def _leading(x: np.ndarray, tol: float) -> int:
    bad = np.flatnonzero(~(x < tol))
    return int(bad[0]) if bad.size else int(x.size)


def analyse(label: str, camp) -> dict:
    """Today's default and rule B on one campaign (module docstring)."""
    import dbbcal
    from dbbcal.identification.blocks import DbbBlock, blocks_from_campaign
    from dbbcal.identification.noise import bar_spec_mm
    from dbbcal.identification.observations import ObservationModel

    t0 = time.process_time()
    res = dbbcal.calibrate(camp).result
    tr = res.combination_fit
    cb = tr.basis
    obs = ObservationModel(camp.robot, blocks_from_campaign(camp))
    dbb = np.concatenate([np.full(b.n_rows, isinstance(b, DbbBlock)) for b in obs.blocks])
    acc = bar_spec_mm(obs.measured[dbb])
    jac = camp.robot.param_jacobian(obs.q)[:, :, obs.columns]
    rigid = _rigid_basis(camp.robot.fk_positions(obs.q))
    n_pose = obs.q.shape[0]
    g = np.zeros(cb.rank)
    for i in range(cb.rank):
        d = (jac @ (cb.v[:, i] * cb.scale)).reshape(-1)
        d = d - rigid @ (rigid.T @ d)
        g[i] = np.sqrt(d @ d / n_pose)
    disp = tr.std_noise * g
    read = tr.std_noise * cb.s / float(np.linalg.norm(obs.weights))
    k_b = _leading(disp, acc)
    cv = tr.cv
    held = cv["held_out_rms_mm"]
    print(f"== {label}: bar accuracy {1e3 * acc:.3f} um; today (0.05 mm): "
          f"{tr.k_spec} at the spec, {tr.k_noise} candidates, CV picks {tr.k}, held-out "
          f"{1e3 * held['before']:.1f} -> {1e3 * held['after']:.1f} um (by k: "
          + ", ".join(f"{k}: {1e3 * v:.1f}" for k, v in cv["candidates_rms_mm"].items())
          + ")")
    n = min(cb.rank, 9)
    print("   combination            " + " ".join(f"{i + 1:8d}" for i in range(n)))
    print("   std at noise (um)      " + " ".join(f"{1e3 * x:8.2f}" for x in tr.std_noise[:n]))
    print("   g non-rigid (mm/mm)    " + " ".join(f"{x:8.3f}" for x in g[:n]))
    print("   -> displacement (um)   " + " ".join(f"{1e3 * x:8.2f}" for x in disp[:n]))
    print("   -> reading (um)        " + " ".join(f"{1e3 * x:8.2f}" for x in read[:n]))
    ratio = g * float(np.linalg.norm(obs.weights)) / cb.s
    print("   tool / reading g||w||/s" + " ".join(f"{x:8.2f}" for x in ratio[:n]))
    sig = np.array([x.sigma_eff for x in tr.noise])
    rms = np.array([x.rms for x in tr.noise])
    tau = np.array([x.tau for x in tr.noise])
    print(f"   set-ups: residual RMS median {1e3 * np.median(rms):.1f} um, autocorrelation "
          f"time median {np.median(tau):.1f} readings, effective noise median "
          f"{1e3 * np.median(sig):.1f} um")
    what = (f"nothing applied (held-out = nominal {1e3 * held['before']:.1f} um)" if k_b == 0
            else f"{k_b} candidate(s)")
    print(f"   rule B (displacement < accuracy): {what}; CPU {time.process_time() - t0:.1f} s",
          flush=True)
    return {"label": label, "accuracy_mm": acc, "k_today": tr.k, "k_noise": tr.k_noise,
            "k_rule_b": k_b, "held_out_mm": [held["before"], held["after"]],
            "displacement_std_mm": disp.tolist(), "reading_std_mm": read.tolist()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2, 3])
    args = ap.parse_args()
    from dbbcal.campaign import read_campaign

    sys.path.insert(0, str(HERE))
    from trust import _cell

    analyse("example epson-30-planes", read_campaign(EXAMPLE))
    for seed in args.seeds:
        for log in ("command", "motor"):
            analyse(f"virtual cell seed {seed}, {log}-logged",
                    _cell(seed, log, 60, effects=True)[2])


if __name__ == "__main__":
    main()
