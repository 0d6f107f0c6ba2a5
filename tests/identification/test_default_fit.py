"""The default fit (rule "auto"): combinations the data determine, noise from the data,
leave-set-ups-out cross-validation, cluster-robust standard errors, the rigid gauge."""

from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from campaign_helpers import campaign_from
from dbbcal.campaign import read_campaign, write_campaign
from dbbcal.errors import ComputationError
from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.gauge import best_rigid
from dbbcal.identification.identify import calibrate_campaign
from dbbcal.identification.noise import autocorrelation_time, bar_spec_mm
from dbbcal.identification.observations import ObservationModel

TRUE = {"a2": 0.1, "d4": -0.05, "alpha2": 3e-4, "alpha3": 2e-4, "theta2": 1e-4, "a3": 0.05,
        "d1": 0.3, "alpha1": 2e-4}


@pytest.fixture(scope="module")
def true_robot(epson):
    return epson.perturbed(TRUE)


@pytest.fixture(scope="module")
def noisy(paper_base, true_robot):
    rng = np.random.default_rng(3)
    offs = rng.normal(0.0, 0.05, (30, 3))
    offs[:, 2] = 0.0
    return campaign_from(paper_base, true_robot, "dbb", centre_offsets_mm=offs,
                         noise_mm=0.5e-3, rng=rng)


@pytest.fixture(scope="module")
def noisy_result(noisy):
    return calibrate_campaign(noisy)


def test_noise_helpers():
    assert bar_spec_mm(np.zeros(5)) == pytest.approx(0.7e-3)
    assert bar_spec_mm(np.full(5, 1.0)) == pytest.approx(3.7e-3)
    rng = np.random.default_rng(0)
    assert autocorrelation_time(rng.normal(size=2000)) < 1.3
    smooth = np.sin(np.linspace(0, 2 * np.pi, 360)) + 0.01 * rng.normal(size=360)
    assert autocorrelation_time(smooth) > 20


def test_default_fits_combinations_and_reports_them(noisy_result):
    res = noisy_result
    tr = res.combination_fit
    assert res.converged and res.applied
    assert tr.k_noise <= tr.k_spec < res.identifiability.rank
    d = res.to_json_dict()["trust"]
    # candidates to the structural rank, ordered by their standard error at the noise of
    # the data and labelled by the tolerance (which no longer ends the list)
    assert d["candidates"] == len(d["combinations"]) == tr.basis.rank
    std = [c["std_noise_mm"] for c in d["combinations"]]
    assert std == sorted(std)
    assert [c["within_max_std_at_noise"] for c in d["combinations"]] == \
        [v < d["max_std_mm"] for v in std]
    assert sum(c["within_max_std_at_noise"] for c in d["combinations"]) == tr.k_noise
    fitted = [c for c in d["combinations"] if c["fitted"]]
    assert 0 < len(fitted) == tr.k
    assert all(c["fitted"] for c in d["combinations"][:tr.k])          # a leading set
    # the noise estimate is floored at the bar's specification
    assert all(n["sigma_eff_mm"] >= n["spec_mm"] for n in d["noise_by_setup"].values())


def test_noise_free_data_do_not_admit_every_weak_direction(paper_base, true_robot):
    res = calibrate_campaign(campaign_from(paper_base, true_robot, "dbb"))
    tr = res.combination_fit
    assert tr.k_spec < res.identifiability.rank            # the floor holds some back
    assert all(n.floored for n in tr.noise) or tr.k_noise <= tr.k_spec


def test_memory_and_csv_give_the_same_model(tmp_path, noisy, noisy_result):
    path = write_campaign(tmp_path / "c.toml", replace(noisy, robot_ref="epson-c4-a901"))
    back = calibrate_campaign(read_campaign(path))
    a, b = noisy_result, back
    assert a.combination_fit.k == b.combination_fit.k
    # the free part is fixed by the scaled minimum norm, not by pivoting: every
    # parameter agrees far below its standard error
    fit = a.fitted
    assert np.array_equal(fit, b.fitted)
    diff = np.abs(a.identified_values - b.identified_values)[fit]
    assert np.all(diff < 0.01 * a.std[fit]), (diff / a.std[fit]).max()


