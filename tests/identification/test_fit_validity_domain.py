"""One validity-domain type: the default fit's record of what its readings covered is a
:class:`~dbbcal.campaign.validity_domain.ValidityDomain` like the model file's, with the box
of the tool positions; results.json keeps its short form."""

from __future__ import annotations

import numpy as np
import pytest

from dbbcal.campaign.validity_domain import ValidityDomain
from dbbcal.compensation.validity import check_program, validity_domain
from dbbcal.identification.blocks import blocks_from_campaign
from dbbcal.identification.default_fit import (
    RECORDED_ORIENTATIONS,
    domain_summary,
    validity_domain_of_readings,
)
from dbbcal.identification.observations import ObservationModel


@pytest.fixture(scope="module")
def fit_domain(paper_base):
    camp = paper_base.resolved()
    return validity_domain_of_readings(ObservationModel(camp.robot, blocks_from_campaign(camp)))


def test_the_fit_domain_is_the_campaign_domain_with_a_box(fit_domain, paper_base):
    """On the paper's campaign (nominal joints) the readings' domain and the commanded
    circles' domain agree: one xy plane kind at z = 120 mm with 30 circles, one tool
    orientation, the 150 mm bar, the same joint range; the hulls agree to the IK's
    rounding (the readings' joints reach the commanded points)."""
    cmd = validity_domain(paper_base)
    assert isinstance(fit_domain, ValidityDomain)
    (p,), (c,) = fit_domain.planes, cmd.planes
    assert (p.plane, p.circles, p.height_mm) == (c.plane, c.circles, c.height_mm)
    assert fit_domain.bar_lengths_mm == cmd.bar_lengths_mm
    assert np.allclose(fit_domain.joint_range, cmd.joint_range, atol=1e-6)
    assert np.allclose(p.hull_mm, c.hull_mm, atol=1e-6)
    assert np.allclose(fit_domain.tool_rpy_deg, [[180.0, 0.0, 0.0]])
    lo, hi = (np.array(v) for v in fit_domain.positions_mm)
    assert np.all(lo <= hi) and hi[2] - lo[2] < 1e-6     # one height


def test_the_fit_domain_checks_programs_and_round_trips(fit_domain, paper_base):
    q = np.vstack([c.joints_rad for c in paper_base.resolved().circles])
    assert check_program(fit_domain, paper_base.robot, q) == []
    doc = fit_domain.to_dict()
    assert set(doc["positions_mm"]) == {"min", "max"}
    assert ValidityDomain.from_dict(doc) == fit_domain
    assert "positions_mm" not in validity_domain(paper_base).to_dict()   # the model file's
    bad = dict(doc, positions_mm={"min": [0.0, 0.0, 1.0], "max": [0.0, 0.0, 0.0]})
    with pytest.raises(ValueError, match="positions_mm: min above max"):
        ValidityDomain.from_dict(bad)


def test_results_json_form(fit_domain):
    doc = domain_summary(fit_domain)
    assert list(doc) == ["planes", "tool_rpy_deg", "tool_orientations", "positions_mm", "note"]
    assert doc["planes"] == {"xy": {"normal_coordinate_mm": [120.0, 120.0]}}
    assert doc["tool_orientations"] == 1 and len(doc["tool_rpy_deg"]) <= RECORDED_ORIENTATIONS
    assert domain_summary(None) == {}
