"""The selection of issue 20: the one-standard-error rule over paired fold differences,
the fold choice (leave set-ups out, or blocked within set-ups), blocked folds on a
3-set-up design and on a one-set-up campaign."""

from __future__ import annotations

import numpy as np
import pytest

from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.cross_validation import FoldSolver, linearise
from dbbcal.identification.cv_folds import MIN_FOLDS, blocked_folds
from dbbcal.identification.identify import calibrate_campaign
from dbbcal.identification.observations import ObservationModel
from dbbcal.identification.selection import one_se_rule


def test_one_se_rule_takes_the_smallest_within_one_paired_standard_error():
    rng = np.random.default_rng(0)
    f = 8
    base = rng.uniform(80.0, 120.0, f)               # a large spread between the folds
    sse = np.column_stack([base * 3.0, base + 0.5 + rng.normal(0, 0.2, f), base])
    n = 800
    r = one_se_rule(sse, n)
    assert r["best"] == 2
    d = sse[:, 1] - sse[:, 2]
    se = np.sqrt(f) * d.std(ddof=1) / n
    assert r["se_mse"][1] == pytest.approx(se, rel=1e-12)
    # candidate 1 is worse by 0.5 in every fold: paired, that is far outside one standard
    # error although the folds' own spread (40) would hide it
    assert r["cv_mse"][1] - r["cv_mse"][2] > r["se_mse"][1]
    assert r["chosen"] == 2
    # differences that scatter about zero: within one standard error, the smaller wins
    sse2 = np.column_stack([base * 3.0, base + rng.normal(0, 2.0, f), base])
    r2 = one_se_rule(sse2, n)
    if r2["best"] == 2:
        assert r2["chosen"] == 1 and r2["within"][1]
    else:
        assert r2["chosen"] == 1 == r2["best"]
    assert not r2["within"][0]


def _small_design(epson, both=True):
    from dbbcal.design.candidates import DEFAULT_TOOLS_DEG, DesignOptions
    from dbbcal.design.plan import design_campaign

    opts = DesignOptions(pivot_grid=(2, 2, 2), step_deg=10.0, max_circles=6, max_setups=3,
                         tools_deg=DEFAULT_TOOLS_DEG[:1] + DEFAULT_TOOLS_DEG[4:],
                         validation_points=20, both_directions=both)
    return design_campaign(epson, opts, robot_ref="epson-c4-a901", program_step_deg=5.0)


def _measured(epson, plan, seed=3):
    from dbbcal.campaign import Campaign
    from dbbcal.simulate.designed import DesignedCellConfig, measure_plan, virtual_robot_for

    cell = DesignedCellConfig(seed=seed, readings_per_deg=0.5)
    robot, _, rs, rn = virtual_robot_for(epson, cell)
    circles, _ = measure_plan(robot, plan, cell, rs, rn)
    return Campaign(robot=epson, bar_length_mm=150.0, circles=circles)


@pytest.fixture(scope="module")
def design(epson):
    return _small_design(epson)


@pytest.fixture(scope="module")
def three_setups(epson, design):
    from dbbcal.simulate.design_monte_carlo import plan_of_design

    camp = _measured(epson, plan_of_design(design))
    return camp, calibrate_campaign(camp, families=())


def test_design_runs_every_circle_both_ways_and_checks_its_folds(design):
    for g in design.setups:
        assert len(g) % 2 == 0
        for ccw, cw in zip(g[::2], g[1::2], strict=True):
            assert (ccw.direction, cw.direction) == ("ccw", "cw")
            assert np.array_equal(ccw.centre_mm, cw.centre_mm) and ccw.plane == cw.plane
    v = design.validation
    assert v["kind"] == "blocked" and v["folds"] == MIN_FOLDS
    assert v["ok"] and v["folds_losing_rank"] == [] and v["rank"] == design.rank


