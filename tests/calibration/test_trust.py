"""The default fit (rule "auto"): combinations the data determine, noise from the data,
leave-set-ups-out cross-validation, cluster-robust standard errors, the rigid gauge."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from dbbcal.calibration.campaign import read_campaign, write_campaign
from dbbcal.calibration.gauge import best_rigid
from dbbcal.calibration.identify import calibrate_campaign
from dbbcal.calibration.noise import autocorrelation_time, bar_spec_mm
from dbbcal.calibration.observations import ObservationModel, blocks_from_campaign
from dbbcal.errors import ComputationError

from .conftest import campaign_from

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
    tr = res.trust
    assert res.converged and res.applied
    assert 0 < tr.k <= tr.k_noise <= tr.k_spec < res.identifiability.rank
    d = res.to_json_dict()["trust"]
    fitted = [c for c in d["combinations"] if c["fitted"]]
    assert len(fitted) == tr.k
    # every fitted combination is determined to the stated tolerance, the first
    # unfitted one is not (or cross-validation stopped earlier)
    assert all(c["std_noise_mm"] < d["max_std_mm"] for c in fitted)
    if tr.k == tr.k_noise and tr.k < len(d["combinations"]):
        assert d["combinations"][tr.k]["std_noise_mm"] >= d["max_std_mm"]
    # the noise estimate is floored at the bar's specification
    assert all(n["sigma_eff_mm"] >= n["spec_mm"] for n in d["noise_by_setup"].values())


def test_noise_free_data_do_not_admit_every_weak_direction(paper_base, true_robot):
    res = calibrate_campaign(campaign_from(paper_base, true_robot, "dbb"))
    tr = res.trust
    assert tr.k_spec < res.identifiability.rank            # the floor holds some back
    assert all(n.floored for n in tr.noise) or tr.k_noise <= tr.k_spec


def test_memory_and_csv_give_the_same_model(tmp_path, noisy, noisy_result):
    path = write_campaign(tmp_path / "c.toml", replace(noisy, robot_ref="epson-c4-a901"))
    back = calibrate_campaign(read_campaign(path))
    a, b = noisy_result, back
    assert a.trust.k == b.trust.k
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
    assert len(cv["folds"]) == 30
    assert set(cv["by_setup"]) == set(cv["folds"])
    h = cv["held_out_rms_mm"]
    assert h["after"] < h["before"]
    cand = cv["candidates_rms_mm"]
    assert cv["chosen"] == min(cand, key=lambda k: cand[k])


def test_one_set_up_is_not_applied(paper_base, true_robot):
    one = campaign_from(replace(paper_base, circles=paper_base.circles[:1]), true_robot, "dbb")
    try:
        res = calibrate_campaign(one)
    except ComputationError as exc:                      # nothing determined at all
        assert "no combination" in str(exc)
        return
    assert not res.applied
    assert np.array_equal(res.identified_values, res.nominal_values)
    assert "at least 3 set-ups" in res.trust.reason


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
    assert min(n.tau for n in res.trust.noise) > 3
    combos = [c for c in res.trust.combinations() if c["fitted"]]
    assert combos
    assert all(np.isfinite(c["std_cluster_mm"]) and c["std_cluster_mm"] > c["std_mm"] > 0
               for c in combos)


def test_gauge_zero_rigid_displacement(paper_base, noisy, noisy_result):
    res = noisy_result
    g = res.trust.gauge
    assert g["applied"]
    q = np.vstack([c.joints_rad for c in paper_base.circles])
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
