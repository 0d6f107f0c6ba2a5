"""Benchmark: every circle metric of a 10,000-sample DBB circle vs the circle-fit package.

Run ``python3 benchmarks/circle.py``. One core (BLAS threads pinned to 1). Prints, from
one run, the median wall time of:

* ours, all metrics (``evaluate_circle``: RE, LSC, MZC, MCC, MIC, G, F), target < 50 ms;
* ours, LSC alone (``lsc``, geometric fit);
* circle-fit's least-squares fits (``hyper_fit`` algebraic, ``least_squares_circle``
  geometric via scipy.optimize.leastsq), which compute a single circle;

and the ratios, plus the LSC centres to show the fits agree.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from dbbcal.metrology import evaluate_circle, lsc  # noqa: E402


def profile(n: int = 10_000, seed: int = 0):
    """A 1 kHz, 10 s DBB circle of 150 mm with servo-like form error and noise."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    dev = (
        0.004 * np.cos(t - 0.3)  # centre offset
        + 0.015 * np.cos(2 * t + 0.7)  # ovality (axis mismatch)
        + 0.004 * np.cos(3 * t)
        + 0.003 * np.exp(-(((t - 1.6) / 0.05) ** 2))  # reversal spike
        + rng.normal(0, 0.0005, n)
    )
    return t, 150.0 + dev


def timed(fn, repeat: int = 15) -> float:
    fn()  # warm-up (imports, caches)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    t, r = profile()
    xy = np.column_stack([r * np.cos(t), r * np.sin(t)])
    rows = [
        (
            "ours: all metrics (RE, LSC, MZC, MCC, MIC, G, F)",
            timed(lambda: evaluate_circle(t, r, 150.0)),
        )
    ]
    rows.append(("ours: LSC only (geometric)", timed(lambda: lsc(t, r))))
    ev = evaluate_circle(t, r, 150.0)
    peer = []
    try:
        import circle_fit

        peer.append(("circle-fit hyper_fit (algebraic)", timed(lambda: circle_fit.hyper_fit(xy))))
        peer.append(
            (
                "circle-fit least_squares_circle (geometric)",
                timed(lambda: circle_fit.least_squares_circle(xy)),
            )
        )
        xc, yc, rc, _ = circle_fit.least_squares_circle(xy)
    except ImportError:
        circle_fit = None
    print(f"samples: {t.size}, median of 15 runs, one core")
    for name, s in rows + peer:
        print(f"  {name:52s} {s * 1e3:8.2f} ms")
    if peer:
        ours_all, ours_lsc = rows[0][1], rows[1][1]
        for name, s in peer:
            print(
                f"  ratio ours(all) / {name.split(' (')[0]:38s} {ours_all / s:6.2f}"
                f"   ours(LSC) / it {ours_lsc / s:6.2f}"
            )
        c = ev.fits["lsc"].centre_mm
        print(
            f"  LSC centre ours ({c[0]:+.9f}, {c[1]:+.9f}) mm, R {ev.fits['lsc'].radius_mm:.9f}"
            f"; circle-fit ({xc:+.9f}, {yc:+.9f}) mm, R {rc:.9f}"
        )
    else:
        print("  circle-fit is not installed (pip install circle-fit) - no peer figures")
    print(
        "  figures: RE {:.2f} um, LSC {:.2f} um, MZC {:.2f} um, MCC R {:.4f} mm, "
        "MIC R {:.4f} mm".format(
            ev.re_mm * 1e3,
            ev.fits["lsc"].roundness_mm * 1e3,
            ev.fits["mzc"].roundness_mm * 1e3,
            ev.fits["mcc"].radius_mm,
            ev.fits["mic"].radius_mm,
        )
    )
    status = "under" if rows[0][1] < 0.05 else "OVER"
    print(f"  all metrics: {rows[0][1] * 1e3:.1f} ms ({status} the 50 ms target)")


if __name__ == "__main__":
    main()