def test_a_three_setup_design_is_cross_validated_by_blocked_folds(three_setups):
    _, res = three_setups
    cv = res.to_json_dict()["trust"]["cross_validation"]
    folds = cv["folds"]
    assert folds["kind"] == "blocked" and folds["count"] == MIN_FOLDS
    assert "3 set-up(s)" in folds["reason"] and "fewer than 8" in folds["reason"]
    # the CCW and CW runs over the same poses are cut at the same angles, held out together
    units = [u for f in folds["folds"] for u in f["holds_out"]]
    assert units and all("+" in u for u in units)
    # the curve runs to the structural rank, and the rule held
    curve = cv["curve"]
    assert len(curve) == res.combination_fit.basis.rank + 1
    assert curve[cv["chosen"]]["within_one_se_of_best"]
    assert not any(c["within_one_se_of_best"] for c in curve[:cv["chosen"]])
    assert cv["chosen"] <= cv["best"]


def _plan_of(obs, res):
    taus = {n.name: n.tau for n in res.combination_fit.noise}
    return blocked_folds(obs, taus)


def test_blocked_folds_hold_every_reading_out_once_with_buffers(three_setups):
    camp, res = three_setups
    obs = ObservationModel(camp.robot, blocks_from_campaign(camp))
    plan = _plan_of(obs, res)
    counts = np.zeros(obs.n_rows, int)
    for f in plan.folds:
        counts[f.test] += 1
        assert not f.train[f.test].any()
    assert np.all(counts == 1)
    # a buffer: training readings next to a held-out arc are dropped (somewhere a reading
    # is neither trained on nor held out in a fold)
    assert any((~f.train).sum() > f.test.size for f in plan.folds)


def test_blocked_folds_fit_each_centre_on_its_training_arcs_only(three_setups):
    """Shift the held-out readings of a fold: the fold's refit (kinematics and every
    set-up's centre) is unchanged, so the held-out residual moves by exactly the shift; a
    centre fitted on the held-out readings too would absorb part of it."""
    camp, res = three_setups
    obs = ObservationModel(camp.robot, blocks_from_campaign(camp))
    x0, n0 = obs.x0(), obs.nuisance0
    fit_n = np.flatnonzero(~obs.plane_normal_nuisance())
    scale = 1.0 / obs.unit_mm(res.combination_fit.basis.length_scale_mm)
    lin = linearise(obs, x0, n0, fit_n, scale, x0, n0)
    plan = _plan_of(obs, res)
    cols = lin.a @ res.combination_fit.basis.v[:, :4]
    before = FoldSolver(lin, plan, 1e-12).solve(cols, [4])["residual"]
    shift = 5e-3
    lin.rho = lin.rho.copy()
    lin.rho[plan.folds[0].test] += shift * lin.w[plan.folds[0].test]
    after = FoldSolver(lin, plan, 1e-12).solve(cols, [4])["residual"]
    (i0, e0), (i1, e1) = before[0][0], after[0][0]
    assert np.array_equal(i0, i1)
    np.testing.assert_allclose(e1 - e0, shift, atol=1e-12)


def test_blocked_folds_on_a_one_setup_campaign(epson, design):
    from dbbcal.simulate.design_monte_carlo import plan_of_design

    plan = [c for c in plan_of_design(design) if c.geometry["setup"] == "S1"]
    camp = _measured(epson, plan, seed=4)
    res = calibrate_campaign(camp, families=())
    cv = res.to_json_dict()["trust"]["cross_validation"]
    folds = cv["folds"]
    assert folds["kind"] == "blocked" and "1 set-up(s)" in folds["reason"]
    assert folds["count"] == MIN_FOLDS
    # each fold holds out arcs of the one set-up and trains on the rest of it
    assert all(f["held_out_readings"] and f["training_readings"] for f in folds["folds"])
    assert sum(f["held_out_readings"] for f in folds["folds"]) == sum(
        c.n_samples for c in camp.circles)
    # applied only when the nonlinear held-out check supports it (fail closed)
    h = cv.get("held_out_rms_mm")
    if res.applied:
        assert h["after"] < h["before"]
    else:
        assert np.array_equal(res.identified_values, res.nominal_values)


def test_too_few_units_for_eight_folds_apply_nothing(paper_base, epson):
    from dataclasses import replace

    from campaign_helpers import campaign_from

    one = campaign_from(replace(paper_base, circles=paper_base.circles[:1]),
                        epson.perturbed({"a2": 0.1, "alpha3": 2e-4}), "dbb")
    res = calibrate_campaign(one)
    assert not res.applied
    assert np.array_equal(res.identified_values, res.nominal_values)
    assert f"the rule needs {MIN_FOLDS}" in res.combination_fit.reason


