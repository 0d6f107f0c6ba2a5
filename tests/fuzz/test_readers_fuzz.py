"""Property-based fuzzing of every reader (issue 11, "done when"): circle CSV, joint program
CSV, interferometer CSV, ball-bar time series, joint log, ISO 9283 poses, robot TOML,
campaign TOML (with type confusion). Whatever the
input, a reader returns or raises :class:`~dbbcal.errors.InputError`; a command exits 0, 1
or 2 without a traceback. Derandomized (the same cases on every run) and bounded to a few
seconds per reader so that the whole file stays well under 60 s in CI."""

from __future__ import annotations

import string
import tempfile
import warnings
from pathlib import Path

import numpy as np
import tomli_w
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dbbcal.errors import InputError

FUZZ = settings(derandomize=True, deadline=None, max_examples=150, database=None,
                suppress_health_check=list(HealthCheck))

# --------------------------------------------------------------------- building blocks

NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10**6, 10**6).map(str),
    st.floats(-1.0, 1.0).map(lambda v: f"{v:.6f}"),
    st.sampled_from(["0_1", "9_0", "1,5", "0;1", "", " ", "nan", "inf", "-inf", "1e999",
                     "1e308", "-1e308", "١٢", "0x10", "1d3", "+", "-", ".", "e5", "1e",
                     "1.2.3", "\ufeff1", "\"1\"", "'2'", "1 2", "TRUE"]),
    st.text(alphabet=string.printable + "éß€\u200b", max_size=8),
)


def _cells(k):
    return st.lists(NUMBERS, min_size=max(0, k - 1), max_size=k + 1)


def _csv_text(columns: list[str], meta: list[str]):
    header = st.lists(st.sampled_from(columns), min_size=1, max_size=len(columns) + 2)
    row_count = st.integers(0, 12)

    @st.composite
    def build(draw):
        h = draw(header)
        lines = list(draw(st.lists(st.sampled_from(meta), max_size=4)))
        lines.append(draw(st.sampled_from([",", ";", "\t", ", "])).join(h))
        rows = []
        for _ in range(draw(row_count)):
            if draw(st.booleans()):
                # a clean numeric row, so that the checks behind the parser are reached
                vals = draw(st.lists(st.floats(-400, 400), min_size=len(h), max_size=len(h)))
                rows.append(",".join(repr(v) for v in vals))
            else:
                rows.append(",".join(draw(_cells(len(h)))))
        lines += rows
        text = draw(st.sampled_from(["\n", "\r\n"])).join(lines)
        if draw(st.booleans()):
            text += "\n"
        return text

    return build()


def _as_bytes():
    return st.one_of(
        st.just(b""), st.binary(max_size=200),
        st.just(b"\xef\xbb\xbf"), st.just(b"angle_deg,deviation_mm\n\xff\xfe,1\n"))


def _write(tmp: Path, name: str, content) -> Path:
    p = tmp / name
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content, encoding="utf-8")
    return p


