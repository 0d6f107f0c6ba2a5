"""Where one seed of the virtual experiment lies among the documented draws.

The gain of a calibration on the virtual cell depends on the drawn robot errors, so one
seed says little. :data:`DOCUMENTED_DRAWS` is the table of eight draws (seeds 0-7) that
``dbbcal reproduce --draws 8`` printed for this version (docs/virtual-cell.md, "What the
gain depends on"); the demo test checks that seed 0 of the current code still gives its
row, so a change of the experiment that moves the figures fails until the table is redone.
"""

from __future__ import annotations

__all__ = ["DOCUMENTED_DRAWS", "DRAWS_SOURCE", "seed_among_draws"]

DOCUMENTED_DRAWS: tuple[tuple[int, float, float, float, int], ...] = (
    # seed, mean RE before (mm), mean RE after (mm), reduction of the mean (%, positive:
    # it fell; the change is its negative), planes
    # improved (of 30); the default pipeline (rule auto, cross-validated, families tried)
    (0, 0.658, 0.351, 46.7, 30),
    (1, 0.360, 0.365, -1.4, 11),
    (2, 0.451, 0.357, 20.8, 30),
    (3, 0.545, 0.346, 36.5, 30),
    (4, 0.376, 0.356, 5.2, 30),
    (5, 0.428, 0.360, 15.9, 30),
    (6, 0.379, 0.370, 2.2, 22),
    (7, 0.377, 0.364, 3.7, 24),
)
DRAWS_SOURCE = ("dbbcal reproduce --draws 8, default experiment (docs/virtual-cell.md, "
                "'What the gain depends on')")


def seed_among_draws(seed: int, improvement_pct: float) -> dict:
    """Where ``improvement_pct`` (this run's reduction of the mean RE, %: positive when it
    fell) lies among the documented draws: ``{"text", "rank", "of", "change_pct" (this
    run's signed change, -x %: the mean RE fell), "mean_change_pct", "pooled_change_pct"
    (the change of the mean RE over the draws), "min_change_pct", "max_change_pct"
    (signed, the largest reduction is the minimum), "documented": bool (the seed is one
    of them), "source"}`` and, deprecated (the gains, the opposite sign), "mean_pct",
    "pooled_pct", "min_pct", "max_pct"; rank 1 = the largest reduction. A seed of the
    table counts with this run's value."""
    others = [d[3] for d in DOCUMENTED_DRAWS if d[0] != seed]
    values = [*others, float(improvement_pct)]
    rank = 1 + sum(v > improvement_pct for v in others)
    n = len(values)
    mean = sum(d[3] for d in DOCUMENTED_DRAWS) / len(DOCUMENTED_DRAWS)
    # the gain of the RE averaged over the draws (the paper-like figure) differs from the
    # mean of the per-draw gains: draws with a large RE before weigh more
    pooled = 100.0 * (1.0 - sum(d[2] for d in DOCUMENTED_DRAWS)
                      / sum(d[1] for d in DOCUMENTED_DRAWS))
    lo = min(d[3] for d in DOCUMENTED_DRAWS)
    hi = max(d[3] for d in DOCUMENTED_DRAWS)
    documented = any(d[0] == seed for d in DOCUMENTED_DRAWS)
    seeds = f"seeds {DOCUMENTED_DRAWS[0][0]}-{DOCUMENTED_DRAWS[-1][0]}"
    where = ("the largest gain" if rank == 1 else "the smallest gain" if rank == n
             else f"rank {rank} of {n} by gain")
    text = (f"seed {seed}: mean RE {-improvement_pct:+.1f} %, {where} among "
            f"{'the' if documented else 'it and the'} {len(DOCUMENTED_DRAWS)} documented "
            f"draws ({seeds}: per-draw changes mean {-mean:+.1f} %, from {-hi:+.1f} to "
            f"{-lo:+.1f} %; mean RE over the draws {-pooled:+.1f} %); the gain "
            "depends on the drawn errors, so compare several seeds, not one")
    return {"text": text, "rank": rank, "of": n, "change_pct": -float(improvement_pct),
            "mean_change_pct": -mean, "pooled_change_pct": -pooled, "min_change_pct": -hi,
            "max_change_pct": -lo, "mean_pct": mean, "pooled_pct": pooled, "min_pct": lo,
            "max_pct": hi, "documented": documented, "source": DRAWS_SOURCE}