def _family(name, joint, fn):
    from dbbcal.identification.extensions import LinearJointOffsets

    def basis(obs):
        b = np.zeros((obs.q.shape[0], obs.q.shape[1], 1))
        b[:, joint, 0] = fn(obs.q)
        return b
    return LinearJointOffsets(name, [f"{name}:j{joint + 1}"], basis)


def test_a_family_is_a_block_candidate_accepted_by_the_same_rule(paper_base, epson):
    """A joint-2 offset that follows cos(2 q1) in the true robot (no geometric parameter
    does; on this planar campaign an offset following cos(q2) would be taken up by the
    geometry): as a family it is accepted and its value recovered; a family the data do
    not contain (a joint-3 ripple, 3 per turn of joint 1), tried after it, is not."""
    from dataclasses import replace

    from dbbcal.metrology.circle_io import CircleData

    true = epson.perturbed({"a2": 0.1, "alpha3": 2e-4})
    sag = 2e-4                                           # rad
    rng = np.random.default_rng(5)
    circles = []
    for c in paper_base.circles:
        q = c.joints_rad.copy()
        q[:, 1] += sag * np.cos(2 * q[:, 0])
        p = true.fk_positions(q)
        dev = np.linalg.norm(p - c.centre_mm, axis=1) - paper_base.bar_length_mm
        circles.append(replace(c, data=CircleData(
            angle_deg=c.data.angle_deg, deviation_mm=dev + rng.normal(0, 5e-4, dev.shape),
            joints_deg=c.data.joints_deg)))
    camp = replace(paper_base, circles=circles)
    fams = [_family("sag", 1, lambda q: np.cos(2 * q[:, 0])),
            _family("ripple", 2, lambda q: np.sin(3 * q[:, 0]))]
    res = calibrate_campaign(camp, extensions=fams, families=())
    cv = res.combination_fit.cv
    # the stated order, then the refused one once more on top of the accepted one
    assert [(f["family"], f["attempt"]) for f in cv["families"]] == [
        ("sag", 1), ("ripple", 1), ("ripple", 2)]
    sag_rec, *ripple_recs = cv["families"]
    assert sag_rec["accepted"] and sag_rec["cv_rms_with_mm"] < sag_rec["cv_rms_without_mm"]
    assert not any(r["accepted"] for r in ripple_recs)
    assert res.combination_fit.families == ["sag"] and res.applied
    # the geometry chosen again with the accepted family in every candidate, by the rule
    regeo = cv["geometry_given_families"]
    within = regeo["within_one_se_of_best"]
    assert within[regeo["chosen"]] and not any(within[:regeo["chosen"]])
    assert regeo["cv_rms_mm"][regeo["best"]] == min(regeo["cv_rms_mm"])
    assert res.combination_fit.k == regeo["chosen"] == cv["passes"][-1]["chosen"]
    got = res.extension_values["sag"][0]
    assert got == pytest.approx(sag, rel=0.02)          # measured: 2.001e-4
    assert "ripple" not in res.extension_values     # not accepted: not in the model


def test_leaving_set_ups_out_holds_the_runs_over_the_same_poses_together(paper_base):
    """A CCW and a CW run given separate set-ups are one fold (holding out one and
    training on its twin over the same poses would flatter the fit)."""
    from dataclasses import replace

    from dbbcal.identification.cv_folds import leave_setups_out

    circles = []
    for c in paper_base.circles[:9]:
        circles.append(c)
        q = c.joints_rad[::-1].copy()
        data = replace(c.data, angle_deg=c.data.angle_deg[::-1], joints_deg=np.degrees(q))
        circles.append(replace(c, name=c.name + "-cw", setup=c.name + "-cw", joints_rad=q,
                               direction="cw", data=data))
    camp = replace(paper_base, circles=circles)
    obs = ObservationModel(camp.robot, blocks_from_campaign(camp))
    plan = leave_setups_out(obs)
    assert len(plan.folds) == 9
    assert all(f.units == [u, u + "-cw"] for f, u in
               zip(plan.folds, [c.name for c in paper_base.circles[:9]], strict=True))
