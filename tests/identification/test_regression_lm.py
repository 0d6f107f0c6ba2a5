"""Regression: LM must never end worse than it started, nor call that converged.

The bug: with the set-up centre balls eliminated by variable projection, each set-up's
fit was an undamped Gauss-Newton iteration warm-started from the previous evaluation.
When a centre height ``cz`` is fitted (the identifiability analysis calls it identifiable
as soon as the logged path leaves the circle plane a little, e.g. motor joints after the
servo lag) its first-order column is tiny while the second-order curvature of the bar
length is not, so the Gauss-Newton step in ``cz`` was tens of mm and the set-up residual
grew (0.17 -> 2.6 mm on one set-up of the virtual cell); the reduced residual LM saw was
then neither the minimum over the centres nor a function of the robot parameters alone,
and the result was reported worse than the start with ``converged=True``.
"""

from __future__ import annotations

import numpy as np
import pytest

from campaign_helpers import campaign_from
from dbbcal.identification.blocks import DbbBlock
from dbbcal.identification.identify import calibrate_campaign, identify
from dbbcal.identification.observations import ObservationModel


def _tilted_short_circles(epson, paper_base, n_circles=4):
    """Circles whose logged joints put the nominal path slightly off its plane (joint 2
    wobbles by 2e-5 rad, about 0.01 mm at the tool) and whose readings say the circle is
    0.03 mm short of the bar (seeded 1 um noise): no centre height explains a short
    circle (sqrt(R^2 + dz^2) >= R), so the best ``cz`` is near nominal while its
    first-order column is almost zero: the case where Gauss-Newton diverged."""
    rng = np.random.default_rng(0)
    blocks = []
    for c in paper_base.circles[:n_circles]:
        q = c.joints_rad.copy()
        ang = np.linspace(0.0, 2.0 * np.pi, q.shape[0], endpoint=False)
        q[:, 1] += 2e-5 * np.sin(ang)
        meas = -0.03 + rng.normal(0.0, 1e-3, q.shape[0])
        blocks.append(DbbBlock(name=c.name, q=q, measured=meas, centre_mm=c.centre_mm,
                               bar_length_mm=paper_base.bar_length_mm))
    return blocks


def _recomputed_rms(obs, res) -> float:
    pred = obs.predict(res.identified_values, res.nuisance_values)
    return float(np.sqrt(np.mean((obs.measured - pred) ** 2)))


def test_set_up_fit_never_raises_a_set_up_residual(epson, paper_base):
    obs = ObservationModel(epson, _tilted_short_circles(epson, paper_base))
    x0, n0 = obs.x0(), obs.nuisance0
    free = np.ones(n0.size, bool)                       # cz fitted as well
    r0 = obs.block_residuals(obs.residuals(x0, n0))
    nu = obs.fit_local_nuisance(x0, n0, free)
    r1 = obs.block_residuals(obs.residuals(x0, nu))
    for name in r0:
        # monotone up to the rounding of the cost (1e-12 relative is 1e4 times it); the
        # old Gauss-Newton went 0.18 -> 16.7 on P04 with cz moved 29 mm
        assert np.linalg.norm(r1[name]) <= np.linalg.norm(r0[name]) * (1 + 1e-12), name
    nu_s, failed = obs.fit_local_nuisance(x0, n0, free, return_status=True)
    assert failed == [] and np.array_equal(nu_s, nu)
    # the centre heights stay near nominal (no real height explains a short circle)
    assert np.abs(nu - n0).max() < 0.01
    # a fixed point: fitting again from its own result does not move it
    nu2 = obs.fit_local_nuisance(x0, nu, free)
    assert np.abs(nu2 - nu).max() < 1e-6


