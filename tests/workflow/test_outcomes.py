"""Per-circle and per-set-up outcomes (the figures the report renders): held-out 'after'
values replace the in-sample ones and say so, CCW/CW runs pair into set-ups with their
hysteresis, and the headline counts what got worse per direction."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import dbbcal
from dbbcal.campaign import Campaign, CircleTest
from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM, paper_campaign, paper_error_deltas
from dbbcal.errors import InputError
from dbbcal.identification.identify import calibrate_campaign
from dbbcal.metrology.circle import lsc
from dbbcal.metrology.iso230_4 import circular_hysteresis
from dbbcal.workflow.circle_figure_changes import circle_figure_changes
from dbbcal.workflow.outcomes import (
    AFTER_IN_SAMPLE,
    HeldOutPrediction,
    circle_outcomes,
    group_setups,
    held_out_predictions,
    identified_setup,
)

IDX = [0, 9, 18, 27]
EXAMPLE = Path(__file__).parents[2] / "examples" / "epson-30-planes" / "campaign.toml"


@pytest.fixture(scope="module")
def paired():
    """Each of four centres measured CCW and CW (the CW run: the same samples reversed)."""
    nom = dbbcal.load_robot("epson-c4-a901")
    true = nom.perturbed(paper_error_deltas(nom, "A1-2", "deg"))
    base = paper_campaign(samples=36, true_robot=true, centres_mm=PAPER_CENTRES_MM[IDX])
    circles = []
    for c in base.circles:
        circles.append(CircleTest(f"{c.name}-ccw", c.centre_mm, c.data, direction="ccw"))
        d = c.data
        rev = type(d)(angle_deg=d.angle_deg[::-1], deviation_mm=d.deviation_mm[::-1],
                      source=d.source, meta=d.meta)
        circles.append(CircleTest(f"{c.name}-cw", c.centre_mm, rev, direction="cw"))
    camp = Campaign(base.robot, base.bar_length_mm, circles, source="test")
    return camp, calibrate_campaign(camp, "lm")


def test_setups_pair_ccw_and_cw_with_hysteresis(paired):
    camp, res = paired
    nuis, off = identified_setup(res)
    outs, _, _ = circle_outcomes(camp, res.calibrated, nuis, off)
    setups = group_setups(camp, outs)
    assert [s.name for s in setups] == [c.name[:-4] for c in camp.circles[::2]]
    for s in setups:
        ccw, cw = s.run("ccw"), s.run("cw")
        assert ccw is not None and cw is not None
        assert s.H_before_mm == pytest.approx(circular_hysteresis(
            cw.angle_rad, cw.radius_before_mm, ccw.angle_rad, ccw.radius_before_mm), abs=0)
        # the CW run is the CCW samples reversed: the same path, no hysteresis
        assert s.H_before_mm < 1e-12
        assert s.conditions["bar length"] == f"{camp.bar_length_mm:g} mm"
        assert s.conditions["samples"] == "36 / 36"
        assert "date" in s.conditions["not recorded"]  # no condition keys in these files
        for o in s.runs:
            assert o.before.G_mm == pytest.approx(lsc(o.angle_rad, o.radius_before_mm)
                                                  .roundness_mm, abs=0)
            assert o.before.F_max_mm == pytest.approx(o.radius_before_mm.max()
                                                      - camp.bar_length_mm, abs=1e-12)
            assert [h.order for h in o.before.diagnostics.harmonics] == list(range(1, 11))
            assert o.after_source == AFTER_IN_SAMPLE and not o.held_out


def test_held_out_prediction_replaces_the_in_sample_after(paired):
    camp, res = paired
    nuis, off = identified_setup(res)
    name = camp.circles[2].name
    rows = camp.circles[2].n_samples
    e = np.full(rows, 0.0123)
    e[5] = -0.02
    outs, _, r_after = circle_outcomes(camp, res.calibrated, nuis, off,
                                       held_out={name: HeldOutPrediction(e, "2")})
    o = next(o for o in outs if o.name == name)
    assert o.held_out and o.after_source == "predicted, held out (fold 2)"
    assert np.array_equal(o.radius_after_mm, camp.bar_length_mm + e)
    assert o.after.re_mm == pytest.approx(0.0323, abs=1e-12)
    # the in-sample residuals stay available and the solver's residual vector is unchanged
    assert np.allclose(r_after, res.residuals_after, atol=1e-12)
    assert not np.array_equal(o.residual_after_in_sample_mm, e)
    assert all(not x.held_out for x in outs if x.name != name)
    head = circle_figure_changes(outs, group_setups(camp, outs))
    assert head["held_out"]["circles"] == 1
    assert head["held_out"]["RE_mean_after_mm"] == pytest.approx(0.0323, abs=1e-12)
    with pytest.raises(InputError, match="residuals for a block"):
        circle_outcomes(camp, res.calibrated, nuis, off,
                        held_out={name: HeldOutPrediction(e[:-1])})
    with pytest.raises(InputError, match="not in the campaign"):
        circle_outcomes(camp, res.calibrated, nuis, off,
                        held_out={"nope": HeldOutPrediction(e)})


def test_the_after_prediction_keeps_the_servos_part():
    """The servo's lags are a nuisance of the campaign, not in the model: compensating
    does not remove them, so the predicted re-measurement of a circle is the fit with
    them at zero (and with every family of the model as fitted); the in-sample residual
    stays the fit's own."""
    camp = dbbcal.read_campaign(EXAMPLE)
    res = calibrate_campaign(camp)
    fams = list(res.families)
    assert any(not f.spec.in_model for f in fams), [f.name for f in fams]
    nuis, off = identified_setup(res)
    outs, _, r_after = circle_outcomes(camp, res.calibrated, nuis, off, families=fams)
    zeroed = [f if f.spec.in_model else replace(f, values=np.zeros_like(f.values))
              for f in fams]
    kept, _, _ = circle_outcomes(camp, res.calibrated, nuis, off, families=zeroed)
    assert np.allclose(r_after, res.residuals_after, atol=1e-12)
    moved = 0.0
    for o, k in zip(outs, kept, strict=True):
        np.testing.assert_allclose(o.residual_after_mm, k.residual_after_in_sample_mm,
                                   rtol=0, atol=1e-12)
        moved = max(moved, float(np.abs(o.residual_after_mm
                                        - o.residual_after_in_sample_mm).max()))
    assert moved > 1e-3                       # the servo's part is microns, not rounding


