"""ISO 9283 AP, RP, AD, RD against values computed by hand."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from dbbcal.cli import main
from dbbcal.errors import InputError
from dbbcal.metrology.iso9283 import iso9283, read_iso9283_csv

HEADER = "pose,cycle,x_cmd_mm,y_cmd_mm,z_cmd_mm,x_mm,y_mm,z_mm\n"
# P1: cmd 0, attained x = 1, 2, 6 -> barycentre 3: AP = 3; l = 2, 1, 3: mean 2, S = 1: RP = 5
# P2: cmd x = 10, attained 13, 14, 15 -> AP = 4; l = 1, 0, 1: mean 2/3, S = 1/sqrt 3:
#     RP = 2/3 + sqrt 3
# P1-P2: Dc = 10, D = 12, 12, 9: mean 11, AD = +1; S_D = sqrt 3, RD = 3 sqrt 3
# P3 = P2 + (0, 3, 4) in every cycle and commanded: P2-P3 AD = 0, RD = 0; P3 AP = 4
ROWS = """P1,1,0,0,0,1,0,0
P2,1,10,0,0,13,0,0
P3,1,10,3,4,13,3,4
P1,2,0,0,0,2,0,0
P3,2,10,3,4,14,3,4
P2,2,10,0,0,14,0,0
P2,3,10,0,0,15,0,0
P1,3,0,0,0,6,0,0
P3,3,10,3,4,15,3,4
"""


@pytest.fixture()
def csv(tmp_path):
    p = tmp_path / "poses.csv"
    p.write_text("# laser tracker, registered to the base frame\n" + HEADER + ROWS)
    return p


def test_hand_computed_values(csv):
    r = iso9283(read_iso9283_csv(csv))
    p1, p2, p3 = r["poses"]
    assert [p["pose"] for p in r["poses"]] == ["P1", "P2", "P3"]
    assert p1["AP_mm"] == pytest.approx(3.0, abs=1e-15) and p1["APx_mm"] == pytest.approx(3.0)
    assert p1["RP_mm"] == pytest.approx(5.0, abs=1e-14)
    assert p2["AP_mm"] == pytest.approx(4.0, abs=1e-15)
    assert p2["RP_mm"] == pytest.approx(2.0 / 3.0 + math.sqrt(3.0), abs=1e-14)
    assert p3["AP_mm"] == pytest.approx(4.0, abs=1e-14) and p3["APz_mm"] == pytest.approx(0.0)
    d12, d23 = r["distances"]
    assert (d12["from"], d12["to"], d12["cycles"]) == ("P1", "P2", 3)
    assert d12["D_commanded_mm"] == 10.0 and d12["AD_mm"] == pytest.approx(1.0, abs=1e-14)
    assert d12["RD_mm"] == pytest.approx(3.0 * math.sqrt(3.0), abs=1e-14)
    assert d23["AD_mm"] == pytest.approx(0.0, abs=1e-14)
    assert d23["RD_mm"] == pytest.approx(0.0, abs=1e-14)


def test_ap_is_translation_sensitive_rp_is_not(csv):
    """A common shift of the attained points changes AP by the shift, not RP or RD."""
    data = read_iso9283_csv(csv)
    base = iso9283(data)
    data.attained = data.attained + np.array([0.0, 0.0, 0.5])
    moved = iso9283(data)
    assert moved["poses"][0]["AP_mm"] == pytest.approx(math.hypot(3.0, 0.5))
    for a, b in zip(base["poses"], moved["poses"], strict=True):
        assert a["RP_mm"] == pytest.approx(b["RP_mm"], abs=1e-12)
    for a, b in zip(base["distances"], moved["distances"], strict=True):
        assert a["RD_mm"] == pytest.approx(b["RD_mm"], abs=1e-12)


def test_cli_json(csv):
    r = CliRunner().invoke(main, ["verify", "--iso9283", str(csv), "--json"])
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)["iso9283"]
    assert out["poses"][0]["AP_mm"] == pytest.approx(3.0)
    assert {"pose", "AP_mm", "RP_mm"} <= set(out["poses"][0])
    assert {"from", "to", "AD_mm", "RD_mm"} <= set(out["distances"][0])
    text = CliRunner().invoke(main, ["verify", "--iso9283", str(csv)])
    assert text.exit_code == 0 and "AP" in text.output and "P1-P2" in text.output


@pytest.mark.parametrize("rows, match", [
    (ROWS.replace("P1,2,0,0,0", "P1,2,0,0,1"), "another commanded position"),
    (ROWS.replace("P1,2,", "P1,1,"), "twice in cycle 1"),
    (ROWS.replace("P2,3,", "P2,4,"), "same cycles"),
    (ROWS.replace("P3,3,10,3,4,15,3,4", "P3,3,10,3,4,15,x,4"), "line 11, column 'y_mm'"),
    ("P1,1,0,0,0,1,0,0\n", "at least 2"),
])
def test_bad_input(tmp_path, rows, match):
    p = tmp_path / "bad.csv"
    p.write_text("# c\n" + HEADER + rows)
    with pytest.raises(InputError, match=match):
        iso9283(read_iso9283_csv(p))
    r = CliRunner().invoke(main, ["verify", "--iso9283", str(p)])
    assert r.exit_code == 2 and "bad.csv" in r.output


def test_bad_header(tmp_path):
    p = tmp_path / "h.csv"
    p.write_text(HEADER.replace("x_mm", "xmm") + ROWS)
    with pytest.raises(InputError, match=r"missing column.*'x_mm'.*found 'xmm'"):
        read_iso9283_csv(p)


def test_verify_report_holds_the_iso9283_tables(csv, tmp_path):
    """`verify --iso9283 FILE --out DIR`: the figures also in the HTML report."""
    out = tmp_path / "rep"
    r = CliRunner().invoke(main, ["verify", "--iso9283", str(csv), "--out", str(out),
                                  "--quiet"])
    assert r.exit_code == 0, r.output
    page = (out / "report.html").read_text(encoding="utf-8")
    assert "ISO 9283" in page and "AP (µm)" in page and "RD (µm)" in page
    res = json.loads((out / "results.json").read_text(encoding="utf-8"))
    ap = res["iso9283"]["poses"][0]["AP_mm"]
    assert f"{1e3 * ap:.1f}" in page
