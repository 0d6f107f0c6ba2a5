"""``dbbcal circle evaluate``: JSON keys of docs/formats.md, human output, plots, bad input."""

from __future__ import annotations

import json

import matplotlib.image as mpimg
import numpy as np
import pytest
from click.testing import CliRunner

from dbbcal.cli import main
from dbbcal.metrology import CircleData, CircleMeta, evaluate_circle, write_circle_csv

N = 1440


@pytest.fixture
def circle_csv(tmp_path):
    rng = np.random.default_rng(4)
    a = np.linspace(0, 360, N, endpoint=False)
    t = np.radians(a)
    dev = 0.01 * np.cos(2 * t) + 0.003 * np.cos(t - 0.5) + rng.normal(0, 0.0005, N)
    data = CircleData(
        angle_deg=a,
        deviation_mm=dev,
        time_s=np.arange(N) / 1000,
        meta=CircleMeta("P07", np.array([35.0, 571.0, 120.0]), 150.0),
    )
    return write_circle_csv(tmp_path / "P07.csv", data), t, 150.0 + dev


def run(*args):
    return CliRunner().invoke(main, list(args))


def test_json_has_design_keys_and_library_values(circle_csv):
    path, t, r = circle_csv
    res = run("circle", "evaluate", str(path), "--length", "150", "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["samples"] == N
    for key in ("lsc", "mzc", "mcc", "mic"):
        assert {"centre_mm", "radius_mm", "roundness_mm"} <= set(out[key])
        assert len(out[key]["centre_mm"]) == 2
    assert {"G_mm", "F_max_mm", "F_min_mm"} <= set(out["iso230_4"])
    ref = evaluate_circle(t, r, 150.0)
    assert out["re_mm"] == pytest.approx(ref.re_mm, abs=1e-12)
    assert out["re_mm"] == pytest.approx(np.ptp(r), abs=1e-12)
    assert out["mzc"]["roundness_mm"] == pytest.approx(ref.fits["mzc"].roundness_mm, abs=1e-12)
    assert out["iso230_4"]["G_mm"] == pytest.approx(out["lsc"]["roundness_mm"], abs=0)
    assert out["iso230_4"]["F_max_mm"] == pytest.approx(r.max() - 150.0, abs=1e-12)
    # the first harmonic 0.003 cos(t - 0.5) is a 3 um offset towards +0.5 rad: LSC finds it
    c = out["lsc"]["centre_mm"]
    np.testing.assert_allclose(c, [0.003 * np.cos(0.5), 0.003 * np.sin(0.5)], atol=1e-4)
    assert out["mzc"]["roundness_mm"] <= out["lsc"]["roundness_mm"] <= out["re_mm"]


def test_human_output_and_plot(circle_csv, tmp_path):
    path, *_ = circle_csv
    png = tmp_path / "polar.png"
    res = run("circle", "evaluate", str(path), "--length", "150", "--plot", str(png))
    assert res.exit_code == 0, res.output
    assert "paper RE" in res.stdout and "MZC" in res.stdout and "G (LSC centre)" in res.stdout
    assert mpimg.imread(png).ndim == 3
    # a second run refuses to replace the plot, then --force does
    again = run("circle", "evaluate", str(path), "--length", "150", "--plot", str(png))
    assert again.exit_code == 2 and "--force" in again.stderr
    forced = run("circle", "evaluate", str(path), "--length", "150", "--plot", str(png), "--force")
    assert forced.exit_code == 0


def test_bad_input_exits_2_naming_the_file_and_the_fix(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("angle_deg,deviaton_mm\n0,0\n1,0\n2,0\n")
    res = run("circle", "evaluate", str(bad), "--length", "150", "--json")
    assert res.exit_code == 2
    assert str(bad) in res.stderr and "Did you mean 'deviation_mm'" in res.stderr
    assert res.stdout == ""
    nan = tmp_path / "nan.csv"
    nan.write_text("angle_deg,deviation_mm\n0,0\n120,nan\n240,0\n")
    res = run("circle", "evaluate", str(nan), "--length", "150")
    assert res.exit_code == 2 and "line 3" in res.stderr


def test_length_from_the_header(circle_csv, tmp_path):
    path, *_ = circle_csv
    with_meta = tmp_path / "m.csv"
    with_meta.write_text("# nominal_length_mm: 150\n" + "\n".join(
        r for r in path.read_text().splitlines() if not r.startswith("# nominal_length")) + "\n")
    a = run("circle", "evaluate", str(with_meta), "--json")
    b = run("circle", "evaluate", str(with_meta), "--length", "150", "--json")
    assert a.exit_code == 0 and a.stdout == b.stdout


def test_bad_options_exit_2(circle_csv, tmp_path):
    path, *_ = circle_csv
    # without --length the bar length comes from the file's header, else it is an error
    no_meta = tmp_path / "no_meta.csv"
    no_meta.write_text("\n".join(r for r in path.read_text().splitlines()
                                 if not r.startswith("#")) + "\n")
    res = run("circle", "evaluate", str(no_meta))
    assert res.exit_code == 2 and "--length" in res.stderr
    res = run("circle", "evaluate", str(path), "--length", "-5")
    assert res.exit_code == 2 and "positive" in res.stderr
    res = run("circle", "evaluate", str(path), "--length", "150", "--plot", str(tmp_path / "x.pdf"))
    assert res.exit_code == 2 and ".png or .svg" in res.stderr
    res = run("circle", "evaluate", str(tmp_path / "missing.csv"), "--length", "150")
    assert res.exit_code == 2 and "no such file" in res.stderr


def test_open_arc_warns_and_still_evaluates(tmp_path):
    p = tmp_path / "arc.csv"
    a = np.linspace(0, 150, 151)
    p.write_text("angle_deg,deviation_mm\n" + "\n".join(f"{x},{0.001 * np.sin(x)}" for x in a))
    res = run("circle", "evaluate", str(p), "--length", "100", "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert "150.0 deg of 360" in res.stderr
    assert out["warnings"] and out["mzc"] is None and out["mic"] is None
    assert "do not surround" in out["omitted"]["mzc"]
    assert out["coverage_deg"] == pytest.approx(150.0)


def test_help_has_an_example():
    res = run("circle", "evaluate", "--help")
    assert res.exit_code == 0
    assert "dbbcal circle evaluate P01.csv --length 150" in res.stdout


def test_reverse_run_adds_hysteresis_and_bidirectional_g(tmp_path):
    a = np.linspace(0, 360, N, endpoint=False)
    t = np.radians(a)
    oval, lag = 0.008 * np.cos(2 * t), 0.002
    ccw = CircleData(angle_deg=a, deviation_mm=oval + lag)
    cw = CircleData(angle_deg=a[::-1], deviation_mm=(oval - lag)[::-1])
    p_ccw = write_circle_csv(tmp_path / "ccw.csv", ccw)
    p_cw = write_circle_csv(tmp_path / "cw.csv", cw)
    svg = tmp_path / "both.svg"
    args = ["circle", "evaluate", str(p_ccw), "--length", "150", "--reverse", str(p_cw)]
    res = run(*args, "--json", "--plot", str(svg))
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    iso = out["iso230_4"]
    # same oval, radii 2 um apart: H = 4 um; G(b) = oval width + 4 um
    assert iso["H_mm"] == pytest.approx(2 * lag, abs=1e-9)
    assert iso["G_b_mm"] == pytest.approx(0.016 + 2 * lag, abs=1e-9)
    assert iso["G_b_mzc_mm"] <= iso["G_b_mm"] + 1e-12
    assert out["direction"] == "ccw" and out["reverse"]["direction"] == "cw"
    assert out["reverse"]["samples"] == N
    text = svg.read_text()
    assert "CCW: RE 16.0 µm" in text and "CW: RE 16.0 µm" in text
    human = run(*args)
    assert human.exit_code == 0 and "hysteresis H" in human.stdout
    same = run("circle", "evaluate", str(p_ccw), "--length", "150", "--reverse", str(p_ccw))
    assert same.exit_code == 2 and "opposite-direction" in same.stderr


def test_length_mismatch_and_missing_centre_are_reported(circle_csv, tmp_path):
    path, *_ = circle_csv  # its metadata says 150 mm
    res = run("circle", "evaluate", str(path), "--length", "100", "--json")
    assert res.exit_code == 0
    assert "--length is 100" in res.stderr
    assert any("nominal_length_mm 150" in w for w in json.loads(res.stdout)["warnings"])
    pos = tmp_path / "pos.csv"
    a = np.radians(np.arange(0, 360, 10.0))
    rows = [
        f"{np.degrees(x):.12g},{35 + 150 * np.cos(x):.12f},{571 + 150 * np.sin(x):.12f}" for x in a
    ]
    pos.write_text("angle_deg,x_mm,y_mm\n" + "\n".join(rows) + "\n")
    res = run("circle", "evaluate", str(pos), "--length", "150", "--json")
    assert res.exit_code == 0 and "about the origin" in res.stderr
    res = run("circle", "evaluate", str(pos), "--length", "150", "--json", "--centre", "35,571")
    out = json.loads(res.stdout)
    assert res.exit_code == 0 and out["re_mm"] < 1e-9 and not out["warnings"]
    bad = run("circle", "evaluate", str(pos), "--length", "150", "--centre", "35;571")
    assert bad.exit_code == 2 and "--centre" in bad.stderr