def test_held_out_predictions_read_from_a_result():
    from types import SimpleNamespace

    got = held_out_predictions(SimpleNamespace(held_out={"P1": [0.0, 1.0]}))
    assert list(got) == ["P1"] and np.array_equal(got["P1"].residual_mm, [0.0, 1.0])
    assert held_out_predictions(object()) == {}


def test_headline_counts_what_got_worse(paired):
    camp, res = paired
    nuis, off = identified_setup(res)
    outs, _, _ = circle_outcomes(camp, res.calibrated, nuis, off)
    # make one CW circle's 'after' worse than its 'before' by construction
    o = next(x for x in outs if x.direction == "cw")
    from dataclasses import replace

    from dbbcal.workflow.outcomes import run_figures

    bad_r = o.radius_before_mm + 0.5 * np.cos(2 * o.angle_rad)
    outs = [replace(x, radius_after_mm=bad_r,
                    after=run_figures(x.angle_rad, bad_r, camp.bar_length_mm))
            if x is o else x for x in outs]
    setups = group_setups(camp, outs)
    head = circle_figure_changes(outs, setups)
    cw = head["by_direction"]["cw"]
    assert o.name in cw["G_worse"] and o.name in cw["RE_worse"]
    # the sentences are the verdict's: one per judged class that got worse
    from dbbcal.workflow.judged import calibration_classes
    from dbbcal.workflow.verdict import judge_calibration

    verdict = judge_calibration(res, calibration_classes(res, outs, setups), [])
    assert any(w.startswith("G got worse on 1 of") and "CW circles" in w
               for w in verdict.warnings)
    assert head["by_direction"]["ccw"]["circles"] == len(IDX)
    gb = np.mean([x.g_before_mm for x in outs if x.direction == "cw"])
    assert cw["G_mean_before_mm"] == pytest.approx(gb, rel=1e-15)
    assert head["held_out"] is None
