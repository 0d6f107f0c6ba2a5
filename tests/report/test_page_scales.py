"""One fixed, stated scale for every polar plot of a report page (the verification report,
the demo's), the convergence series split into solver runs, and captions that name only
what is drawn."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

import dbbcal.metrology.polar_plot as polar_plot
import dbbcal.report.setup_figures as setup_figures
from dbbcal.workflow.calibration_outcomes import convergence_runs
from dbbcal.workflow.verification import CircleInput, VerificationInputs, evaluate_verification


def _record_scales(monkeypatch) -> list:
    scales = []
    original = polar_plot.polar_deviation_figure

    def recording(*args, **kwargs):
        fig = original(*args, **kwargs)
        scales.append(fig.dbbcal_scale_um)
        return fig

    # patched in its module and where the report's figure module imported it
    monkeypatch.setattr(polar_plot, "polar_deviation_figure", recording)
    monkeypatch.setattr(setup_figures, "polar_deviation_figure", recording)
    return scales


def _circle(name, amp, seed):
    t = np.linspace(0, 2 * np.pi, 180, endpoint=False)
    r = 150 + amp * np.cos(2 * t + seed)
    return CircleInput(name, t, r, 150.0, np.array([35.0 * seed, 571.0, 120.0]), f"{name}.csv")


def test_every_polar_plot_of_the_verification_report_has_one_scale(tmp_path, monkeypatch):
    from dbbcal.report.verification import write_verification_report

    before = VerificationInputs([_circle("A", 0.30, 1), _circle("B", 0.05, 2)])
    after = VerificationInputs([_circle("A", 0.10, 1), _circle("B", 0.02, 2)])
    scales = _record_scales(monkeypatch)
    results = evaluate_verification(after, before)
    write_verification_report(tmp_path / "v", results, after, before)
    assert len(scales) == 2 and len(set(scales)) == 1
    lo, hi, _ = scales[0]
    assert lo <= -300 and hi >= 300          # the widest circle fits: nothing clipped
    html = (tmp_path / "v" / "report.html").read_text()
    assert html.count("on the scale of every polar plot of this page</figcaption>") == 2


def test_the_demo_polar_plots_share_one_scale(tmp_path, monkeypatch):
    from dbbcal.report.experiment_report import experiment_figures

    def run(amp, seed):
        ang = np.linspace(-90.0, 270.0, 180, endpoint=False)
        dev = amp * np.cos(2 * np.radians(ang) + seed)
        return SimpleNamespace(data=SimpleNamespace(angle_deg=ang, deviation_mm=dev))

    planes = [SimpleNamespace(name=f"P{k}", centre_mm=np.array([k * 70.0, 571.0, 120.0]),
                              re_before_mm=2 * a, re_after_mm=a,
                              runs_before={"ccw": run(a, k)}, runs_after={"ccw": run(a / 3, k)})
              for k, a in enumerate([0.3, 0.05, 0.1], 1)]
    result = SimpleNamespace(planes=planes, lines_before={}, lines_after={},
                             config=SimpleNamespace(bar_length_mm=150.0))
    scales = _record_scales(monkeypatch)
    figs = experiment_figures(result, tmp_path)
    assert sum(k.startswith("polar_") for k in figs) == 2
    assert len(scales) == 2 and len(set(scales)) == 1


def test_convergence_is_split_into_solver_runs():
    """Two LM runs recorded one after the other (the default fit solves twice): one line
    each, not one line that jumps back up."""
    norms = [21.7, 10.05, 10.05, 10.05, 21.7, 10.27, 10.27, 10.27]
    its = [SimpleNamespace(residual_norm=v, accepted=True, residual_norm_after=np.nan)
           for v in norms]
    res = SimpleNamespace(iterations=its, residual_rms_before_mm=21.7 / np.sqrt(4),
                          residuals_after=np.full(4, 10.27 / 2), method="lm")
    runs = convergence_runs(res)
    assert [r[1] for r in runs] == [norms[:4], norms[4:]]
    assert [r[0] for r in runs] == ["solver run 1 (points 0-3)", "solver run 2 (points 4-7)"]
    one = convergence_runs(SimpleNamespace(iterations=its[:4], residual_rms_before_mm=21.7 / 2,
                                           residuals_after=np.full(4, 10.05 / 2), method="lm"))
    assert len(one) == 1 and one[0][0] == "solver run"


def test_a_prediction_without_a_standard_error_is_shown_without_one():
    """The verify report's line table printed "185.16 ± nan" where the calibration states
    no finite standard errors: the value alone (the verdict column says why)."""
    from dbbcal.report.verification import _pm

    assert _pm({"range_predicted_mm": 0.18516, "range_predicted_std_mm": float("nan")},
               "range") == "185.16"
    assert _pm({"re_predicted_mm": 0.05005, "re_predicted_std_mm": 0.00446}, "re") == \
        "50.05 ± 4.46"
    assert _pm({"re_predicted_mm": 0.05, "re_predicted_std_mm": None}, "re") == "50.00"
    assert _pm({}, "re") == ""