def _only_input_errors(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return fn(*args, **kwargs)
        except InputError:
            return None


# -------------------------------------------------------------------------- circle CSV

CIRCLE_COLUMNS = ["time_s", "angle_deg", "deviation_mm", "x_mm", "y_mm", "z_mm", "q1", "q2",
                  "q3", "q7", "angle", "dev", "", "Angle_Deg"]
CIRCLE_META = ["# name: P01", "# centre_mm: 35, 571, 120", "# centre_mm: 1,2",
               "# centre_mm: a,b,c", "# nominal_length_mm: 150", "# nominal_length_mm: -1",
               "# nominal_length_mm: 1e400", "# plane: xy", "# plane: ab", "# direction: cw",
               "# direction: sideways", "# nmae: x", "# just a comment", "#", ""]


@FUZZ
@given(text=st.one_of(_csv_text(CIRCLE_COLUMNS, CIRCLE_META), _as_bytes()),
       range_mm=st.sampled_from([None, 1.0, 1e-9]))
def test_circle_csv_reader(text, range_mm):
    from dbbcal.metrology.circle_io import read_circle_csv

    with tempfile.TemporaryDirectory() as d:
        data = _only_input_errors(read_circle_csv, _write(Path(d), "c.csv", text),
                                  range_mm=range_mm)
        if data is not None:  # what was accepted is usable
            assert data.n_samples >= 3
            if data.deviation_mm is not None:
                t, r = _only_input_errors(data.profile, nominal_length_mm=150.0) or (0, 0)
            else:
                t, r = data.profile()
            assert np.all(np.isfinite(t)) and np.all(np.isfinite(r))


# ------------------------------------------------------------------- joint program CSV

PROGRAM_COLUMNS = ["q1", "q2", "q3", "q4", "q5", "q6", "q8", "name", "time_s", "Q1", "x"]


@FUZZ
@given(text=st.one_of(_csv_text(PROGRAM_COLUMNS, ["# program", ""]), _as_bytes()),
       n_joints=st.sampled_from([None, 6]))
def test_program_csv_reader(text, n_joints):
    from dbbcal.compensation.joint_correction import read_program_csv

    with tempfile.TemporaryDirectory() as d:
        prog = _only_input_errors(read_program_csv, _write(Path(d), "p.csv", text),
                                  n_joints=n_joints)
        if prog is not None:
            assert np.all(np.isfinite(prog.q_rad))


# --------------------------------------------------------------------- interferometer

LINE_COLUMNS = ["target_mm", "measured_mm", "direction", "run", "target", "extra"]


@FUZZ
@given(text=st.one_of(_csv_text(LINE_COLUMNS, ["# X axis", ""]), _as_bytes()))
def test_interferometer_reader(text):
    from dbbcal.metrology.interferometer import iso230_2, paper_range_std, read_positioning_csv

    with tempfile.TemporaryDirectory() as d:
        data = _only_input_errors(read_positioning_csv, _write(Path(d), "x.csv", text))
        if data is not None:
            _only_input_errors(paper_range_std, data)
            _only_input_errors(iso230_2, data)


# ------------------------------------------- ball-bar time series, joint log, ISO 9283 poses

SERIES_META = ["# centre_mm: 35, 571, 120", "# nominal_length_mm: 150", "# centr_mm: 1,2,3",
               "# nominal_length_mm: x", "# feed_mm_s: 100", "# plane: xy", ""]


@FUZZ
@given(text=st.one_of(_csv_text(["time_s", "deviation_mm", "dev", "q1", "q2"], SERIES_META),
                      _as_bytes()))
def test_ballbar_series_and_joint_log_readers(text):
    from dbbcal.metrology.timeseries_io import read_ballbar_series, read_joint_log

    with tempfile.TemporaryDirectory() as d:
        f = _write(Path(d), "b.csv", text)
        s = _only_input_errors(read_ballbar_series, f)
        if s is not None:
            assert np.all(np.diff(s.time_s) > 0) and np.all(np.isfinite(s.deviation_mm))
        log = _only_input_errors(read_joint_log, f)
        if log is not None:
            assert np.all(np.diff(log[0]) > 0) and np.all(np.isfinite(log[1]))


POSE_COLUMNS = ["pose", "cycle", "x_cmd_mm", "y_cmd_mm", "z_cmd_mm", "x_mm", "y_mm", "z_mm",
                "xmm"]


@FUZZ
@given(text=st.one_of(_csv_text(POSE_COLUMNS, ["# tracker", ""]), _as_bytes()))
def test_iso9283_reader(text):
    from dbbcal.metrology.iso9283 import iso9283, read_iso9283_csv

    with tempfile.TemporaryDirectory() as d:
        data = _only_input_errors(read_iso9283_csv, _write(Path(d), "p.csv", text))
        if data is not None:
            _only_input_errors(iso9283, data)


# ------------------------------------------------------------------------- TOML values

SCALARS = st.one_of(st.integers(-10**20, 10**20), st.floats(allow_nan=True),
                    st.text(max_size=6), st.booleans(), st.sampled_from(
                        ["dh", "mdh", "deg", "rad", "revolute", "prismatic", "xy", "cw",
                         "ccw", "epson-c4-a901"]))
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.text(max_size=5), inner, max_size=3)),
    max_leaves=8)


VALUES_OR_WORDS = st.one_of(VALUES, st.sampled_from(["base", "instrument", "laser-tracker",
                                                      "cmm", "optical", "t.csv", "trk"]))


def _table(keys):
    return st.dictionaries(st.sampled_from(sorted(keys)), VALUES, max_size=len(keys))


def _toml(doc: dict) -> str | None:
    try:
        return tomli_w.dumps(doc)
    except (TypeError, ValueError):
        return None


GOOD_JOINT = {"convention": "dh", "theta": 0.0, "d": 0.0, "a": 100.0, "alpha": 0.0}


@FUZZ
@given(top=_table({"name", "angle_unit", "source", "description", "base", "tool", "bogus"}),
       joints=st.lists(st.one_of(_table({"convention", "type", "theta", "d", "a", "alpha",
                                          "beta", "limits", "name"}),
                                 st.just(GOOD_JOINT), SCALARS), max_size=3),
       raw=st.one_of(st.none(), _as_bytes(), st.text(max_size=60)))
def test_robot_toml_reader(top, joints, raw):
    from dbbcal.kinematics.robot_file import read_robot

    doc = {**top, "joints": joints} if joints else dict(top)
    text = raw if raw is not None else _toml(doc)
    if text is None:
        return
    with tempfile.TemporaryDirectory() as d:
        model = _only_input_errors(read_robot, _write(Path(d), "r.toml", text))
        if model is not None:
            _only_input_errors(model.fk, np.zeros(model.n_joints))


# ---------------------------------------------------------------------- campaign TOML

GOOD_CSV = ("# nominal_length_mm: 150\nangle_deg,deviation_mm\n"
            + "\n".join(f"{a},{0.001 * np.sin(np.radians(a)):.6f}" for a in range(0, 360, 10))
            + "\n")
GOOD_LINE = "target_mm,measured_mm,direction,run\n" + "\n".join(
    f"{t},{t + 0.001},{d},1" for t in range(0, 100, 20) for d in ("+", "-")) + "\n"