@pytest.mark.parametrize("column", ["alpha3", "a3", "beta2"])
def test_lm_never_ends_worse_than_the_start(epson, paper_base, column):
    """One kinematic column fitted: the old code went 0.030 -> 47 mm (alpha3), 5.1 mm (a3),
    2.7 mm (beta2), each reported as converged."""
    obs = ObservationModel(epson, _tilted_short_circles(epson, paper_base),
                           columns=[epson.param_index[column]])
    res = identify(obs, method="lm", rule="columns")
    assert res.residual_rms_after_mm <= res.residual_rms_before_mm
    # the reported "after" is the residual of the returned parameters
    assert _recomputed_rms(obs, res) == pytest.approx(res.residual_rms_after_mm, rel=1e-12)
    # a result not reported as converged says why
    assert res.converged or any(w in res.message for w in (
        "did not converge", "not a stationary point", "returned the start",
        "function evaluations"))


def _dbb_true(epson):
    return epson.perturbed({"a2": 0.05, "d4": -0.04, "alpha2": 2e-4})


def test_a_worse_solver_result_returns_the_start(epson, paper_base, monkeypatch):
    """If the optimiser hands back a point worse than the start, identify returns the
    start, says converged=False, and records why."""
    import scipy.optimize
    from scipy.optimize import OptimizeResult

    camp = campaign_from(paper_base, _dbb_true(epson), "dbb")

    def worse(fun, x0, jac=None, **kw):
        x = np.asarray(x0, float) + 1e-2              # 10 um / 10 mrad: far worse
        return OptimizeResult(x=x, status=3, message="fake: xtol", nfev=1, success=True)

    monkeypatch.setattr(scipy.optimize, "least_squares", worse)
    res = calibrate_campaign(camp, method="lm", rule="columns")
    assert not res.converged
    assert np.array_equal(res.identified_values, res.nominal_values)
    assert res.residual_rms_after_mm == res.residual_rms_before_mm
    assert not res.iterations[-1].accepted
    assert "returned the start" in res.iterations[-1].reason
    assert "returned the start" in res.message
    assert res.to_json_dict()["converged"] is False


def test_converged_only_at_a_stationary_point(epson, paper_base, monkeypatch):
    """A solver that stops half way (better than the start, not at a minimum) with a
    'converged' status is not reported as converged."""
    import scipy.optimize

    real = scipy.optimize.least_squares
    camp = campaign_from(paper_base, _dbb_true(epson), "dbb")

    def half_way(fun, x0, jac=None, **kw):
        sol = real(fun, x0, jac=jac, **kw)
        sol.x = np.asarray(x0, float) + 0.5 * (sol.x - np.asarray(x0, float))
        return sol

    full = calibrate_campaign(camp, method="lm", rule="columns")
    assert full.converged
    monkeypatch.setattr(scipy.optimize, "least_squares", half_way)
    res = calibrate_campaign(camp, method="lm", rule="columns")
    assert res.residual_rms_after_mm < res.residual_rms_before_mm
    assert res.residual_rms_after_mm > 10 * full.residual_rms_after_mm
    assert not res.converged
    assert "not a stationary point" in res.message


class _Stop(Exception):
    pass


def _virtual_cell_calibration(monkeypatch, **config):
    """The calibration inside run_experiment, without the compensation and the runs after
    it (which a wild calibrated model may make unreachable)."""
    import dbbcal.workflow.calibration_run as calibration_run
    from dbbcal.simulate.experiment import ExperimentConfig, run_experiment

    real = calibration_run.calibrate_campaign

    def capture(*a, **k):
        raise _Stop(real(*a, **k))

    # every calibration goes through the workflow's calibration run
    monkeypatch.setattr(calibration_run, "calibrate_campaign", capture)
    with pytest.raises(_Stop) as stop:
        run_experiment(ExperimentConfig(seed=0, log_joints="motor", calibrate_options={},
                                        interferometer=False, **config))
    return stop.value.args[0]