def test_decimated_differently_gives_the_same_model_to_noise_level(paper_base, true_robot,
                                                                     noisy_result, noisy):
    half = replace(noisy, circles=[replace(c, data=replace(
        c.data, angle_deg=c.data.angle_deg[1::2], deviation_mm=c.data.deviation_mm[1::2],
        joints_deg=c.data.joints_deg[1::2]), joints_rad=c.joints_rad[1::2])
        for c in noisy.circles])
    res = calibrate_campaign(half)
    a = noisy_result
    # compare the models where it matters: the predicted readings on the campaign's
    # poses (the identified centres refitted), within the combined standard errors
    obs = ObservationModel(paper_base.robot, blocks_from_campaign(noisy))
    free = np.zeros(len(obs.nuisance_names), bool)
    free[[obs.nuisance_names.index(n) for n in a.identifiability.nuisance_identifiable]] = True
    preds = []
    for r in (a, res):
        obs_r = ObservationModel(r.calibrated, obs.blocks)
        nu = obs_r.fit_local_nuisance(obs_r.x0(), obs_r.nuisance0, free)
        preds.append(obs_r.predict(obs_r.x0(), nu))
    d = preds[0] - preds[1]
    assert float(np.sqrt(np.mean(d * d))) < 2e-3       # mm; the noise is 0.5 um per reading


def test_cross_validation_figures_and_held_out_set_ups(noisy_result):
    cv = noisy_result.to_json_dict()["trust"]["cross_validation"]
    folds = cv["folds"]
    # 30 set-ups, none of which lowers a candidate's rank when left out
    assert folds["kind"] == "leave-one-set-up-out" and folds["count"] == 30
    assert set(cv["by_setup"]) == {f["name"] for f in folds["folds"]}
    h = cv["held_out_rms_mm"]
    assert h["after"] < h["before"]
    # the smallest candidate within one standard error of the lowest CV error
    curve = cv["curve"]
    best = min(range(len(curve)), key=lambda k: curve[k]["cv_mse_mm2"])
    assert cv["best"] == best
    within = [k for k, c in enumerate(curve)
              if c["cv_mse_mm2"] <= curve[best]["cv_mse_mm2"]
              + c["se_of_difference_to_best_mm2"]]
    assert cv["chosen"] == within[0] == noisy_result.combination_fit.k
    # every candidate's fold spread is recorded, one RMS per fold
    assert all(len(c["fold_rms_mm"]) == 30 for c in curve)


def test_the_selection_is_linearised_at_the_chosen_fit(noisy_result):
    """Each pass of the selection is linearised at the fit of what the pass before chose,
    and the last is linearised at its own choice (or the passes ran out)."""
    from dbbcal.identification.default_fit import SELECTION_PASSES

    passes = noisy_result.combination_fit.cv["passes"]
    assert 1 <= len(passes) <= SELECTION_PASSES
    for before, after in itertools.pairwise(passes):
        assert after["linearised_at_combinations"] == before["chosen"]
        assert after["linearised_at_families"] == before["families"]
    last = passes[-1]
    assert last["chosen"] == noisy_result.combination_fit.k
    # the first pass is linearised at the fit along the combinations labelled within the
    # tolerance; it chose more here, so a second pass ran at that choice
    assert passes[0]["linearised_at_combinations"] == noisy_result.combination_fit.k_noise
    if passes[0]["chosen"] != passes[0]["linearised_at_combinations"]:
        assert len(passes) >= 2
    if len(passes) < SELECTION_PASSES:
        assert last["linearised_at_combinations"] == last["chosen"]


