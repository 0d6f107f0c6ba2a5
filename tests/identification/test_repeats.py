"""Issue 9: repeated circles give the measured noise floor (identification/noise.py)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from campaign_helpers import campaign_from
from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.identify import calibrate_campaign
from dbbcal.identification.noise import repeat_noise, repeat_pairs
from dbbcal.identification.observations import ObservationModel

TRUE = {"a2": 0.1, "d4": -0.05, "alpha2": 3e-4, "theta2": 1e-4, "a3": 0.05}
NOISE_MM = 3e-3           # above the bar's specification (about 1 um here): the floor shows


@pytest.fixture(scope="module")
def repeated(epson, paper_base):
    """The 30-circle campaign, every circle run twice (``NAME-r2``, same set-up and
    program), a smooth pose-repeatable misfit (the same in both runs) and independent
    reading noise of 3 um in each run."""
    true = epson.perturbed(TRUE)
    rng = np.random.default_rng(7)
    base = campaign_from(paper_base, true, "dbb")
    circles = []
    for run in (1, 2):
        for c in base.circles:
            a = np.radians(c.data.angle_deg)
            rough = 4e-3 * np.sin(7 * a + len(c.name))       # repeats with the pose
            dev = c.data.deviation_mm + rough + rng.normal(0.0, NOISE_MM, a.shape)
            circles.append(replace(c, name=c.name + ("" if run == 1 else "-r2"),
                                   setup=c.setup or c.name,
                                   data=replace(c.data, deviation_mm=dev)))
    return replace(base, circles=circles)


def test_repeats_are_found_and_measure_the_noise(repeated):
    obs = ObservationModel(repeated.robot, blocks_from_campaign(repeated))
    pairs = repeat_pairs(obs)
    assert len(pairs) == 30
    assert all(obs.blocks[b].name == obs.blocks[a].name + "-r2" for a, b in pairs)
    rep = repeat_noise(obs)
    # 30 x 35 successive differences: the noise to a few %; the 4 um pose-repeatable
    # misfit cancels (one pass would count it)
    assert rep.sigma == pytest.approx(NOISE_MM, rel=0.06)
    assert set(rep.sigma_by_setup) == set(obs.setup_names)


def test_a_ccw_cw_pair_is_not_a_repeat(paper_base, epson):
    """CCW and CW of one placement run nearly the same poses but not sample by sample."""
    c = paper_base.circles[0]
    cw = replace(c, name=c.name + "-cw", direction="cw", joints_rad=c.joints_rad[::-1],
                 data=replace(c.data, angle_deg=c.data.angle_deg[::-1],
                              deviation_mm=c.data.deviation_mm[::-1],
                              joints_deg=c.data.joints_deg[::-1]))
    two = replace(paper_base, circles=[replace(c, setup="S"), replace(cw, setup="S")])
    obs = ObservationModel(epson, blocks_from_campaign(campaign_from(two, epson, "dbb")))
    assert repeat_pairs(obs) == []
    assert repeat_noise(obs) is None


def test_measured_floor_is_used_and_reported(repeated):
    res = calibrate_campaign(repeated)
    tr = res.to_json_dict()["trust"]
    assert tr["random_error"]["source"] == "repeats"
    assert tr["random_error"]["repeats"]["sigma_mm"] == pytest.approx(NOISE_MM, rel=0.06)
    for n in tr["noise_by_setup"].values():
        assert n["repeat_noise_mm"] > n["spec_mm"]          # 3 um against about 1 um
        assert n["sigma_eff_mm"] >= n["repeat_noise_mm"]
    # the first pass of the rule uses the measured floor, not the bar's specification
    from dbbcal.identification.combinations import combination_std

    obs = ObservationModel(repeated.robot, blocks_from_campaign(repeated))
    floor = {n: max(d["spec_mm"], d["repeat_noise_mm"]) for n, d in tr["noise_by_setup"].items()}
    want = combination_std(res.combination_fit.basis, obs, floor)
    assert np.allclose(res.combination_fit.std_spec, want, rtol=1e-9)
    # the random error is the measured noise propagated (white): the same formula
    sig = {n: d["repeat_noise_mm"] for n, d in tr["noise_by_setup"].items()}
    k = res.combination_fit.k
    fit = res.combination_fit
    assert np.allclose(fit.std_random[:k], combination_std(fit.basis, obs, sig)[:k],
                       rtol=1e-9)


def test_without_repeats_the_random_error_is_labelled_an_upper_bound(paper_base, epson):
    rng = np.random.default_rng(3)
    res = calibrate_campaign(campaign_from(paper_base, epson.perturbed(TRUE), "dbb",
                                           noise_mm=0.5e-3, rng=rng))
    info = res.to_json_dict()["trust"]["random_error"]
    assert info["source"] == "successive-differences" and info["repeats"] is None
    assert "upper bound" in info["note"]
    assert all("repeat_noise_mm" not in n
               for n in res.to_json_dict()["trust"]["noise_by_setup"].values())


def test_the_same_ball_path_with_other_joints_is_not_a_repeat(paper_base, epson):
    """A designed campaign runs one ball path about one pivot with several tool
    orientations: the ball positions agree sample by sample, the joints do not (here the
    wrist flipped: q4 + pi, -q5, q6 + pi give the same flange frame)."""
    c = paper_base.circles[0]
    q = c.joints_rad.copy()
    q[:, 3] += np.pi
    q[:, 4] *= -1.0
    q[:, 5] += np.pi
    flipped = replace(c, name=c.name + "-flip", joints_rad=q,
                      data=replace(c.data, joints_deg=np.degrees(q)))
    assert np.allclose(epson.fk_positions(q), epson.fk_positions(c.joints_rad), atol=1e-9)
    two = replace(paper_base, circles=[replace(c, setup="S"), replace(flipped, setup="S")])
    obs = ObservationModel(epson, blocks_from_campaign(campaign_from(two, epson, "dbb")))
    assert repeat_pairs(obs) == []
    # and the same joints again are one
    again = replace(paper_base, circles=[replace(c, setup="S"),
                                         replace(c, name=c.name + "-r2", setup="S")])
    obs = ObservationModel(epson, blocks_from_campaign(campaign_from(again, epson, "dbb")))
    assert len(repeat_pairs(obs)) == 1
