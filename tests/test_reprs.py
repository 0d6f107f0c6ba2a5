"""Short reprs (issue 23, item 4): every public object dbbcal hands out reads on one line
of under 300 characters. ``repr(read_campaign(example))`` was 892,694 characters and a
SetupOutcome printed its arrays."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import dbbcal
from dbbcal.reprs import MAX_REPR, compact_repr

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "epson-30-planes" / "campaign.toml"
GOLDEN = ROOT / "tests" / "data" / "golden-campaign" / "campaign.toml"


def _walk(obj, out: dict, path: str, seen: set, depth: int = 0) -> None:
    """Every dbbcal object reachable from ``obj`` (fields, attributes, the first items of
    sequences and mappings): ``out[class] = (repr length, path)`` of its longest repr."""
    if depth > 7 or id(obj) in seen:
        return
    seen.add(id(obj))
    if isinstance(obj, list | tuple):
        for i, x in enumerate(obj[:3]):
            _walk(x, out, f"{path}[{i}]", seen, depth + 1)
        return
    if isinstance(obj, dict):
        for k, x in list(obj.items())[:3]:
            _walk(x, out, f"{path}[{k!r}]", seen, depth + 1)
        return
    cls = type(obj)
    if not cls.__module__.startswith("dbbcal") or cls.__name__.startswith("_"):
        return
    text = repr(obj)
    key = f"{cls.__module__}.{cls.__name__}"
    if "\n" in text:
        out[key] = (10 ** 9, path)
    elif len(text) > out.get(key, (-1, ""))[0]:
        out[key] = (len(text), path)
    if dataclasses.is_dataclass(obj):
        children = [(f.name, getattr(obj, f.name, None)) for f in dataclasses.fields(obj)]
    else:
        children = [(k, v) for k, v in getattr(obj, "__dict__", {}).items()]
    for name, value in children:
        _walk(value, out, f"{path}.{name}", seen, depth + 1)


@pytest.fixture(scope="module")
def objects():
    # the geometry alone: the golden calibration's warnings (with the families it has none)
    cal = dbbcal.calibrate(GOLDEN, dbbcal.CalibrationConfig(families=()))
    q = cal.campaign.circles[0].joints_rad[:5]
    with pytest.warns(UserWarning):              # the golden calibration has warnings
        comp = dbbcal.compensate(cal, q_rad=q)
    return {"campaign": dbbcal.read_campaign(EXAMPLE), "calibration": cal,
            "verification": dbbcal.verify(GOLDEN, GOLDEN), "compensated": comp,
            "identifiability": dbbcal.analyse(GOLDEN), "config": dbbcal.CalibrationConfig(),
            "robot": dbbcal.load_robot("epson-c4-a901")}


@pytest.mark.slow
def test_every_public_object_has_a_short_one_line_repr(objects):
    found: dict = {}
    seen: set = set()
    for name, obj in objects.items():
        _walk(obj, found, name, seen)
    long = {k: v for k, v in found.items() if v[0] >= MAX_REPR}
    assert not long, long
    # the walk reached what the issue measured, and the objects inside a calibration
    for cls in ("campaign.campaign.Campaign", "workflow.outcomes.SetupOutcome",
                "identification.result.CalibrationResult", "metrology.circle_data.CircleData",
                "workflow.fitted_parameters.FittedCombination", "workflow.verdict.Verdict"):
        assert f"dbbcal.{cls}" in found, cls
    assert len(found) > 30


def test_the_example_campaign_reads_as_what_it_is():
    camp = dbbcal.read_campaign(EXAMPLE)
    text = repr(camp)
    # its name is the campaign's own (the last [[line]]'s name used to overwrite it)
    assert camp.name == "virtual cell, seed 1"
    assert text.startswith("Campaign('virtual cell, seed 1', ")
    assert "60 circles in 30 set-ups, 2 lines, bar 150 mm" in text


def test_compact_repr_shows_shapes_lengths_and_leaves_out_what_does_not_fit():
    @dataclasses.dataclass
    class Holder:
        __repr__ = compact_repr
        name: str
        values: np.ndarray
        items: list
        table: dict
        small: np.ndarray

    h = Holder("x" * 100, np.zeros((1000, 3)), list(range(50)), {str(k): k for k in range(9)},
               np.array([1.0, 2.5]))
    text = repr(h)
    assert "values=array(1000, 3)" in text and "items=[50 int]" in text
    assert "table={9 keys}" in text and "small=[1, 2.5]" in text and len(text) < MAX_REPR
    wide = dataclasses.make_dataclass("Wide", [(f"f{i}", str) for i in range(40)])
    wide.__repr__ = compact_repr
    text = repr(wide(*["v" * 20] * 40))
    assert len(text) <= MAX_REPR and text.endswith("more)")