def test_held_out_residuals_per_circle_match_the_fold_figures(noisy, noisy_result):
    """Every circle's residuals under the fold that held its set-up out: what the report's
    'after' uses; their RMS per set-up is the cross-validation's by-set-up figure."""
    held = noisy_result.held_out
    assert set(held) == {c.name for c in noisy.circles}
    cv = noisy_result.to_json_dict()["trust"]["cross_validation"]
    for c in noisy.circles:
        assert held[c.name].shape == (c.n_samples,) and np.all(np.isfinite(held[c.name]))
    for setup, d in cv["by_setup"].items():
        e = np.concatenate([held[c.name] for c in noisy.circles if c.setup == setup])
        assert float(np.sqrt(np.mean(e * e))) == pytest.approx(d["after_mm"], rel=1e-12)

    from dbbcal.workflow.outcomes import (
        circle_outcomes,
        held_out_predictions,
        identified_setup,
    )

    nuis, off = identified_setup(noisy_result)
    outcomes, _, _ = circle_outcomes(noisy, noisy_result.calibrated, nuis, off,
                                     held_out=held_out_predictions(noisy_result))
    assert all(o.held_out for o in outcomes)


def test_one_set_up_is_not_applied(paper_base, true_robot):
    one = campaign_from(replace(paper_base, circles=paper_base.circles[:1]), true_robot, "dbb")
    try:
        res = calibrate_campaign(one)
    except ComputationError as exc:                      # nothing determined at all
        assert "no combination" in str(exc)
        return
    assert not res.applied
    assert np.array_equal(res.identified_values, res.nominal_values)
    # one circle of 36 readings cannot be cut into the 8 folds the rule needs
    assert "the rule needs 8" in res.combination_fit.reason


def test_cluster_standard_errors_cover_correlated_noise(paper_base, true_robot):
    """Smooth (correlated) per-circle errors: the cluster-robust standard errors are larger
    than the white-noise ones would be, and the noise estimate sees the correlation."""
    rng = np.random.default_rng(4)
    camp = campaign_from(paper_base, true_robot, "dbb")
    circles = []
    for c in camp.circles:
        a = np.radians(c.data.angle_deg)
        wave = 2e-3 * np.sin(2 * a + rng.uniform(0, 2 * np.pi))
        circles.append(replace(c, data=replace(c.data, deviation_mm=c.data.deviation_mm + wave)))
    res = calibrate_campaign(replace(camp, circles=circles))
    assert min(n.tau for n in res.combination_fit.noise) > 3
    combos = [c for c in res.combination_fit.combinations() if c["fitted"]]
    assert combos
    assert all(np.isfinite(c["std_cluster_mm"]) and c["std_cluster_mm"] > c["std_mm"] > 0
               for c in combos)


def test_gauge_zero_rigid_displacement(paper_base, noisy, noisy_result):
    res = noisy_result
    g = res.combination_fit.gauge
    assert g["applied"] and g["over"] == "validity domain sampling"
    q = res.combination_fit.domain_sampling.q                  # the stated sampling of the domain
    assert q.shape[0] == g["sampling"]["poses"] >= 3
    p_n = res.nominal.fk_positions(q).T
    p_c = res.calibrated.fk_positions(q).T
    r, t = best_rigid(p_c, p_n)
    assert np.abs(r - np.eye(3)).max() < 1e-9 and np.abs(t).max() < 1e-6
    # the readings are unchanged by the gauge: the reported residual is the one of the
    # gauge-fixed model with the gauge-fixed centres
    obs = ObservationModel(res.calibrated, blocks_from_campaign(noisy))
    e = obs.measured - obs.predict(obs.x0(), res.nuisance_values)
    assert float(np.sqrt(np.mean(e * e))) == pytest.approx(res.residual_rms_after_mm,
                                                           rel=1e-9)


def test_fitted_centre_heights_are_held(noisy_result):
    assert not any(n.endswith(":cz") for n in noisy_result.identifiability.nuisance_identifiable)