CIRCLE_VALUES = st.one_of(VALUES, st.sampled_from(
    ["c.csv", "x.csv", "../c.csv", "/etc/hostname", "missing.csv", "c.csv "]),
    st.just([35.0, 571.0, 120.0]), st.just([180.0, 0.0, 0.0]), st.just([0.0, 0.0, 1.0]),
    st.just([0.0, 0.0, 0.0]), st.floats(-720, 720))


@FUZZ
@given(top=_table({"robot", "name", "ik_seed_deg", "ballbar", "bogus"}),
       ballbar=st.one_of(st.just({"length": 150.0}), _table({"length", "lenght"}), SCALARS),
       circles=st.one_of(st.lists(st.one_of(
           st.dictionaries(st.sampled_from(["name", "centre", "data", "direction",
                                            "tool_rpy", "plane", "nmae", "setup",
                                            "bar_length", "normal", "zero_direction",
                                            "start_deg", "span_deg", "program"]),
                           CIRCLE_VALUES, max_size=8),
           st.just({"name": "P", "centre": [35.0, 571.0, 120.0], "data": "c.csv"}),
           SCALARS), max_size=3), SCALARS),
       lines=st.one_of(st.lists(st.one_of(
           st.dictionaries(st.sampled_from(["name", "origin", "direction", "data",
                                            "tool_rpy"]), CIRCLE_VALUES, max_size=5),
           st.just({"name": "X", "origin": [0.0, 600.0, 120.0],
                    "direction": [1.0, 0.0, 0.0], "data": "x.csv"}), SCALARS), max_size=2),
           st.none()))
def test_campaign_toml_reader(top, ballbar, circles, lines):
    from dbbcal.campaign import read_campaign

    doc = {"robot": "epson-c4-a901", **top, "ballbar": ballbar, "circle": circles}
    if lines is not None:
        doc["line"] = lines
    text = _toml(doc)
    if text is None:
        return
    with tempfile.TemporaryDirectory() as d:
        base = Path(d) / "camp"
        base.mkdir()
        _write(base, "c.csv", GOOD_CSV)
        _write(base, "x.csv", GOOD_LINE)
        _only_input_errors(read_campaign, _write(base, "campaign.toml", text), resolve=False)


POSE_SET_COLUMNS = ["q1", "q2", "q3", "q4", "x_mm", "y_mm", "z_mm", "point", "pose",
                    "station", "time_s", "payload_kg", "z", "Point"]
POINT_NAMES = {"A": [0.0, 0.0, 10.0], "0.0": [1.0, 2.0, 3.0], "1": [0.0, 0.0, 0.0]}


@FUZZ
@given(text=st.one_of(_csv_text(POSE_SET_COLUMNS, ["# tracker export", ""]), _as_bytes()),
       frame=st.sampled_from(["base", "instrument"]))
def test_pose_csv_reader(text, frame):
    from dbbcal.campaign.poses import read_pose_csv

    with tempfile.TemporaryDirectory() as d:
        _only_input_errors(read_pose_csv, _write(Path(d), "t.csv", text), n_joints=3,
                           tool_points=POINT_NAMES, frame=frame)


@FUZZ
@given(poses=st.one_of(st.lists(st.one_of(
           st.dictionaries(st.sampled_from(["name", "data", "frame", "instrument",
                                            "noise_mm", "nmae"]), VALUES_OR_WORDS, max_size=6),
           st.just({"name": "trk", "data": "t.csv", "frame": "base",
                    "instrument": "cmm"}), SCALARS), max_size=2), SCALARS),
       points=st.one_of(st.just(POINT_NAMES), st.dictionaries(st.text(max_size=4),
                                                              VALUES_OR_WORDS, max_size=3),
                        SCALARS))
def test_campaign_pose_tables(poses, points):
    from dbbcal.campaign import read_campaign

    text = _toml({"robot": "epson-c4-a901", "poses": poses, "tool_points": points})
    if text is None:
        return
    with tempfile.TemporaryDirectory() as d:
        base = Path(d)
        _write(base, "t.csv", "q1,q2,q3,q4,q5,q6,x_mm,y_mm,z_mm,point\n"
                              "0,10,20,30,40,50,1,2,3,A\n0,10,20,30,40,51,1,2,3,1\n")
        _only_input_errors(read_campaign, _write(base, "campaign.toml", text), resolve=False)


# ------------------------------------------------------------------- whole commands

@settings(FUZZ, max_examples=40)
@given(text=_csv_text(CIRCLE_COLUMNS, CIRCLE_META),
       args=st.sampled_from([["--length", "150"], ["--length", "150", "--json"],
                             ["--length", "-1"], ["--length", "150", "--centre", "1,2"]]))
def test_circle_evaluate_never_shows_a_traceback(text, args):
    from dbbcal.cli import main

    with tempfile.TemporaryDirectory() as d:
        f = _write(Path(d), "c.csv", text)
        r = CliRunner().invoke(main, ["circle", "evaluate", str(f), *args])
    assert r.exit_code in (0, 1, 2), (r.exit_code, r.output)
    assert r.exception is None or isinstance(r.exception, SystemExit), repr(r.exception)
    assert "Traceback" not in r.output
