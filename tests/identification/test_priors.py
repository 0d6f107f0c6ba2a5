"""Manufacturing-tolerance priors (MAP / Tikhonov) in the default fit, and their file.

The campaign is the golden one (tests/data/golden-campaign: six virtual-cell planes,
both directions, two interferometer lines; four combinations fitted, the weakest determined
with a standard error of about 0.1 mm at L_c), so every fit here takes well under a second.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dbbcal.campaign import read_campaign
from dbbcal.cli import main
from dbbcal.errors import InputError
from dbbcal.identification.identify import calibrate_campaign
from dbbcal.identification.priors import Priors, read_priors

CAMPAIGN = Path(__file__).resolve().parents[1] / "data" / "golden-campaign" / "campaign.toml"


@pytest.fixture(scope="module")
def golden():
    camp = read_campaign(CAMPAIGN)
    return camp, calibrate_campaign(camp, families=())   # the geometry's priors


def _uniform(sigma_mm: float, lc: float, **params) -> Priors:
    """Every length sigma_mm, every angle sigma_mm / L_c: the L_c-scaled metric."""
    return Priors("<test>", dict(params), sigma_mm, math.degrees(sigma_mm / lc))


def _fitted(res) -> list[dict]:
    return [c for c in res.combination_fit.combinations() if c["fitted"]]


def test_zero_information_prior_reproduces_the_fit_without_priors(golden):
    camp, r0 = golden
    lc = r0.combination_fit.basis.length_scale_mm
    r1 = calibrate_campaign(camp, families=(), priors=_uniform(1e6, lc))
    assert r1.converged and r1.applied and r1.combination_fit.k == r0.combination_fit.k
    # prior weight (s / sigma)^2 ~ 4e-14 of a reading's: equal to the solver's precision
    # where the solver stops along a weak fitted combination (standard error 0.26 mm)
    # moves with rounding: to 1e-4 of each value's standard error (as the golden test)
    diff = np.abs(r1.identified_values - r0.identified_values)
    assert np.all(diff <= 1e-4 * np.nan_to_num(r0.std, nan=0.0) + 1e-9)
    # (atol: a parameter the fitted combinations barely move has a standard error at the
    # rounding level, 1e-13 mm, which no relative tolerance compares)
    # (rtol: the standard errors move with that stop, measured 3e-6 relative)
    np.testing.assert_allclose(r1.std[r0.fitted], r0.std[r0.fitted], rtol=3e-5, atol=1e-10)
    assert r1.combination_fit.priors["source"] == "<test>"
    assert r0.combination_fit.priors is None


def test_prior_pulls_the_weak_combination_toward_its_mean_and_shrinks_its_std(golden):
    camp, r0 = golden
    lc = r0.combination_fit.basis.length_scale_mm
    sigma = 0.1                               # mm at L_c: about the weakest's own std
    r1 = calibrate_campaign(camp, families=(), priors=_uniform(sigma, lc))
    assert r1.converged and r1.applied
    # the fitted combination the data determine worst (cluster-robust standard error)
    i = max(range(len(_fitted(r0))), key=lambda j: _fitted(r0)[j]["std_cluster_mm"])
    c0, c1 = _fitted(r0)[i], _fitted(r1)[i]
    assert c0["std_cluster_mm"] > 0.05               # weak: comparable to the prior
    # the prior mean is the nominal (combination value 0): pulled toward it
    assert 0.0 < c1["value_mm"] / c0["value_mm"] < 0.9
    # with the L_c-scaled sigmas every combination has the prior std sigma, so the
    # posterior std is about (1/std^2 + 1/sigma^2)^-1/2 (the data part is re-estimated
    # from the new residuals, hence 10 %)
    want = (c0["std_cluster_mm"] ** -2 + sigma ** -2) ** -0.5
    assert c1["std_cluster_mm"] < c0["std_cluster_mm"]
    assert c1["std_cluster_mm"] == pytest.approx(want, rel=0.1)
    # the well-determined combination hardly moves
    assert _fitted(r1)[0]["value_mm"] == pytest.approx(_fitted(r0)[0]["value_mm"], rel=0.1)


def test_prior_mean_is_followed(golden):
    camp, r0 = golden
    i = r0.param_names.index("d3")
    lc = r0.combination_fit.basis.length_scale_mm
    lo = calibrate_campaign(camp, families=(), priors=_uniform(10.0, lc, d3=(0.05, 0.0)))
    hi = calibrate_campaign(camp, families=(), priors=_uniform(10.0, lc, d3=(0.05, 0.5)))
    d_lo = lo.identified_values[i] - lo.nominal_values[i]
    d_hi = hi.identified_values[i] - hi.nominal_values[i]
    # a tight d3 prior among loose ones: the free part (min prior-weighted norm) leaves
    # d3 at its prior mean and moves the loose parameters instead
    assert abs(d_lo) < 0.01 and abs(d_hi - 0.5) < 0.01
    assert abs(d_lo - (r0.identified_values[i] - r0.nominal_values[i])) > 0.1


def _file(tmp_path, text: str) -> Path:
    p = tmp_path / "priors.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_read_priors(tmp_path):
    p = read_priors(_file(tmp_path, "[default]\nlength_sigma_mm = 0.5\nangle_sigma_deg = 0.05\n"
                                    "[param.d3]\nsigma = 0.2\ndelta = 0.05\n"))
    assert p.params == {"d3": (0.2, 0.05)} and p.length_sigma_mm == 0.5


@pytest.mark.parametrize("text, match", [
    ("[default]\nlength_sigma = 0.5\n", r"\[default\]: unknown key 'length_sigma'"),
    ("[param.d3]\nsigma = -1\n", r"\[param.d3\] sigma must be a positive number"),
    ("[param.d3]\ndelta = 0.1\n", r"\[param.d3\]: missing key 'sigma'"),
    ("[param.d3]\nsigma = 0.1\nmean = 2\n", r"unknown key 'mean'"),
    ("[priors]\n", r"unknown key 'priors'"),
    ("", "no priors"),
    ("[param.d3\nsigma = 1", "priors.toml"),
])
def test_bad_priors_file(tmp_path, text, match):
    f = _file(tmp_path, text)
    with pytest.raises(InputError, match=match) as exc:
        read_priors(f)
    assert str(f) in str(exc.value)


def test_priors_checked_against_the_robot(tmp_path, golden):
    camp, _ = golden
    names = camp.robot.param_names[:camp.robot.n_kinematic]
    with pytest.raises(InputError, match=r"\[param.d33\]: .* no parameter 'd33'"):
        read_priors(_file(tmp_path, "[param.d33]\nsigma = 1\n")).for_model(camp.robot, names)
    with pytest.raises(InputError, match=r"no sigma for parameter 'theta1'.*angle_sigma_deg"):
        read_priors(_file(tmp_path, "[default]\nlength_sigma_mm = 1\n")).for_model(
            camp.robot, names)


def test_cli_priors(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[param.d3]\nsigma = 0\n", encoding="utf-8")
    r = CliRunner().invoke(main, ["calibrate", str(CAMPAIGN), "--out", str(tmp_path / "a"),
                                  "--quiet", "--priors", str(bad)])
    assert r.exit_code == 2, r.output
    assert str(bad) in r.output and "sigma" in r.output
    assert not (tmp_path / "a" / "results.json").exists()
    good = tmp_path / "good.toml"
    good.write_text("[default]\nlength_sigma_mm = 0.5\nangle_sigma_deg = 0.05\n",
                    encoding="utf-8")
    r = CliRunner().invoke(main, ["calibrate", str(CAMPAIGN), "--out", str(tmp_path / "b"),
                                  "--quiet", "--priors", str(good)])
    assert r.exit_code in (0, 1), r.output
    res = json.loads((tmp_path / "b" / "results.json").read_text(encoding="utf-8"))
    assert res["trust"]["priors"]["source"] == str(good)
    assert res["trust"]["priors"]["default"]["angle_sigma_deg"] == 0.05


def test_config_priors(tmp_path):
    from dbbcal.identification.config import CalibrationConfig

    f = _file(tmp_path, "[default]\nlength_sigma_mm = 0.5\nangle_sigma_deg = 0.05\n")
    cfg = CalibrationConfig(priors=str(f))
    assert isinstance(cfg.resolved_priors(), Priors)
    assert cfg.to_json_dict()["priors"] == str(f)
    with pytest.raises(InputError, match="default rule only"):
        CalibrationConfig(method="paper", priors=str(f))
    with pytest.raises(InputError, match="default rule only"):
        calibrate_campaign(read_campaign(CAMPAIGN), "paper", priors=read_priors(f))
