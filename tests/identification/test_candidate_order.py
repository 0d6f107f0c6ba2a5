"""The standard errors that order the candidates come from the residual of the largest
candidate (every combination fitted), so that a combination's own unexplained signal is
not counted as its noise (issue 20, docs/method.md section 4.1 item 2)."""

from __future__ import annotations

import numpy as np
import pytest

import dbbcal
from dbbcal.identification.combinations import CombinationBasis, full_rank_residual
from dbbcal.identification.identify import calibrate_campaign
from dbbcal.simulate.effects import default_effects
from dbbcal.simulate.poses import PoseCellConfig, write_virtual_pose_campaign


class _Weights:
    def __init__(self, w):
        self.weights = w


def test_full_rank_residual_is_the_projection_with_the_hc1_factor():
    rng = np.random.default_rng(3)
    m, r = 40, 5
    u, _ = np.linalg.qr(rng.normal(size=(m, r)))
    basis = CombinationBasis(scale=np.ones(r), s=np.ones(r), v=np.eye(r), u=u,
                             length_scale_mm=1.0)
    w = rng.uniform(0.5, 2.0, m)
    signal = u @ rng.normal(size=r)                   # weighted, inside the basis
    noise = rng.normal(size=m)
    noise -= u @ (u.T @ noise)                        # weighted, outside it
    e_mm = (signal + noise) / w
    got = full_rank_residual(basis, _Weights(w), e_mm)
    # the basis's patterns are gone, the rest is kept, scaled by sqrt(m / (m - r))
    assert np.abs(u.T @ (got * w)).max() < 1e-12
    np.testing.assert_allclose(got * w, noise * np.sqrt(m / (m - r)), rtol=1e-12,
                               atol=1e-12)


@pytest.fixture(scope="module")
def tracker(tmp_path_factory):
    """A geometric robot measured by a tracker at 30 poses, white noise at the stated
    0.01 mm: every combination's standard error is about 1 / s_i (weights 1 / sigma)."""
    out = tmp_path_factory.mktemp("order") / "c"
    cfg = PoseCellConfig(seed=4, n_poses=30, noise_mm=0.01, effects=default_effects().off())
    write_virtual_pose_campaign(out, cfg)
    return dbbcal.read_campaign(out / "campaign.toml")


def test_an_unfitted_combination_is_not_ordered_by_its_own_signal(tracker):
    res = calibrate_campaign(tracker)
    combos = res.combination_fit.combinations()
    assert len(combos) == res.combination_fit.basis.rank > 10
    # the white noise's standard error: 1 / s_i (floored there at the stated noise);
    # 30 poses as clusters estimate it to about sqrt(2 / 30) = 26 % (one sigma), so
    # 1.8 is three sigma above. The residual of the first fit (26 of the 27
    # combinations) still holds the last one's signal: counted as its noise, that
    # combination's standard error was 3.5 / s_i (measured, before this rule), and
    # others' 1.3-2.3 / s_i; now at most 1.24 / s_i
    ratio = np.array([c["std_noise_mm"] * c["singular_value"] for c in combos])
    assert ratio.max() < 1.8, ratio


class _Report:
    def __init__(self):
        self.paragraphs, self.tables = [], []

    def add_heading(self, text):
        pass

    def add_paragraph(self, text):
        self.paragraphs.append(text)

    def add_table(self, header, rows, caption=""):
        self.tables.append(rows)


def test_the_report_states_the_passes_and_the_geometry_given_the_families():
    from dbbcal.report.selection_section import add_selection_section

    curve = [{"candidate": j, "label": f"{j}", "cv_rms_mm": 0.1 / (j + 1),
              "within_one_se_of_best": j == 2, "fold_spread_mm": {}} for j in range(3)]
    trust = {"max_std_mm": 0.05, "cross_validation": {
        "curve": curve, "chosen": 2, "best": 2, "rule": "r", "folds": {},
        "geometry_given_families": {"chosen": 1, "before": 2, "best": 1,
                                    "cv_rms_mm": [0.1, 0.02, 0.03]},
        "passes": [{"linearised_at_combinations": 1, "linearised_at_families": [],
                    "chosen": 2, "families": ["servo"]},
                   {"linearised_at_combinations": 2, "linearised_at_families": ["servo"],
                    "chosen": 1, "families": ["servo"]}]}}
    rep = _Report()
    add_selection_section(rep, trust)
    text = " ".join(rep.paragraphs)
    assert "chosen again by the same rule: 1 combination(s) (before the families: 2" in text
    assert "20.00 µm" in text
    assert "at 1 combination(s), chose 2; at 2 combination(s) and servo, chose 1" in text