def test_combination_shares_add_up_and_match_the_nonlinear_change(noisy, noisy_result):
    """The per-circle shares of the fitted combinations (workflow.combination_shares) add to 1, and
    the sum of the re-centred contributions is the re-centred change of the readings the
    fitted step makes on the non-linear model, to first order."""
    from dbbcal.identification.blocks import blocks_from_campaign
    from dbbcal.identification.observations import ObservationModel
    from dbbcal.workflow.combination_shares import combination_shares

    shares = combination_shares(noisy_result, noisy)
    assert set(shares) == {c.name for c in noisy.circles}
    tr = noisy_result.combination_fit
    for parts in shares.values():
        assert len(parts) == tr.k
        assert sum(p.share for p in parts) == pytest.approx(1.0, abs=1e-12)
    camp = noisy.resolved()
    nominal = camp.robot
    cols = np.array([nominal.param_names.index(n) for n in tr.names])
    obs = ObservationModel(nominal, blocks_from_campaign(camp), columns=cols)
    x0 = obs.x0()
    x1 = x0 + tr.basis.physical(tr.k) @ np.asarray(tr.z)[:tr.k]
    free = np.ones(obs.nuisance0.size, bool)
    p0 = obs.predict(x0, obs.fit_local_nuisance(x0, obs.nuisance0, free))
    p1 = obs.predict(x1, obs.fit_local_nuisance(x1, obs.nuisance0, free))
    change = obs.block_residuals(p1 - p0)
    for c in camp.circles:
        rms = float(np.sqrt(np.mean(change[c.name] ** 2)))
        # the contributions are not orthogonal on one circle: bound the sum by its parts
        parts = [p.rms_mm for p in shares[c.name]]
        assert rms <= 1.05 * sum(parts)
        assert rms >= 0.5 * max(parts) - 0.5 * sum(sorted(parts)[:-1])


def test_gauge_keeps_absolute_error_of_a_3d_program_no_worse(epson, paper_base):
    """Issue 9 item 4: compensation must not move a program by what the bar cannot see.
    Noise-free, effect-free DBB data; a random 3-D program (tool down) compensated and run
    on the true robot: with the gauge the absolute error is not above the nominal's, and
    the error after a best rigid fit is the same with and without it (measured, seed 1:
    nominal 774 um absolute / 98 um after a rigid fit; gauge 759 / 9.9 um)."""
    from dbbcal.compensation.joint_correction import compensate_poses
    from dbbcal.simulate.geometric import draw_geometric_errors
    from dbbcal.simulate.instruments import joint_commands

    true = epson.perturbed(draw_geometric_errors(epson, 0.2, np.radians(0.03),
                                                 np.random.default_rng([1, 1])))
    camp = campaign_from(paper_base, true, "dbb")
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-250, 250, 40), rng.uniform(450, 750, 40),
                           rng.uniform(0, 300, 40)])
    qn = joint_commands(epson, pts, (180.0, 0.0, 0.0))

    def errors(model):
        q = compensate_poses(model, epson.fk(qn), qn, position_only=True).q
        p = true.fk_positions(q)
        r, t = best_rigid(p.T, pts.T)
        f = (r @ p.T).T + t - pts
        return (float(np.sqrt(np.mean(np.sum((p - pts) ** 2, axis=1)))),
                float(np.sqrt(np.mean(np.sum(f * f, axis=1)))))

    nominal = errors(epson)
    gauged = errors(calibrate_campaign(camp).calibrated)
    free = errors(calibrate_campaign(camp, gauge=False).calibrated)
    assert gauged[0] <= nominal[0]
    # the same to 1 %: the gauged program runs at slightly other joints, where the true
    # robot's errors differ a little (measured 9.90 vs 9.89 um)
    assert gauged[1] == pytest.approx(free[1], rel=0.01)
    assert gauged[1] < 0.2 * nominal[1]