def test_virtual_cell_motor_joints_small(monkeypatch):
    """The reported reproduction on 6 planes, 90 readings per circle: the old code went
    0.176 -> 0.261 mm with converged=True; now 0.176 -> 0.027 mm."""
    from dbbcal.campaign.paper_campaign import PAPER_CENTRES_MM

    res = _virtual_cell_calibration(monkeypatch, centres_mm=PAPER_CENTRES_MM[:6],
                                    fit_samples=90)
    assert res.residual_rms_after_mm <= res.residual_rms_before_mm
    assert res.converged
    assert res.residual_rms_after_mm < 0.5 * res.residual_rms_before_mm
    # issue 9: with motor-logged joints the centre heights were admitted (the lagged path
    # leaves the plane) and ran 495 mm with d6; the default holds them and fits only
    # determined combinations: every change stays small
    assert not any(n.endswith(":cz") for n in res.identifiability.nuisance_identifiable)
    dp = np.abs(res.calibrated.params - res.nominal.params)
    assert dp[res.nominal.is_length].max() < 2.0
    assert np.degrees(dp[~res.nominal.is_length]).max() < 0.2


def test_virtual_cell_motor_joints_reproduction(monkeypatch):
    """The reproduction as reported (30 planes, 360 readings): 0.179 -> 0.398 mm before the
    fix; now 0.179 -> 0.028 mm."""
    res = _virtual_cell_calibration(monkeypatch)
    assert res.residual_rms_after_mm <= res.residual_rms_before_mm
    assert res.converged
    assert res.residual_rms_after_mm < 0.5 * res.residual_rms_before_mm


def test_set_up_fit_in_groups_equals_one_set_up_at_a_time(epson, paper_base):
    """The set-up fit steps the set-ups of one shape together (stacked SVDs and
    eigendecompositions); each set-up is still its own problem: fitting all of them at
    once gives what fitting each alone gives. Set-ups of three sizes (36, 18 and 2 x 36
    readings: one shared by two circles), centre heights held on some and fitted on
    others (two free-component patterns, Newton and Gauss-Newton steps), an
    interferometer line, seeded centre errors and noise."""
    from dbbcal.identification.blocks import AxisBlock

    rng = np.random.default_rng(3)
    true = epson.perturbed({"a2": 0.2, "alpha3": 3e-4, "d4": -0.1})
    blocks = []
    for k, c in enumerate(paper_base.circles[:9]):
        q = c.joints_rad if k % 3 else c.joints_rad[::2]
        cen = c.centre_mm + rng.normal(0.0, 0.3, 3)
        meas = (np.linalg.norm(true.fk_positions(q) - cen, axis=1) - paper_base.bar_length_mm
                + rng.normal(0.0, 1e-3, q.shape[0]))
        setup = "S12" if k in (1, 2) else ""
        blocks.append(DbbBlock(name=c.name, q=q, measured=meas,
                               centre_mm=paper_base.circles[1].centre_mm if setup else c.centre_mm,
                               bar_length_mm=paper_base.bar_length_mm, setup=setup))
    q = paper_base.circles[0].joints_rad
    u = np.array([1.0, 0.2, 0.0]) / np.linalg.norm([1.0, 0.2, 0.0])
    blocks.append(AxisBlock(name="L1", q=q, measured=(true.fk_positions(q) - 100.0) @ u + 0.05,
                            origin_mm=np.full(3, 100.0), direction=u))
    obs = ObservationModel(epson, blocks)
    x = obs.x0() + 1e-4 * rng.normal(size=obs.x0().size)
    n0 = obs.nuisance0
    free = ~obs.plane_normal_nuisance()
    free[2::6] = True                                   # every other set-up: cz fitted too
    together, failed = obs.fit_local_nuisance(x, n0, free, return_status=True)
    alone = n0.copy()
    for _, ns, _ in obs._setups:
        one = np.zeros(n0.size, bool)
        one[ns] = free[ns]
        alone[ns] = obs.fit_local_nuisance(x, n0, one)[ns]
    assert failed == []
    assert not np.array_equal(together, n0)
    # the same LAPACK/BLAS call per set-up in both: equal to rounding (1e-12 mm is some
    # 1e3 times the rounding of a coordinate of 1e3 mm)
    np.testing.assert_allclose(together, alone, rtol=0.0, atol=1e-12)
